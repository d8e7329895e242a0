"""JSBSim plant: N fixed-wing UAVs, one ``FGFDMExec`` each, flown by the inner-loop autopilot.

Frame and units follow :mod:`aircraft.base`: local NED (horizontal part) about a home point, x = north
[m], y = east [m], course over ground clockwise from north [rad], ``v`` = ground speed [m/s],
``omega`` = course-over-ground rate [rad/s] (positive = right turn).

The controller commands the ground-speed acceleration ``a`` and the course rate ``omega``. The autopilot
(:mod:`aircraft.autopilot`) integrates ``a`` into a ground-speed reference and, by default, its throttle
loop **tracks ground speed** (the controller's ``v``), the airspeed only being guarded against stall and
overspeed; ``AutopilotGains.speed_loop_ground = False`` makes it hold the equivalent airspeed instead.
What the aircraft fails to follow is reported by :meth:`JsbsimPlant.telemetry` as the paper's
disturbance: ``v' - a_cmd`` and ``course' - omega_cmd``, measured over each :meth:`step`.

The model is loaded from this project's own folder (``<repo>/aircraft/<name>/<name>.xml`` with
``Engines/``), JSBSim writes no files and its console is kept quiet.
"""

from __future__ import annotations

import logging
import math
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path

import jsbsim
import numpy as np

from aircraft.autopilot import Autopilot, AutopilotGains, AutopilotInput, SurfaceCommands
from aircraft.base import PlanarState, Plant, PlantError, PlantEvent, PlantTelemetry
from aircraft.fcs_autopilot import FcsAutopilot, install_model
from aircraft.geodesy import LocalTangent
from aircraft.jsbsim_config import (
    AUTOPILOT_GAINS,
    TURBULENCE_TYPES,
    EnvelopeLimits,
    JsbsimPlantConfig,
)
from controller.geometry import wrap_angle

log = logging.getLogger(__name__)

M_PER_FT = 0.3048

PROJECT_ROOT = Path(__file__).resolve().parent.parent
"""Folder that holds ``aircraft/`` (the JSBSim root directory of this project)."""

THROTTLE_RAMP_S = 0.3
"""In-air start: during the spin-up the throttle is ramped as thr * max(floor, (t / ramp)^2) to avoid the
propeller reaction-torque kick of a propeller starting at 0 rpm (data sheet section 4)."""
THROTTLE_RAMP_FLOOR = 1e-5
PROPELLER_SPINUP_S = 1.0
"""Length of the hidden propeller spin-up before the flight starts (the ramp, then trim throttle)."""

EXTRAS_KEYS = (
    *("altitude_m", "airspeed_m_s", "climb_rate_m_s", "roll_rad", "pitch_rad", "yaw_rad"),
    *("p_rad_s", "q_rad_s", "r_rad_s", "sideslip_rad", "alpha_rad", "throttle", "lat_deg", "lon_deg"),
    *("down_m", "velocity_down_m_s", "gust_north_m_s", "gust_east_m_s", "gust_down_m_s"),
    *("bank_ref_rad", "airspeed_ref_m_s", "alive"),
)
"""Keys of :attr:`PlantTelemetry.extras`, in this order (SI units, rad; ``alive`` is 1.0 or 0.0)."""

NAN_EVENT = "nan"
STALL_EVENT = "stall"
ALTITUDE_LOSS_EVENT = "altitude_loss"
ENVELOPE_EVENT = "envelope"


class JsbsimModelError(PlantError):
    """The aircraft model (or one of its engine files) is missing or cannot be parsed/loaded."""


MEASURED_PROPERTIES = (
    "velocities/vt-fps", "velocities/v-north-fps", "velocities/v-east-fps", "position/h-sl-ft",
    "velocities/h-dot-fps", "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad", "velocities/p-rad_sec",
    "velocities/q-rad_sec", "velocities/r-rad_sec", "aero/beta-rad",
)
"""What the autopilot reads every tick, in the order of :meth:`Autopilot.update_values`'s inputs (JSBSim units)."""
STATE_PROPERTIES = ("position/lat-geod-deg", "position/long-gc-deg", "velocities/v-north-fps",
                    "velocities/v-east-fps", "position/h-sl-ft")
EVENT_PROPERTIES = ("aero/alpha-rad", "velocities/vt-fps", "position/h-sl-ft", "attitude/phi-rad",
                    "attitude/theta-rad")
