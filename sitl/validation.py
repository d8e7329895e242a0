"""The semantic checks of a loaded scenario, beyond the types :mod:`sitl.schema` checks: ranges, the guarantee's
preconditions (sensing radius, initial safety), and the consistency of tables with each other.

Each failure is one :class:`~sitl.schema.ScenarioError` that names the field.  A table that holds an object's
parameters is checked by building them (:mod:`sitl.builders`) and by their own ``__post_init__``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from aircraft.jsbsim_config import AUTOPILOT_GAINS, AUTOPILOT_KINDS, EnvelopeLimits
from bridge.guard import SigningError
from controller.agent import SOLVERS
from controller.config import ConfigError
from controller.graph import GraphError
from controller.hocbf import barrier_geometry, psi_bar_1
from controller.neighbours import sense_uavs
from sitl import builders
from sitl.schema import ScenarioError
from sitl.tables import (
    AIRCRAFT_NAME,
    AUTO_PORT,
    CLOCK_MODES,
    COMMAND_PROFILES,
    DISTURBANCES,
    DMPC_MIN_HORIZON_S,
    DMPC_MIN_HORIZON_STEPS,
    DOB_METHOD,
    IDENTIFY_COMMAND,
    MAVLINK_METHODS,
    MAX_FAILSAFE_AFTER_S,
    METHODS,
    NOMINAL_LAWS,
    PLANTS,
    SIGNING_MODES,
    TURBULENCE_KINDS,
)

if TYPE_CHECKING:
    from sitl.scenario import Scenario

log = logging.getLogger(__name__)
#: Relative widening of the radius within which UAV pairs are checked at the start (round-off at its edge).
PAIR_RADIUS_SLACK = 1e-9


def _check_params(table: str, build: Callable[[Scenario], object], s: Scenario) -> None:
    """Build ``[table]``'s parameters the way a run will; their own checks' ConfigError, which names the key,
    becomes the scenario's error."""
    try:
        build(s)
    except ConfigError as exc:
        raise ScenarioError(f"{table}.{exc}") from None


def _positive(value: float, path: str, allow_zero: bool = False) -> None:
    if value < 0 or (value == 0 and not allow_zero):
        raise ScenarioError(f"{path}: must be {'>= 0' if allow_zero else '> 0'}, got {value}")


def _one_of(value: str, allowed: tuple[str, ...], path: str) -> None:
    if value not in allowed:
        raise ScenarioError(f"{path}: must be one of {', '.join(allowed)}; got {value!r}")