EXTRA_PROPERTIES = (
    "position/h-sl-ft", "velocities/vt-fps", "velocities/h-dot-fps", "attitude/phi-rad", "attitude/theta-rad",
    "attitude/psi-rad", "velocities/p-rad_sec", "velocities/q-rad_sec", "velocities/r-rad_sec", "aero/beta-rad",
    "aero/alpha-rad", "fcs/throttle-pos-norm", "position/lat-geod-deg", "position/long-gc-deg",
    "velocities/v-down-fps", "atmosphere/total-wind-north-fps", "atmosphere/total-wind-east-fps",
    "atmosphere/total-wind-down-fps",
)
KINEMATIC_PROPERTIES = ("position/h-sl-ft", "velocities/v-down-fps")
#: The wind the aircraft flies in, steady plus turbulence: what ideal air data give (ground minus air velocity).
WIND_PROPERTIES = ("atmosphere/total-wind-north-fps", "atmosphere/total-wind-east-fps")
COMMAND_PROPERTIES = ("fcs/elevator-cmd-norm", "fcs/aileron-cmd-norm", "fcs/rudder-cmd-norm",
                      "fcs/throttle-cmd-norm")
"""Surface commands, in the order of :class:`SurfaceCommands`."""


class _FdmIo:
    """Property nodes of one ``FGFDMExec``, looked up once: reading a node is about 2x and writing one about
    10x cheaper than ``fdm[name]`` (which resolves the path string on every call); the values are the same."""

    def __init__(self, fdm: jsbsim.FGFDMExec) -> None:
        pm = fdm.get_property_manager()

        def getters(paths: tuple[str, ...]) -> tuple:
            nodes = []
            for path in paths:
                node = pm.get_node(path, False)
                if node is None:
                    raise JsbsimModelError(f"JSBSim property {path!r} does not exist in this model")
                nodes.append(node)
            return tuple(nodes)

        self.measured = tuple(n.get_double_value for n in getters(MEASURED_PROPERTIES))
        self.state = tuple(n.get_double_value for n in getters(STATE_PROPERTIES))
        self.events = tuple(n.get_double_value for n in getters(EVENT_PROPERTIES))
        self.extras = tuple(n.get_double_value for n in getters(EXTRA_PROPERTIES))
        self.kinematic = tuple(n.get_double_value for n in getters(KINEMATIC_PROPERTIES))
        self.wind = tuple(n.get_double_value for n in getters(WIND_PROPERTIES))
        self.commands = tuple(n.set_double_value for n in getters(COMMAND_PROPERTIES))

    def write(self, elevator: float, aileron: float, rudder: float, throttle: float) -> None:
        set_e, set_a, set_r, set_t = self.commands
        set_e(elevator)
        set_a(aileron)
        set_r(rudder)
        set_t(throttle)


def check_model_files(root: Path, name: str) -> Path:
    """Check that ``root/aircraft/<name>/<name>.xml`` and its engine files exist and parse.

    Returns the model path; raises :class:`JsbsimModelError` naming the offending file.
    """
    model_dir = root / "aircraft" / name
    model = model_dir / f"{name}.xml"
    if not model.is_file():
        raise JsbsimModelError(f"JSBSim model file not found: {model}")
    try:
        tree = ET.parse(model)
    except ET.ParseError as err:
        raise JsbsimModelError(f"JSBSim model file is not valid XML: {model}: {err}") from err
    if tree.getroot().tag != "fdm_config":
        raise JsbsimModelError(f"JSBSim model file has no <fdm_config> root: {model}")
    for tag in ("engine", "thruster"):
        for elem in tree.getroot().iter(tag):
            ref = elem.get("file")
            if not ref:
                continue
            path = model_dir / "Engines" / f"{ref}.xml"
            if not path.is_file():
                raise JsbsimModelError(f"JSBSim {tag} file not found: {path} (named in {model})")
            try:
                ET.parse(path)
            except ET.ParseError as err:
                raise JsbsimModelError(f"JSBSim {tag} file is not valid XML: {path}: {err}") from err
    return model


def _quiet_fdm(root: Path) -> jsbsim.FGFDMExec:
    """An FGFDMExec built without JSBSim's start-up banner."""
    base = jsbsim.FGJSBBase()
    previous = base.debug_lvl
    base.debug_lvl = 0
    try:
        fdm = jsbsim.FGFDMExec(str(root))
    finally:
        base.debug_lvl = previous
    fdm.set_debug_level(0)
    return fdm