def validate(s: Scenario) -> None:
    """Semantic checks beyond types; raises ScenarioError naming the field."""
    _one_of(s.plant, PLANTS, "plant")
    _one_of(s.method, METHODS, "method")
    _one_of(s.hocbf.solver, SOLVERS, "hocbf.solver")
    _one_of(s.disturbance.model, DISTURBANCES, "disturbance.model")
    if not s.name.strip():
        raise ScenarioError("name: must not be empty")
    _positive(s.duration_s, "duration_s")
    _positive(s.control_dt_s, "control_dt_s")
    if s.control_dt_s > s.duration_s:
        raise ScenarioError(f"control_dt_s: {s.control_dt_s} is longer than duration_s {s.duration_s}")
    _positive(s.transient_s, "transient_s", allow_zero=True)
    for name in ("a_max_m_s2", "omega_max_rad_s", "v_min_m_s", "v_max_m_s"):
        _positive(getattr(s.bounds, name), f"bounds.{name}")
    if s.bounds.v_min_m_s >= s.bounds.v_max_m_s:
        raise ScenarioError(
            f"bounds.v_min_m_s: {s.bounds.v_min_m_s} must be below bounds.v_max_m_s {s.bounds.v_max_m_s}"
        )
    _positive(s.safety.d_s_m, "safety.d_s_m")
    _positive(s.safety.sensing_radius_m, "safety.sensing_radius_m")
    for name in ("k4", "k5", "k6", "slack_penalty"):
        _positive(getattr(s.hocbf, name), f"hocbf.{name}")
    if s.hocbf.k4_obstacle is not None:
        _positive(s.hocbf.k4_obstacle, "hocbf.k4_obstacle")
    for name in ("da_max_m_s2", "dw_max_rad_s"):
        _positive(getattr(s.disturbance_bounds, name), f"disturbance_bounds.{name}", allow_zero=True)
    if s.disturbance_bounds.da_max_m_s2 >= s.bounds.a_max_m_s2:
        raise ScenarioError("disturbance_bounds.da_max_m_s2: must be below bounds.a_max_m_s2, or no input is left")
    if s.disturbance_bounds.dw_max_rad_s >= s.bounds.omega_max_rad_s:
        raise ScenarioError("disturbance_bounds.dw_max_rad_s: must be below bounds.omega_max_rad_s, or no input "
                            "is left")
    _check_params("nominal", builders.nominal_params, s)
    _one_of(s.nominal.law, NOMINAL_LAWS, "nominal.law")
    if builders.nominal_law(s) == "lookahead":
        _check_params("lookahead", builders.lookahead_params, s)
    _check_params("observer", builders.observer_params, s)
    _positive(s.observer.converged_tol, "observer.converged_tol")
    d = s.disturbance
    _positive(d.a_amp_m_s2, "disturbance.a_amp_m_s2", allow_zero=True)
    _positive(d.omega_amp_rad_s, "disturbance.omega_amp_rad_s", allow_zero=True)
    _positive(d.rate_rad_s, "disturbance.rate_rad_s")
    _positive(d.hold_s, "disturbance.hold_s")
    if s.swarm_link.delay_ticks < 0:
        raise ScenarioError(f"swarm_link.delay_ticks: must be >= 0, got {s.swarm_link.delay_ticks}")
    _positive(s.swarm_link.max_age_s, "swarm_link.max_age_s")
    if s.kinematic.substeps < 1:
        raise ScenarioError(f"kinematic.substeps: must be >= 1, got {s.kinematic.substeps}")
    _validate_jsbsim_mavlink(s)
    _validate_baselines(s)
    _validate_uavs(s)
    _validate_leader(s)
    _validate_input_model(s)
    for k, o in enumerate(s.obstacle):
        _positive(o.radius_m, f"obstacle[{k}].radius_m")
        _positive(o.margin_m, f"obstacle[{k}].margin_m", allow_zero=True)
    try:
        s.comm_graph().check_spanning_tree()
    except GraphError as exc:
        raise ScenarioError(f"graph.edges: {exc}") from exc
    _check_initial_safety(s)
    _check_sensing_radius(s)


def guaranteed_sensing_radius_m(s: Scenario) -> float:
    """The smallest sensing radius [m] with which every collision row switches on inside its safe set.

    A pair row starts when r < R, at psi_bar_1 >= v_i (1 - pi) + v_j (1 - pi) + k4 (R - D_s) (the worst
    bearings, H(D) <= pi), so psi_bar_1 > 0 on entry for all speeds up to v_max needs
    R > D_s + 2 v_max (pi - 1) / k4.  An obstacle row starts when the clearance r - D_sO < R, at
    psi_bar_1 >= v_i (1 - pi) + k4 R, which needs only R > v_max (pi - 1) / k4.
    """
    return s.safety.d_s_m + 2.0 * s.bounds.v_max_m_s * (math.pi - 1.0) / s.hocbf.k4


def _check_sensing_radius(s: Scenario) -> None:
    need = guaranteed_sensing_radius_m(s)
    if not s.safety.sensing_radius_m > need:
        raise ScenarioError(
            f"safety.sensing_radius_m: {s.safety.sensing_radius_m} m is too small for the guarantee; a pair row must "
            f"switch on beyond d_s_m + 2 v_max_m_s (pi - 1) / k4 = {need:.2f} m"
        )


def _validate_input_model(s: Scenario) -> None:
    """[input_model] and [disturbance_observer]: an identified model that fits the scenario, and error bounds
    the inputs can cover.  The model's own checks are those of ``InputModel`` (with the scenario's a_max_m_s2
    and steady wind); here, what it cannot know: the speed bounds it must cover and the plant that measures the
    wind."""
    m, o, b = s.input_model, s.disturbance_observer, s.bounds
    if m is not None:
        if m.measured_wind and s.plant != "jsbsim":  # first: the model's own wind checks assume an air plant
            raise ScenarioError("input_model.measured_wind: needs plant = \"jsbsim\" (the wind comes from the "
                                "aircraft's air data)")
        _check_params("input_model", builders.reachable_inputs, s)
        speeds = m.a_min_speed_m_s
        if speeds[0] > b.v_min_m_s or speeds[-1] < b.v_max_m_s:
            raise ScenarioError(f"input_model.a_min_speed_m_s: the identified model covers {speeds[0]} .. "
                                f"{speeds[-1]} m/s, not the speed bounds {b.v_min_m_s} .. {b.v_max_m_s} m/s "
                                f"(measure it with {IDENTIFY_COMMAND})")
    if s.method == DOB_METHOD and o is None:
        raise ScenarioError(f"disturbance_observer: method {DOB_METHOD} needs this table (residual-rate bounds "
                            f"measured with {IDENTIFY_COMMAND})")
    if o is None:
        return
    for name in ("rate_a_m_s3", "rate_w_rad_s2", "tau_a_s", "tau_w_s", "nominal_tau_s"):
        _positive(getattr(o, name), f"disturbance_observer.{name}", allow_zero=True)
    if s.method != DOB_METHOD:
        return
    ea, ew = builders.assumed_bounds(s)
    # the deceleration the aircraft has mid-range (near v_min the speed row asks for acceleration anyway)
    v_c = 0.5 * (b.v_min_m_s + b.v_max_m_s)
    brake = -float(np.interp(v_c, m.a_min_speed_m_s, m.a_min_m_s2)) if m is not None else b.a_max_m_s2
    authority = min(brake, b.a_max_m_s2)
    if ea >= authority:
        source = "bounds.a_max_m_s2" + (f", -input_model.a_min_m_s2 at {v_c:g} m/s" if m is not None else "")
        raise ScenarioError(f"disturbance_observer.rate_a_m_s3: gives an error bound of {ea:.3f} m/s^2, not below "
                            f"the input authority {authority:.3f} m/s^2 ({source})")
    if ew >= b.omega_max_rad_s:
        raise ScenarioError(f"disturbance_observer.rate_w_rad_s2: gives an error bound of {ew:.3f} rad/s, not "
                            f"below bounds.omega_max_rad_s {b.omega_max_rad_s}")
    if m is not None:
        v = s.leader.speed_m_s
        for k, seg in enumerate(s.leader.segments):
            reach = float(np.interp(v, m.a_min_speed_m_s, m.a_min_m_s2))
            if seg.a_m_s2 < reach:
                raise ScenarioError(f"leader.segments[{k}].a_m_s2: {seg.a_m_s2} is below what the aircraft can "
                                    f"reach at {v:.1f} m/s (input_model.a_min_m_s2 gives {reach:.3f})")
            v += seg.a_m_s2 * seg.duration_s


def _validate_baselines(s: Scenario) -> None:
    """[potential_field], [dmpc], [adversary]: signs, and the MPC horizon the comparison requires."""
    _check_params("potential_field", builders.potential_field_params, s)
    _check_params("dmpc", builders.dmpc_params, s)
    m = s.dmpc
    if m.horizon_steps < DMPC_MIN_HORIZON_STEPS or m.horizon_steps * m.step_s < DMPC_MIN_HORIZON_S - 1e-9:
        raise ScenarioError(
            f"dmpc.horizon_steps: the horizon must have >= {DMPC_MIN_HORIZON_STEPS} steps and last"
            f" >= {DMPC_MIN_HORIZON_S} s, got {m.horizon_steps} x {m.step_s} s"
        )
    a = s.adversary
    for name in ("hold_s", "lookahead_s", "lookahead_step_s"):
        _positive(getattr(a, name), f"adversary.{name}")
    if a.lookahead_step_s > a.lookahead_s:
        raise ScenarioError("adversary.lookahead_step_s: must not exceed adversary.lookahead_s")