class JsbsimPlant(Plant):
    """N JSBSim aircraft with their autopilots behind the :class:`~aircraft.base.Plant` interface.

    ``step(a, omega, dt_s)`` needs ``dt_s`` to be a whole number of physics steps; the autopilot runs
    every ``1 / autopilot_rate_hz`` seconds of plant time on a clock shared by all steps.
    """

    def __init__(self, config: JsbsimPlantConfig, root_dir: Path | str | None = None) -> None:
        self.config = config
        root = PROJECT_ROOT if root_dir is None else Path(root_dir)
        model_path = check_model_files(root, config.aircraft)
        gains = config.gains if config.gains is not None else AUTOPILOT_GAINS.get(config.aircraft)
        if gains is None:
            raise PlantError(
                f"no autopilot gains for aircraft {config.aircraft!r}; pass JsbsimPlantConfig.gains"
            )
        self._n = config.n_uav
        self._dt = float(config.physics_dt_s)
        self._ap_every = round(1.0 / (config.autopilot_rate_hz * self._dt))
        self._tangent = LocalTangent(config.home_lat_deg, config.home_lon_deg)
        self._alt_ref = config.altitudes_m()
        self._tick = 0
        self._time = 0.0
        self._events: list[PlantEvent] = []
        self._active: dict[tuple[int, str], bool] = {}
        self._alive = np.ones(self._n, dtype=bool)
        self._closed = False
        self._fdms: list[jsbsim.FGFDMExec] = []
        self._autopilots: list[Autopilot | FcsAutopilot] = []
        self._io: list[_FdmIo] = []
        self._fcs = config.autopilot == "fcs"
        seeds = config.instance_seeds()
        try:
            if self._fcs:
                # the model with the generated autopilot system, in a folder that lives while the models load
                with tempfile.TemporaryDirectory(prefix="fcs_autopilot_") as tmp:
                    install_model(root, config.aircraft, Path(tmp), gains, self._ap_every)
                    for i in range(self._n):
                        self._fdms.append(self._build(i, Path(tmp), model_path, seeds[i], gains))
            else:
                for i in range(self._n):
                    self._fdms.append(self._build(i, root, model_path, seeds[i], gains))
        except BaseException:
            self.close()
            raise
        self._state = self._read_state()
        self._disturbance = (np.full(self._n, np.nan), np.full(self._n, np.nan))
        self._telemetry: PlantTelemetry | None = None
        log.info(
            "JSBSim plant: %d x %s, physics dt %.4f s, %s autopilot %.0f Hz, turbulence %s",
            self._n,
            config.aircraft,
            self._dt,
            config.autopilot,
            config.autopilot_rate_hz,
            config.turbulence,
        )

    # ---- construction ---------------------------------------------------------------------
    def _build(
        self, i: int, root: Path, model_path: Path, seed: int, gains: AutopilotGains
    ) -> jsbsim.FGFDMExec:
        cfg = self.config
        fdm = _quiet_fdm(root)
        try:
            ok = fdm.load_model(cfg.aircraft)
        except jsbsim.BaseError as err:
            raise JsbsimModelError(f"JSBSim could not load model file {model_path}: {err}") from err
        if not ok:
            raise JsbsimModelError(
                f"JSBSim could not load model file {model_path} (load_model returned False)"
            )
        fdm.set_dt(self._dt)

        # initial ground velocity, air velocity and attitude (level, trimmed, no sideslip)
        ap = Autopilot(gains, self._ap_every * self._dt)
        fcs_ap = FcsAutopilot(fdm, gains, ap.dt_s, cfg.home_alt_m) if self._fcs else None
        v_n = cfg.speed_m_s[i] * math.cos(cfg.course_rad[i])
        v_e = cfg.speed_m_s[i] * math.sin(cfg.course_rad[i])
        air_n, air_e, air_d = v_n - cfg.wind_north_m_s, v_e - cfg.wind_east_m_s, -cfg.wind_down_m_s
        airspeed = math.sqrt(air_n**2 + air_e**2 + air_d**2)
        if airspeed < cfg.envelope.stall_airspeed_m_s:
            raise PlantError(f"UAV {i}: initial airspeed {airspeed:.1f} m/s is below the stall speed")
        heading = math.atan2(air_e, air_n)
        gamma_air = math.asin(-air_d / airspeed)
        lat, lon = self._tangent.to_geodetic_deg(cfg.north_m[i], cfg.east_m[i])
        ic = {
            "ic/lat-geod-deg": lat,
            "ic/long-gc-deg": lon,
            "ic/terrain-elevation-ft": cfg.home_alt_m / M_PER_FT,
            "ic/h-sl-ft": (cfg.home_alt_m + self._alt_ref[i]) / M_PER_FT,
            "ic/psi-true-rad": heading,
            "ic/theta-rad": gamma_air + ap.trim_alpha_rad(airspeed),
            "ic/phi-rad": 0.0,
            "ic/vw-north-fps": cfg.wind_north_m_s / M_PER_FT,
            "ic/vw-east-fps": cfg.wind_east_m_s / M_PER_FT,
            "ic/vw-down-fps": cfg.wind_down_m_s / M_PER_FT,
            "ic/vn-fps": v_n / M_PER_FT,
            "ic/ve-fps": v_e / M_PER_FT,
            "ic/vd-fps": 0.0,
        }
        trim = ap.trim_surfaces(airspeed)
        # Spin the propeller up first (throttle ramp against the reaction-torque kick), then put the
        # aircraft back at its initial condition: run_ic re-initialises the flight state but keeps the
        # propeller turning, so the flight starts at trim rpm with trim throttle and no transient.
        for name, value in ic.items():
            fdm[name] = value
        self._write(fdm, trim, throttle_scale=THROTTLE_RAMP_FLOOR)
        if not fdm.run_ic():
            raise PlantError(f"UAV {i}: JSBSim run_ic failed")
        spinup_steps = round(PROPELLER_SPINUP_S / self._dt)
        for k in range(spinup_steps):
            if fcs_ap is not None and k == spinup_steps - (self._ap_every - 1):
                # JSBSim runs an execrate-N channel on the N-th frame it is on for: switched on N - 1 frames
                # early (it computes nothing in them), it runs on the flight's first frame as the Python loop
                fcs_ap.engage(True)
            frac = min(1.0, k * self._dt / THROTTLE_RAMP_S)
            fdm["fcs/throttle-cmd-norm"] = trim.throttle * max(THROTTLE_RAMP_FLOOR, frac * frac)
            fdm.run()
        for name, value in ic.items():
            fdm[name] = value
        self._write(fdm, trim)
        if not fdm.run_ic():
            raise PlantError(f"UAV {i}: JSBSim run_ic failed")
        fdm["simulation/randomseed"] = seed
        fdm["atmosphere/randomseed"] = seed
        fdm["atmosphere/wind-north-fps"] = cfg.wind_north_m_s / M_PER_FT
        fdm["atmosphere/wind-east-fps"] = cfg.wind_east_m_s / M_PER_FT
        fdm["atmosphere/wind-down-fps"] = cfg.wind_down_m_s / M_PER_FT
        # turbulence only after run_ic (Tustin set before it gives NaN on the first step)
        kind = TURBULENCE_TYPES[cfg.turbulence]
        fdm["atmosphere/turb-type"] = kind
        if kind:
            fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = cfg.w20_m_s() / M_PER_FT
            fdm["atmosphere/turbulence/milspec/severity"] = cfg.turbulence_severity
        if fcs_ap is None:
            ap.reset(self._measure(fdm), altitude_ref_m=self._alt_ref[i])
            self._autopilots.append(ap)
        else:
            fcs_ap.reset(self._measure(fdm), self._alt_ref[i], cfg.wind_north_m_s, cfg.wind_east_m_s)
            fcs_ap.engage(True)
            self._autopilots.append(fcs_ap)
        self._io.append(_FdmIo(fdm))
        return fdm

    # ---- I/O with one FGFDMExec -------------------------------------------------------------
    @staticmethod
    def _write(fdm: jsbsim.FGFDMExec, cmd: SurfaceCommands, throttle_scale: float = 1.0) -> None:
        """Surface commands by property name (construction only; the loop writes through :class:`_FdmIo`)."""
        fdm["fcs/elevator-cmd-norm"] = cmd.elevator
        fdm["fcs/aileron-cmd-norm"] = cmd.aileron
        fdm["fcs/rudder-cmd-norm"] = cmd.rudder
        fdm["fcs/throttle-cmd-norm"] = cmd.throttle * throttle_scale

    def _measure(self, fdm: jsbsim.FGFDMExec) -> AutopilotInput:
        v_n = fdm["velocities/v-north-fps"] * M_PER_FT
        v_e = fdm["velocities/v-east-fps"] * M_PER_FT
        return AutopilotInput(
            airspeed_m_s=fdm["velocities/vt-fps"] * M_PER_FT,
            ground_speed_m_s=math.hypot(v_n, v_e),
            course_rad=math.atan2(v_e, v_n),
            altitude_m=fdm["position/h-sl-ft"] * M_PER_FT - self.config.home_alt_m,
            climb_rate_m_s=fdm["velocities/h-dot-fps"] * M_PER_FT,
            roll_rad=fdm["attitude/phi-rad"],
            pitch_rad=fdm["attitude/theta-rad"],
            yaw_rad=fdm["attitude/psi-rad"],
            p_rad_s=fdm["velocities/p-rad_sec"],
            q_rad_s=fdm["velocities/q-rad_sec"],
            r_rad_s=fdm["velocities/r-rad_sec"],
            sideslip_rad=fdm["aero/beta-rad"],
            wind_north_m_s=self.config.wind_north_m_s,
            wind_east_m_s=self.config.wind_east_m_s,
        )

    # ---- Plant interface --------------------------------------------------------------------
    @property
    def n_uav(self) -> int:
        return self._n

    @property
    def time_s(self) -> float:
        return self._time

    @property
    def physics_dt_s(self) -> float:
        return self._dt

    @property
    def autopilots(self) -> tuple[Autopilot | FcsAutopilot, ...]:
        """The autopilot of every UAV (read their ``status`` for internal references): an
        :class:`~aircraft.autopilot.Autopilot`, or with ``autopilot = "fcs"`` an
        :class:`~aircraft.fcs_autopilot.FcsAutopilot`."""
        return tuple(self._autopilots)

    def state(self) -> PlanarState:
        s = self._state
        return PlanarState(s.north_m.copy(), s.east_m.copy(), s.speed_m_s.copy(), s.course_rad.copy())

    def step(self, a_cmd_m_s2: np.ndarray, omega_cmd_rad_s: np.ndarray, dt_s: float) -> None:
        """Advance every UAV by ``dt_s`` [s] (whole physics steps) under (a, omega), each of shape (N,)."""
        if self._closed:
            raise PlantError("JsbsimPlant.step after close()")
        a = np.asarray(a_cmd_m_s2, dtype=float)
        om = np.asarray(omega_cmd_rad_s, dtype=float)
        if a.shape != (self._n,):
            a = np.broadcast_to(a, (self._n,))
        if om.shape != (self._n,):
            om = np.broadcast_to(om, (self._n,))
        n_steps = round(dt_s / self._dt)
        if n_steps < 1 or abs(n_steps * self._dt - dt_s) > 1e-9 * max(1.0, dt_s):
            raise PlantError(f"step dt_s={dt_s} is not a whole number of physics steps of {self._dt} s")
        a_list = a.tolist()
        om_list = om.tolist()
        if not all(map(math.isfinite, a_list)) or not all(map(math.isfinite, om_list)):
            raise PlantError("non-finite (a, omega) command")
        before = self._state
        ap_every = self._ap_every
        wind_n = self.config.wind_north_m_s
        wind_e = self.config.wind_east_m_s
        home_alt = self.config.home_alt_m
        hypot, atan2 = math.hypot, math.atan2
        for i, fdm in enumerate(self._fdms):
            if not self._alive[i]:
                continue
            if self._fcs:
                # the loop runs inside JSBSim; it only needs this step's command
                self._autopilots[i].command(a_list[i], om_list[i])
                run = fdm.run
                for _ in range(n_steps):
                    run()
                continue
            update = self._autopilots[i].update_values
            io = self._io[i]
            g_va, g_vn, g_ve, g_h, g_hdot, g_phi, g_theta, g_psi, g_p, g_q, g_r, g_beta = io.measured
            write = io.write
            run = fdm.run
            a_i = a_list[i]
            om_i = om_list[i]
            tick = self._tick
            for _ in range(n_steps):
                if tick % ap_every == 0:
                    # the arithmetic of _measure, on cached nodes
                    v_n = g_vn() * M_PER_FT
                    v_e = g_ve() * M_PER_FT
                    write(*update(
                        g_va() * M_PER_FT, hypot(v_n, v_e), atan2(v_e, v_n), g_h() * M_PER_FT - home_alt,
                        g_hdot() * M_PER_FT, g_phi(), g_theta(), g_psi(), g_p(), g_q(), g_r(), g_beta(),
                        wind_n, wind_e, a_i, om_i,
                    ))
                run()
                tick += 1
        self._tick += n_steps
        self._time = self._tick * self._dt
        after = self._read_state(previous=before)
        self._state = after
        d_a = (after.speed_m_s - before.speed_m_s) / dt_s - a
        d_om = wrap_angle(after.course_rad - before.course_rad) / dt_s - om
        dead = ~self._alive
        d_a[dead] = np.nan
        d_om[dead] = np.nan
        self._disturbance = (d_a, d_om)
        self._telemetry = None
        self._check_events()

    def run_physics_only(self, n_steps: int) -> None:
        """``n_steps`` JSBSim steps of every UAV with no autopilot and no state read (the surfaces stay where they
        were): the JSBSim-only limit the benchmarks compare against.  The plant's own clock does not move."""
        for fdm in self._fdms:
            run = fdm.run
            for _ in range(n_steps):
                run()

    def telemetry(self) -> PlantTelemetry:
        """Disturbance over the last step (shape (N,), NaN before the first step) and extras.

        extras (shape (N,) each): altitude_m, airspeed_m_s, climb_rate_m_s, roll_rad, pitch_rad, yaw_rad,
        p_rad_s, q_rad_s, r_rad_s, sideslip_rad, alpha_rad, throttle, lat_deg, lon_deg, down_m,
        velocity_down_m_s, gust_north_m_s, gust_east_m_s, gust_down_m_s, bank_ref_rad, airspeed_ref_m_s,
        alive (1.0 / 0.0). Built on first call after a step (reading it costs about as much as a step).
        """
        if self._telemetry is None:
            d_a, d_om = self._disturbance
            self._telemetry = PlantTelemetry(d_a.copy(), d_om.copy(), self._read_extras())
        return self._telemetry

    def disturbance(self) -> tuple[np.ndarray, np.ndarray]:
        """(v' - a_cmd [m/s^2], course' - omega_cmd [rad/s]) over the last step, shape (N,) each: the
        disturbance of :meth:`telemetry` without reading the extras."""
        d_a, d_om = self._disturbance
        return d_a.copy(), d_om.copy()

    def events(self) -> list[PlantEvent]:
        out, self._events = self._events, []
        return out

    def close(self) -> None:
        """Release the JSBSim instances; idempotent."""
        if self._closed:
            return
        self._closed = True
        self._fdms.clear()
        self._autopilots.clear()
        self._io.clear()

    # ---- internals --------------------------------------------------------------------------
    def _read_state(self, previous: PlanarState | None = None) -> PlanarState:
        rows = []
        isfinite = math.isfinite
        prev = None
        for i in range(len(self._fdms)):
            g_lat, g_lon, g_vn, g_ve, g_h = self._io[i].state
            lat, lon, vn, ve, h = g_lat(), g_lon(), g_vn(), g_ve(), g_h()
            north, east = self._tangent.to_ned_m(lat, lon)
            v_n = vn * M_PER_FT
            v_e = ve * M_PER_FT
            row = (north, east, math.hypot(v_n, v_e), math.atan2(v_e, v_n))
            if not (isfinite(row[0]) and isfinite(row[1]) and isfinite(row[2]) and isfinite(row[3])
                    and isfinite(h)):
                if self._alive[i]:
                    self._alive[i] = False
                    self._events.append(
                        PlantEvent(self._time, i, NAN_EVENT, "JSBSim state became NaN; UAV frozen")
                    )
                    log.error("UAV %d: JSBSim state became NaN at t=%.3f s; frozen", i, self._time)
                if previous is not None:
                    prev = previous.as_array() if prev is None else prev
                    row = tuple(prev[i])
            elif not self._alive[i] and previous is not None:
                prev = previous.as_array() if prev is None else prev
                row = tuple(prev[i])
            rows.append(row)
        return PlanarState.from_array(np.array(rows, dtype=float).reshape(self._n, 4))

    def _read_extras(self) -> dict[str, np.ndarray]:
        cfg = self.config
        rows = []
        for i, io in enumerate(self._io):
            (h, vt, hdot, phi, theta, psi, p, q, r, beta, alpha, thr, lat, lon, vdown, wn, we, wd) = (
                get() for get in io.extras
            )
            alt = h * M_PER_FT - cfg.home_alt_m
            st = self._autopilots[i].status
            rows.append(
                (
                    alt,
                    vt * M_PER_FT,
                    hdot * M_PER_FT,
                    phi,
                    theta,
                    psi,
                    p,
                    q,
                    r,
                    beta,
                    alpha,
                    thr,
                    lat,
                    lon,
                    -alt,
                    vdown * M_PER_FT,
                    wn * M_PER_FT - cfg.wind_north_m_s,
                    we * M_PER_FT - cfg.wind_east_m_s,
                    wd * M_PER_FT - cfg.wind_down_m_s,
                    st.bank_ref_rad,
                    st.airspeed_ref_m_s,
                    1.0 if self._alive[i] else 0.0,
                )
            )
        table = np.array(rows, dtype=float).T
        return {key: table[k].copy() for k, key in enumerate(EXTRAS_KEYS)}

    def vertical(self) -> tuple[np.ndarray, np.ndarray]:
        """Down position [m] (minus the altitude above home) and down velocity [m/s], shape (N,) each: the
        two :meth:`telemetry` extras a plant endpoint needs every tick, read without the rest."""
        home = self.config.home_alt_m
        out = np.empty((2, self._n))
        for i, io in enumerate(self._io):
            g_h, g_vd = io.kinematic
            out[0, i] = -(g_h() * M_PER_FT - home)
            out[1, i] = g_vd() * M_PER_FT
        return out[0], out[1]

    def wind_ned(self) -> np.ndarray:
        """The wind each aircraft flies in now (N, 2) [m/s, towards north and east]: the steady wind plus the
        turbulence, as ideal air data measure it (ground velocity minus air velocity), read without the extras."""
        out = np.empty((self._n, 2))
        for i, io in enumerate(self._io):
            g_n, g_e = io.wind
            out[i, 0], out[i, 1] = g_n() * M_PER_FT, g_e() * M_PER_FT
        return out

    def _raise_once(self, i: int, kind: str, condition: bool, detail: Callable[[], str]) -> None:
        """Edge-triggered event: reported when ``condition`` becomes true, re-armed when it clears.

        ``detail`` builds the event's text; it is called only when an event is raised."""
        key = (i, kind)
        if condition and not self._active.get(key, False):
            text = detail()
            self._events.append(PlantEvent(self._time, i, kind, text))
            log.warning("UAV %d: %s at t=%.2f s (%s)", i, kind, self._time, text)
        self._active[key] = condition

    def _check_events(self) -> None:
        env = self.config.envelope
        for i, io in enumerate(self._io):
            if not self._alive[i]:
                continue
            g_alpha, g_vt, g_h, g_phi, g_theta = io.events
            alpha = g_alpha()
            va = g_vt() * M_PER_FT
            alt = g_h() * M_PER_FT - self.config.home_alt_m
            roll = g_phi()
            pitch = g_theta()
            self._raise_once(
                i,
                STALL_EVENT,
                alpha > env.stall_alpha_rad or va < env.stall_airspeed_m_s,
                lambda alpha=alpha, va=va: f"alpha {math.degrees(alpha):.1f} deg, airspeed {va:.1f} m/s",
            )
            self._raise_once(
                i,
                ALTITUDE_LOSS_EVENT,
                alt < self._alt_ref[i] - env.altitude_loss_m,
                lambda alt=alt, i=i: f"altitude {alt:.1f} m, held {self._alt_ref[i]:.1f} m",
            )
            outside = (
                va < env.min_airspeed_m_s
                or va > env.max_airspeed_m_s
                or abs(roll) > env.max_bank_rad
                or abs(pitch) > env.max_pitch_rad
            )
            self._raise_once(
                i,
                ENVELOPE_EVENT,
                outside,
                lambda va=va, roll=roll, pitch=pitch: f"airspeed {va:.1f} m/s, bank {math.degrees(roll):.0f} deg, "
                f"pitch {math.degrees(pitch):.0f} deg",
            )


__all__ = [
    "AUTOPILOT_GAINS",
    "EXTRAS_KEYS",
    "PROJECT_ROOT",
    "EnvelopeLimits",
    "JsbsimModelError",
    "JsbsimPlant",
    "JsbsimPlantConfig",
    "check_model_files",
]