def _check_airspeed_floor(floor_m_s: float | None, aircraft: str) -> None:
    """``[jsbsim] autopilot_airspeed_min_m_s``: inside the plant's airspeed envelope and below the speed loop's
    ceiling (a floor at or below the envelope's minimum would let the aircraft fly where the plant reports an
    envelope event)."""
    gains = AUTOPILOT_GAINS.get(aircraft)
    if floor_m_s is None or gains is None:  # an unknown aircraft is reported by its own check
        return
    low, high = EnvelopeLimits().min_airspeed_m_s, gains.airspeed_ref_max_m_s
    if not low < floor_m_s < high:
        raise ScenarioError(f"jsbsim.autopilot_airspeed_min_m_s: must be above the envelope's minimum airspeed "
                            f"{low} m/s and below the speed loop's ceiling {high} m/s, got {floor_m_s}")


def _validate_jsbsim_mavlink(s: Scenario) -> None:
    """[jsbsim], [mavlink] and the swarm link's loss (used by ``plant = "jsbsim"`` runs)."""
    if not 0.0 <= s.swarm_link.loss_prob < 1.0:
        raise ScenarioError(f"swarm_link.loss_prob: must be in [0, 1), got {s.swarm_link.loss_prob}")
    j = s.jsbsim
    _one_of(j.turbulence, TURBULENCE_KINDS, "jsbsim.turbulence")
    _one_of(j.autopilot, AUTOPILOT_KINDS, "jsbsim.autopilot")
    if s.plant == "jsbsim":
        _check_aircraft(j.aircraft)
    for name in ("physics_dt_s", "autopilot_rate_hz", "altitude_m"):
        _positive(getattr(j, name), f"jsbsim.{name}")
    if not 0 <= j.turbulence_severity <= 7:
        raise ScenarioError(f"jsbsim.turbulence_severity: must be 0..7, got {j.turbulence_severity}")
    _check_airspeed_floor(j.autopilot_airspeed_min_m_s, j.aircraft)
    steps = s.control_dt_s / j.physics_dt_s
    if s.plant == "jsbsim" and abs(steps - round(steps)) > 1e-6:
        raise ScenarioError(
            f"jsbsim.physics_dt_s: control_dt_s {s.control_dt_s} is not a whole number of {j.physics_dt_s} s steps"
        )
    m = s.mavlink
    _one_of(m.clock, CLOCK_MODES, "mavlink.clock")
    _one_of(m.command_profile, COMMAND_PROFILES, "mavlink.command_profile")
    for name in ("plant_base_port", "swarm_base_port"):
        port = getattr(m, name)
        if port != AUTO_PORT and not 1024 <= port <= 65535 - len(s.uav):
            raise ScenarioError(f"mavlink.{name}: must be 0 (a free block) or in 1024..{65535 - len(s.uav)}, "
                                f"got {port}")
    if (s.plant == "jsbsim" and AUTO_PORT not in (m.plant_base_port, m.swarm_base_port)
            and abs(m.plant_base_port - m.swarm_base_port) <= len(s.uav)):
        raise ScenarioError("mavlink.swarm_base_port: its port range overlaps mavlink.plant_base_port's")
    for name in ("aux_every_ticks", "plants_per_process", "agents_per_process"):
        _positive(getattr(m, name), f"mavlink.{name}")
    for name in ("guided_lead_s", "resend_s", "timeout_s", "failsafe_after_s", "failsafe_wait_s", "speedup"):
        _positive(getattr(m, name), f"mavlink.{name}")
    if m.failsafe_after_s > MAX_FAILSAFE_AFTER_S:
        raise ScenarioError(f"mavlink.failsafe_after_s: must be at most {MAX_FAILSAFE_AFTER_S} s (the link-loss "
                            f"rule), got {m.failsafe_after_s}")
    if not 0.0 <= m.busy_wait_s < m.resend_s:
        raise ScenarioError(f"mavlink.busy_wait_s: must be >= 0 and below mavlink.resend_s ({m.resend_s}), "
                            f"got {m.busy_wait_s}")
    if m.failsafe_wait_s >= m.timeout_s:
        raise ScenarioError(f"mavlink.failsafe_wait_s: must be below mavlink.timeout_s ({m.timeout_s}), "
                            f"got {m.failsafe_wait_s}")
    _one_of(m.signing, SIGNING_MODES, "mavlink.signing")
    if m.signing == "off" and m.signing_key_file:
        raise ScenarioError("mavlink.signing_key_file: given while mavlink.signing is \"off\"")
    if m.signing_key_file:
        try:
            m.signing_key()
        except SigningError as exc:
            raise ScenarioError(f"mavlink.signing_key_file: {exc}") from None
    ms = s.control_dt_s * 1000.0
    if s.plant == "jsbsim" and abs(ms - round(ms)) > 1e-9:
        raise ScenarioError(f"control_dt_s: {s.control_dt_s} must be a whole number of milliseconds (time_boot_ms)")
    if s.plant == "jsbsim" and s.method not in MAVLINK_METHODS:
        raise ScenarioError(f"method: {s.method!r} does not run over MAVLink yet; use one of "
                            f"{', '.join(MAVLINK_METHODS)}")


def _check_aircraft(name: str) -> None:
    """``jsbsim.aircraft`` names a model of this project: ``aircraft/<name>/<name>.xml`` and its engines."""
    from aircraft.jsbsim_plant import PROJECT_ROOT, JsbsimModelError, check_model_files  # imports jsbsim

    if not AIRCRAFT_NAME.fullmatch(name):
        raise ScenarioError(f"jsbsim.aircraft: {name!r} is not a model name (letters, digits, _ and -)")
    try:
        check_model_files(PROJECT_ROOT, name)
    except JsbsimModelError as exc:
        known = sorted(d.name for d in (PROJECT_ROOT / "aircraft").iterdir() if (d / f"{d.name}.xml").is_file())
        raise ScenarioError(f"jsbsim.aircraft: unknown or broken aircraft {name!r} ({exc.args[0].split(':')[0]});"
                            f" known: {', '.join(known)}") from exc


def _validate_uavs(s: Scenario) -> None:
    if not s.uav:
        raise ScenarioError("uav: at least one [[uav]] table is needed")
    ids = [u.id for u in s.uav]
    if sorted(ids) != list(range(1, len(ids) + 1)) or ids != sorted(ids):
        raise ScenarioError(f"uav.id: ids must be 1..{len(ids)} in order, got {ids}")
    for k, u in enumerate(s.uav):
        if not s.bounds.v_min_m_s <= u.speed_m_s <= s.bounds.v_max_m_s:
            raise ScenarioError(
                f"uav[{k}].speed_m_s: {u.speed_m_s} is outside [{s.bounds.v_min_m_s}, {s.bounds.v_max_m_s}]"
            )


def _validate_leader(s: Scenario) -> None:
    """The leader's speed leaves the law its catch-up room: alpha1 (paper) or the speed margin (lookahead)."""
    room, room_key = ((s.nominal.alpha1_m_s, "nominal.alpha1_m_s") if builders.nominal_law(s) == "paper"
                      else (s.lookahead.speed_margin_m_s, "lookahead.speed_margin_m_s"))
    lo = s.bounds.v_min_m_s + room
    hi = s.bounds.v_max_m_s - room
    if not s.leader.segments:
        raise ScenarioError("leader.segments: at least one segment is needed")
    v = s.leader.speed_m_s
    if not lo <= v <= hi:
        raise ScenarioError(f"leader.speed_m_s: {v} is outside [{lo}, {hi}] (speed bounds less {room_key})")
    for k, seg in enumerate(s.leader.segments):
        path = f"leader.segments[{k}]"
        _positive(seg.duration_s, f"{path}.duration_s")
        if abs(seg.a_m_s2) > s.bounds.a_max_m_s2:
            raise ScenarioError(f"{path}.a_m_s2: |{seg.a_m_s2}| exceeds bounds.a_max_m_s2 {s.bounds.a_max_m_s2}")
        if abs(seg.omega_rad_s) > s.bounds.omega_max_rad_s:
            raise ScenarioError(
                f"{path}.omega_rad_s: |{seg.omega_rad_s}| exceeds bounds.omega_max_rad_s {s.bounds.omega_max_rad_s}"
            )
        v += seg.a_m_s2 * seg.duration_s
        if not lo - 1e-9 <= v <= hi + 1e-9:
            raise ScenarioError(f"{path}.a_m_s2: the leader's speed reaches {v:.3f}, outside [{lo}, {hi}]")


def _check_initial_safety(s: Scenario) -> None:
    """h(0) > 0 is required (error); psi_bar_1(0) > 0 is needed by the guarantee (warning)."""
    x0 = s.initial_state()
    pos, spd, crs = x0[:, :2], x0[:, 2], x0[:, 3]
    obst = s.obstacles()
    if obst.m:
        clear = obst.clearance_m(pos)
        i, k = np.unravel_index(np.argmin(clear), clear.shape)
        if clear[i, k] <= 0:
            raise ScenarioError(
                f"uav[{i}].start_ned_m: starts inside obstacle[{k}]'s safety circle (clearance {clear[i, k]:.2f} m)"
            )
        geo = barrier_geometry(
            pos, spd, crs, np.broadcast_to(obst.centre_m, (len(spd), obst.m, 2)),
            np.zeros((len(spd), obst.m)), np.zeros((len(spd), obst.m)), obst.safe_radius_m[None, :],
        )
        k4 = s.hocbf.k4 if s.hocbf.k4_obstacle is None else s.hocbf.k4_obstacle
        psi = psi_bar_1(geo, spd, np.zeros((len(spd), obst.m)), k4)
        for i, k in zip(*np.nonzero(psi <= 0), strict=True):
            log.warning(
                "uav[%d] vs obstacle[%d]: psi_bar_1(0) = %.3f <= 0, outside the guaranteed set", i, k, psi[i, k]
            )
    # psi_bar_1 > 0 beyond the guaranteed sensing radius (guaranteed_sensing_radius_m), so only the pairs within
    # it are checked: a grid search finds them in O(N), which keeps a 10^4-UAV swarm's check to seconds
    near = sense_uavs(pos, spd, crs, max(guaranteed_sensing_radius_m(s), s.safety.d_s_m) * (1.0 + PAIR_RADIUS_SLACK))
    rows, slots = np.nonzero(near.valid)
    pairs = sorted({(int(i), int(near.ids[i, kk])) for i, kk in zip(rows, slots, strict=True) if near.ids[i, kk] > i})
    first, second = np.array(pairs, dtype=int).reshape(-1, 2).T
    r = np.hypot(*(pos[first] - pos[second]).T)
    inside = np.flatnonzero(r <= s.safety.d_s_m)
    if inside.size:
        i, j, rr = first[inside[0]], second[inside[0]], r[inside[0]]
        raise ScenarioError(
            f"uav[{j}].start_ned_m: starts {rr:.2f} m from uav[{i}], inside safety.d_s_m {s.safety.d_s_m}"
        )
    geo = barrier_geometry(pos[first], spd[first], crs[first], pos[second][:, None, :], spd[second][:, None],
                           crs[second][:, None], s.safety.d_s_m)
    psi = psi_bar_1(geo, spd[first], spd[second][:, None], s.hocbf.k4)[:, 0]
    for m in np.flatnonzero(psi <= 0):
        log.warning("uav[%d] vs uav[%d]: psi_bar_1(0) = %.3f <= 0, outside the guaranteed set", first[m], second[m],
                    psi[m])
