"""Scenario files: one TOML file describes one run, seed included, and is loaded strictly.

Every table below maps to a frozen dataclass; :func:`load_scenario` rejects unknown keys, wrong types and
impossible values with one :class:`~sitl.schema.ScenarioError` naming the field.  Units are in the key names.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

import numpy as np

from aircraft.disturbance import (
    AdversarialDisturbance,
    Disturbance,
    NoDisturbance,
    RandomDisturbance,
    SinusoidDisturbance,
)
from bridge.guard import SigningError, load_key
from controller.agent import ControllerParams
from controller.disturbance_observer import DobParams, InputModel
from controller.formation_law import LAWS, ConfigError, LookaheadParams
from controller.graph import CommGraph, GraphError
from controller.hocbf import HocbfParams, barrier_geometry, psi_bar_1
from controller.neighbours import Obstacles
from controller.nominal import NominalParams
from controller.observer import ObserverParams
from controller.qp import QpParams
from sitl.dispersion import DispersionSpec, apply_dispersion
from sitl.overrides import apply_sets, read_table
from sitl.schema import ScenarioError, load_table

log = logging.getLogger(__name__)
T = TypeVar("T")

PLANTS = ("kinematic", "jsbsim")
METHODS = ("robust_hocbf", "hocbf_nonrobust", "potential_field", "dmpc", "dob_hocbf")
#: Methods that fly over MAVLink (``plant = "jsbsim"``).
MAVLINK_METHODS = ("robust_hocbf", "hocbf_nonrobust", "dob_hocbf")
#: Method with a disturbance observer (needs ``[disturbance_observer]``).
DOB_METHOD = "dob_hocbf"
#: Where the bounds of ``[disturbance_observer]`` and ``[input_model]`` are measured.
IDENTIFY_COMMAND = "bench/identify_inner_loop.py"
DISTURBANCES = ("none", "sinusoid", "random", "adversarial")
#: The distributed MPC baseline must look at least this far ahead, in seconds and in steps (issue 3).
DMPC_MIN_HORIZON_S = 2.0
DMPC_MIN_HORIZON_STEPS = 20


@dataclass(frozen=True)
class BoundsSpec:
    a_max_m_s2: float
    omega_max_rad_s: float
    v_min_m_s: float
    v_max_m_s: float


@dataclass(frozen=True)
class SafetySpec:
    d_s_m: float
    sensing_radius_m: float


@dataclass(frozen=True)
class HocbfSpec:
    k4: float
    k5: float
    k6: float
    slack_penalty: float = 1e4
    solver: str = "exact"
    #: k4 of the obstacle rows (not given: k4).
    k4_obstacle: float | None = None


@dataclass(frozen=True)
class DisturbanceBoundSpec:
    """The disturbance bounds the controller assumes (rows and nominal law)."""

    da_max_m_s2: float
    dw_max_rad_s: float


@dataclass(frozen=True)
class InputModelSpec:
    """What the inner loop can really do, as method ``dob_hocbf`` sees it (``controller.disturbance_observer``):
    the identified a_min(v) table (``a_min_m_s2`` < 0 at the speeds ``a_min_speed_m_s``, covering the speed
    bounds) and the command rate limits [m/s^3, rad/s^2] (0 = none)."""

    a_min_speed_m_s: tuple[float, ...]
    a_min_m_s2: tuple[float, ...]
    a_rate_m_s3: float = 0.0
    omega_rate_rad_s2: float = 0.0


@dataclass(frozen=True)
class DisturbanceObserverSpec:
    """Method ``dob_hocbf``'s observer: time constants [s] (<= control_dt_s: the last measured residual), the
    measured bounds of the residual's rate [m/s^3, rad/s^2] its error bound is derived from, and the time
    constant [s] of the slow estimate the nominal command compensates (0 = none).  The residual bound before the
    first measurement is ``[disturbance_bounds]``."""

    rate_a_m_s3: float
    rate_w_rad_s2: float
    tau_a_s: float = 0.0
    tau_w_s: float = 0.0
    nominal_tau_s: float = 0.0


@dataclass(frozen=True)
class NominalSpec:
    """The paper's nominal law gains; ``law`` picks the law the agents fly: "paper" (these gains) or
    "lookahead" (``[lookahead]``, ``controller.formation_law``)."""

    alpha1_m_s: float
    k3: float
    eps_a_m_s2: float
    eps_w_rad_s: float
    layer_s_m_s: float = 0.05
    layer_theta: float = 0.05
    law: str = "paper"


#: The ``[lookahead]`` table: the gains of the lookahead formation law, made from
#: ``controller.formation_law.LookaheadParams`` (same names and defaults; the speed bounds come from ``[bounds]``).
LookaheadSpec = dataclasses.make_dataclass(
    "LookaheadSpec",
    [(f.name, float, dataclasses.field(default=f.default)) for f in dataclasses.fields(LookaheadParams)
     if f.name not in ("v_min_m_s", "v_max_m_s")],
    frozen=True,
)


@dataclass(frozen=True)
class ObserverSpec:
    alpha_m_s: float = 2.0
    b_v1: float = 1.5
    b_v2: float = 1.1
    b_theta1: float = 1.5
    b_theta2: float = 1.1
    #: Retired: the position channel is solved implicitly and has no boundary layer.  Still accepted so that
    #: existing files load; never validated, never read.
    layer_pos_m: float = 0.05
    layer_v_m_s: float = 0.05
    layer_theta_rad: float = 0.05
    substep_s: float = 0.01
    converged_tol: float = 0.01
    #: Age of neighbour data [s] at which the super-twisting gains halve (``ObserverParams.gain_age_s``).
    gain_age_s: float = 0.1


@dataclass(frozen=True)
class DisturbanceSpec:
    """What the plant applies (``model`` one of none, sinusoid, random)."""

    model: str = "none"
    a_amp_m_s2: float = 0.0
    omega_amp_rad_s: float = 0.0
    rate_rad_s: float = 1.0
    hold_s: float = 0.5


@dataclass(frozen=True)
class SegmentSpec:
    duration_s: float
    a_m_s2: float = 0.0
    omega_rad_s: float = 0.0


@dataclass(frozen=True)
class LeaderSpec:
    start_ned_m: tuple[float, float]
    speed_m_s: float
    course_deg: float
    segments: tuple[SegmentSpec, ...]


@dataclass(frozen=True)
class GraphSpec:
    """Edges (i, j) between nodes, 0 = leader, 1..N followers; ``undirected`` follower edges go both ways.
    An edge with the leader always means the follower hears the leader."""

    edges: tuple[tuple[int, int], ...]
    undirected: bool = True


@dataclass(frozen=True)
class UavSpec:
    """``slot_ned_m`` is the desired position relative to the leader (the paper's d_i is its negative)."""

    id: int
    slot_ned_m: tuple[float, float]
    start_ned_m: tuple[float, float]
    speed_m_s: float
    course_deg: float


@dataclass(frozen=True)
class ObstacleSpec:
    centre_ned_m: tuple[float, float]
    radius_m: float
    margin_m: float = 0.0


@dataclass(frozen=True)
class SwarmLinkSpec:
    """Estimate messages between agents arrive ``delay_ticks`` control ticks after they are made.

    ``loss_prob``: on the MAVLink swarm link (``plant = "jsbsim"``), the probability that a message from one
    agent to another is lost (drawn per sender, receiver and tick from the seed; tick 0 always arrives); in the
    in-process loop too (``sitl.inproc_link``), where a link with delay or loss also carries the states the
    rows are built from.  ``max_age_s``: an estimate message older than this is dropped from the observer's
    consensus (``controller.staleness``).
    """

    delay_ticks: int = 1
    loss_prob: float = 0.0
    max_age_s: float = 1.0


@dataclass(frozen=True)
class KinematicSpec:
    substeps: int = 1


TURBULENCE_KINDS = ("none", "milspec", "tustin")
#: What an aircraft model's name may hold (it becomes a folder name).
AIRCRAFT_NAME = re.compile(r"[A-Za-z0-9_-]+")


@dataclass(frozen=True)
class JsbsimSpec:
    """The JSBSim plant (``aircraft.jsbsim_plant``): model, physics step [s], autopilot rate [Hz], altitude
    held above home [m], steady wind [m/s NED], turbulence kind and MIL-F-8785C severity, home point."""

    aircraft: str = "fw110"
    physics_dt_s: float = 0.0025
    autopilot_rate_hz: float = 100.0
    altitude_m: float = 100.0
    wind_north_m_s: float = 0.0
    wind_east_m_s: float = 0.0
    turbulence: str = "none"
    turbulence_severity: int = 2
    home_lat_deg: float = 47.397742
    home_lon_deg: float = 8.545594
    home_alt_m: float = 0.0


CLOCK_MODES = ("lockstep", "wall")
#: The link-loss failsafe must start within 0.5 s of sim time; one control tick is added to this bound.
MAX_FAILSAFE_AFTER_S = 0.4
#: A base port of 0: ``sitl run`` reserves a free block of ports for the run.
AUTO_PORT = 0
COMMAND_PROFILES = ("native", "guided")
SIGNING_MODES = ("on", "off")


@dataclass(frozen=True)
class MavlinkSpec:
    """How a ``plant = "jsbsim"`` run is wired over MAVLink (``bridge``, ``sitl.mavlink_run``).

    UAV i's plant endpoint listens on ``host:plant_base_port + i``; the swarm-link socket of the agent process
    whose first UAV is i on ``host:swarm_base_port + i``; a base of 0 lets ``sitl run`` pick a free block (so runs
    of one scenario can fly side by side).  ``sitl run`` binds every port before it starts a process and hands the
    sockets down, so two runs cannot race for them.  ``clock``: ``lockstep`` (a plant tick waits for its
    command; repeatable) or ``wall`` (real-time pacing).  ``command_profile``: ``native`` or ``guided``
    (``bridge.mapping``); ``guided_lead_s`` is the GUIDED speed-target lead.  ATTITUDE, VFR_HUD and
    GLOBAL_POSITION_INT go out every ``aux_every_ticks`` ticks (1 = the control rate), HEARTBEAT at 1 Hz.
    ``plants_per_process`` / ``agents_per_process`` group several UAVs in one process.  A lockstep peer
    silent for ``resend_s`` is sent the last packets again; after ``timeout_s`` the run stops.

    ``signing`` (``on``, the default, or ``off``): MAVLink 2 signing of the command links (agent <-> plant; the
    swarm link carries no commands and is not signed, see docs/reliability.md).  ``signing_key_file``: a file
    with a 32-byte key as 64 hex digits, the key an operator gives a ground station to command the plants (a
    relative path is relative to the current directory); without one, ``sitl run`` makes a fresh key for each
    run, known only to its own processes, so a process of another run, or any other, cannot command its plants.
    A plant started by hand (``sitl plant``) without a key file does not sign.  Only HEARTBEAT is accepted
    unsigned (``bridge.guard``).

    Link loss (``bridge.commands``): a plant whose agent has been heard enters the failsafe (hold altitude and
    speed, wings level) after ``failsafe_after_s`` of sim time without an agent command, or, in lockstep, once
    it has waited ``failsafe_wait_s`` of wall time for a tick's command.

    ``busy_wait_s``: a lockstep wait (plant for its command, agent for telemetry and swarm packets) polls
    without sleeping for this long [s of wall time] before it sleeps, so a hand-over costs no process wake-up
    (0 = always sleep).  ``sitl run`` sets it to 0 when its processes outnumber the CPUs (a polling process
    would then take the CPU another one needs).
    """

    host: str = "127.0.0.1"
    plant_base_port: int = 14600
    swarm_base_port: int = 14700
    clock: str = "lockstep"
    command_profile: str = "native"
    guided_lead_s: float = 1.0
    aux_every_ticks: int = 1
    plants_per_process: int = 1
    agents_per_process: int = 1
    resend_s: float = 0.5
    timeout_s: float = 20.0
    signing: str = "on"
    signing_key_file: str = ""
    failsafe_after_s: float = 0.2
    failsafe_wait_s: float = 3.0
    busy_wait_s: float = 0.002

    def signing_key(self) -> bytes | None:
        """The signing key (None when signing is off); SigningError when the file is missing or malformed."""
        return load_key(self.signing_key_file) if self.signing_key_file else None


@dataclass(frozen=True)
class PotentialFieldSpec:
    """Gains of the potential-field baseline (``controller.potential_field``): attraction [1/s], repulsion
    [m^4/s] inside ``influence_m`` of clearance, clearance floor, speed and heading gains [1/s]."""

    k_att_1_s: float = 0.5
    k_rep_m4_s: float = 0.5
    influence_m: float = 4.0
    min_clearance_m: float = 0.05
    k_speed_1_s: float = 2.0
    k_heading_1_s: float = 2.0


@dataclass(frozen=True)
class DmpcSpec:
    """The distributed MPC baseline (``controller.dmpc``): horizon, sequential-convex rounds, cost weights,
    collision slack penalties (L1 and L2), extra safety margin [m] and speed-bound tightening [m/s] (both 0:
    a plain MPC that knows nothing of the disturbance), OSQP tolerance and iteration cap."""

    horizon_steps: int = 20
    step_s: float = 0.1
    sqp_iterations: int = 2
    w_pos: float = 1.0
    w_speed: float = 0.2
    w_heading: float = 0.2
    w_a: float = 0.01
    w_omega: float = 0.01
    w_da: float = 0.05
    w_domega: float = 0.05
    terminal_weight: float = 5.0
    slack_l1: float = 1000.0
    slack_l2: float = 1000.0
    margin_m: float = 0.0
    speed_margin_m_s: float = 0.0
    osqp_eps: float = 1e-5
    osqp_max_iter: int = 4000


@dataclass(frozen=True)
class AdversarySpec:
    """The ``adversarial`` disturbance (``aircraft.disturbance.AdversarialDisturbance``): decision period,
    look-ahead and its sampling step [s]; amplitudes come from ``[disturbance]``."""

    hold_s: float = 0.5
    lookahead_s: float = 3.0
    lookahead_step_s: float = 0.1


@dataclass(frozen=True)
class Scenario:
    name: str
    seed: int
    duration_s: float
    control_dt_s: float
    bounds: BoundsSpec
    safety: SafetySpec
    hocbf: HocbfSpec
    disturbance_bounds: DisturbanceBoundSpec
    nominal: NominalSpec
    leader: LeaderSpec
    graph: GraphSpec
    uav: tuple[UavSpec, ...]
    description: str = ""
    plant: str = "kinematic"
    method: str = "robust_hocbf"
    observer: ObserverSpec = field(default_factory=ObserverSpec)
    lookahead: LookaheadSpec = field(default_factory=LookaheadSpec)
    disturbance: DisturbanceSpec = field(default_factory=DisturbanceSpec)
    obstacle: tuple[ObstacleSpec, ...] = ()
    swarm_link: SwarmLinkSpec = field(default_factory=SwarmLinkSpec)
    kinematic: KinematicSpec = field(default_factory=KinematicSpec)
    jsbsim: JsbsimSpec = field(default_factory=JsbsimSpec)
    mavlink: MavlinkSpec = field(default_factory=MavlinkSpec)
    transient_s: float = 5.0
    potential_field: PotentialFieldSpec = field(default_factory=PotentialFieldSpec)
    dmpc: DmpcSpec = field(default_factory=DmpcSpec)
    adversary: AdversarySpec = field(default_factory=AdversarySpec)
    input_model: InputModelSpec | None = None
    disturbance_observer: DisturbanceObserverSpec | None = None
    dispersion: DispersionSpec = field(default_factory=DispersionSpec)

    # ---- derived objects -------------------------------------------------------------------------
    @property
    def n_uav(self) -> int:
        return len(self.uav)

    @property
    def n_ticks(self) -> int:
        return round(self.duration_s / self.control_dt_s)

    def comm_graph(self) -> CommGraph:
        return CommGraph.from_edges(self.n_uav, [tuple(e) for e in self.graph.edges], self.graph.undirected)

    def offsets_d_m(self) -> np.ndarray:
        """The paper's d_i (N, 2): minus the slot offsets."""
        return -np.array([u.slot_ned_m for u in self.uav], dtype=float)

    def initial_state(self) -> np.ndarray:
        """(N, 4): north, east, speed, course [rad]."""
        return np.array(
            [[*u.start_ned_m, u.speed_m_s, math.radians(u.course_deg)] for u in self.uav], dtype=float
        )

    def obstacles(self) -> Obstacles:
        if not self.obstacle:
            return Obstacles(np.zeros((0, 2)), np.zeros(0))
        return Obstacles(
            np.array([o.centre_ned_m for o in self.obstacle], dtype=float),
            np.array([o.radius_m + o.margin_m for o in self.obstacle], dtype=float),
        )

    def hocbf_params(self, robust: bool = True) -> HocbfParams:
        db = self.disturbance_bounds
        return HocbfParams(
            d_s_m=self.safety.d_s_m,
            k4=self.hocbf.k4,
            k5=self.hocbf.k5,
            k6=self.hocbf.k6,
            v_min_m_s=self.bounds.v_min_m_s,
            v_max_m_s=self.bounds.v_max_m_s,
            da_max_m_s2=db.da_max_m_s2 if robust else 0.0,
            dw_max_rad_s=db.dw_max_rad_s if robust else 0.0,
            k4_obstacle=self.hocbf.k4_obstacle,
        )

    def dob_params(self) -> DobParams | None:
        """The observer of method ``dob_hocbf`` (None for the other methods or without the table)."""
        o, db = self.disturbance_observer, self.disturbance_bounds
        if self.method != DOB_METHOD or o is None:
            return None
        return DobParams(tau_a_s=o.tau_a_s, tau_w_s=o.tau_w_s, rate_a_m_s3=o.rate_a_m_s3,
                         rate_w_rad_s2=o.rate_w_rad_s2, initial_a_m_s2=db.da_max_m_s2,
                         initial_w_rad_s=db.dw_max_rad_s, nominal_tau_s=o.nominal_tau_s)

    def input_model_params(self) -> InputModel | None:
        """The reachable-input box of method ``dob_hocbf`` (None: the symmetric box)."""
        m, b = self.input_model, self.bounds
        if self.method != DOB_METHOD or m is None:
            return None
        return InputModel(a_max_m_s2=b.a_max_m_s2, omega_max_rad_s=b.omega_max_rad_s,
                          a_min_speed_m_s=m.a_min_speed_m_s, a_min_m_s2=m.a_min_m_s2, a_rate_m_s3=m.a_rate_m_s3,
                          omega_rate_rad_s2=m.omega_rate_rad_s2)

    def assumed_bounds(self) -> tuple[float, float]:
        """(a, omega) bounds the method's rows assume once started: the observer's steady error bound for
        ``dob_hocbf``, else ``[disturbance_bounds]`` [m/s^2, rad/s]."""
        dob = self.dob_params()
        if dob is None:
            return self.disturbance_bounds.da_max_m_s2, self.disturbance_bounds.dw_max_rad_s
        ea, ew = dob.steady_bound(self.control_dt_s)
        return float(ea), float(ew)

    def controller_params(self) -> ControllerParams:
        """Every method's nominal law sees ``[disturbance_bounds]`` (its sign terms' gains, the same for the
        paper's method and ``dob_hocbf``); the rows see :meth:`hocbf_params` (``dob_hocbf``: the observer's
        error bound, per tick)."""
        db = self.disturbance_bounds
        return ControllerParams(
            observer=params_from_spec(ObserverParams, self.observer, max_age_s=self.swarm_link.max_age_s),
            nominal=params_from_spec(NominalParams, self.nominal, da_max_m_s2=db.da_max_m_s2,
                                     dw_max_rad_s=db.dw_max_rad_s),
            hocbf=self.hocbf_params(robust=self.method != "hocbf_nonrobust"),
            qp=QpParams(
                a_max_m_s2=self.bounds.a_max_m_s2,
                omega_max_rad_s=self.bounds.omega_max_rad_s,
                slack_penalty=self.hocbf.slack_penalty,
            ),
            sensing_radius_m=self.safety.sensing_radius_m,
            solver=self.hocbf.solver,
            dob=self.dob_params(),
            input_model=self.input_model_params(),
            law=self.nominal.law,
            lookahead=self.lookahead_params() if self.nominal.law == "lookahead" else None,
        )

    def lookahead_params(self) -> LookaheadParams:
        return params_from_spec(LookaheadParams, self.lookahead, v_min_m_s=self.bounds.v_min_m_s,
                                v_max_m_s=self.bounds.v_max_m_s)

    def disturbance_model(self) -> Disturbance:
        d = self.disturbance
        if d.model == "none":
            return NoDisturbance()
        if d.model == "sinusoid":
            return SinusoidDisturbance(d.a_amp_m_s2, d.omega_amp_rad_s, d.rate_rad_s)
        if d.model == "adversarial":
            obst, adv = self.obstacles(), self.adversary
            return AdversarialDisturbance(d.a_amp_m_s2, d.omega_amp_rad_s, self.safety.d_s_m, obst.centre_m,
                                          obst.safe_radius_m, adv.hold_s, adv.lookahead_s, adv.lookahead_step_s)
        return RandomDisturbance(d.a_amp_m_s2, d.omega_amp_rad_s, d.hold_s, self.n_uav, self.seed)


def params_from_spec(cls: type[T], spec: object, **extra: object) -> T:
    """``cls`` built from the fields of ``spec`` that it shares by name, plus ``extra``."""
    shared = {f.name: getattr(spec, f.name) for f in dataclasses.fields(cls) if hasattr(spec, f.name)}
    return cls(**{**shared, **extra})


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
    _one_of(s.hocbf.solver, ("exact", "osqp"), "hocbf.solver")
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
    for name in ("alpha1_m_s", "k3"):
        _positive(getattr(s.nominal, name), f"nominal.{name}")
    for name in ("eps_a_m_s2", "eps_w_rad_s", "layer_s_m_s", "layer_theta"):
        _positive(getattr(s.nominal, name), f"nominal.{name}", allow_zero=True)
    _one_of(s.nominal.law, LAWS, "nominal.law")
    if s.nominal.law == "lookahead":
        try:
            s.lookahead_params()
        except ConfigError as exc:
            raise ScenarioError(f"lookahead.{exc}") from None
    for name in ("alpha_m_s", "b_v1", "b_v2", "b_theta1", "b_theta2", "substep_s", "converged_tol", "gain_age_s"):
        _positive(getattr(s.observer, name), f"observer.{name}")
    for name in ("layer_v_m_s", "layer_theta_rad"):
        _positive(getattr(s.observer, name), f"observer.{name}", allow_zero=True)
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
    the inputs can cover."""
    m, o, b = s.input_model, s.disturbance_observer, s.bounds
    if m is not None:
        if len(m.a_min_speed_m_s) != len(m.a_min_m_s2) or not m.a_min_m_s2:
            raise ScenarioError(f"input_model.a_min_m_s2: needs one value per input_model.a_min_speed_m_s entry "
                                f"({len(m.a_min_speed_m_s)}), got {len(m.a_min_m_s2)}")
        speeds = m.a_min_speed_m_s
        if np.any(np.diff(speeds) <= 0):
            raise ScenarioError(f"input_model.a_min_speed_m_s: must be increasing, got {list(speeds)}")
        if speeds[0] > b.v_min_m_s or speeds[-1] < b.v_max_m_s:
            raise ScenarioError(f"input_model.a_min_speed_m_s: the identified model covers {speeds[0]} .. "
                                f"{speeds[-1]} m/s, not the speed bounds {b.v_min_m_s} .. {b.v_max_m_s} m/s "
                                f"(measure it with {IDENTIFY_COMMAND})")
        for k, a in enumerate(m.a_min_m_s2):
            if not -b.a_max_m_s2 <= a < 0.0:
                raise ScenarioError(f"input_model.a_min_m_s2[{k}]: must be in [-bounds.a_max_m_s2, 0) = "
                                    f"[{-b.a_max_m_s2}, 0), got {a}")
        _positive(m.a_rate_m_s3, "input_model.a_rate_m_s3", allow_zero=True)
        _positive(m.omega_rate_rad_s2, "input_model.omega_rate_rad_s2", allow_zero=True)
    if s.method == DOB_METHOD and o is None:
        raise ScenarioError(f"disturbance_observer: method {DOB_METHOD} needs this table (residual-rate bounds "
                            f"measured with {IDENTIFY_COMMAND})")
    if o is None:
        return
    for name in ("rate_a_m_s3", "rate_w_rad_s2", "tau_a_s", "tau_w_s", "nominal_tau_s"):
        _positive(getattr(o, name), f"disturbance_observer.{name}", allow_zero=True)
    if s.method != DOB_METHOD:
        return
    ea, ew = s.assumed_bounds()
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
    pf = s.potential_field
    for name in ("k_att_1_s", "k_rep_m4_s", "influence_m", "min_clearance_m", "k_speed_1_s", "k_heading_1_s"):
        _positive(getattr(pf, name), f"potential_field.{name}")
    if pf.min_clearance_m >= pf.influence_m:
        raise ScenarioError("potential_field.min_clearance_m: must be below potential_field.influence_m")
    m = s.dmpc
    _positive(m.step_s, "dmpc.step_s")
    for name in ("sqp_iterations", "osqp_max_iter", "horizon_steps"):
        _positive(getattr(m, name), f"dmpc.{name}")
    if m.horizon_steps < DMPC_MIN_HORIZON_STEPS or m.horizon_steps * m.step_s < DMPC_MIN_HORIZON_S - 1e-9:
        raise ScenarioError(
            f"dmpc.horizon_steps: the horizon must have >= {DMPC_MIN_HORIZON_STEPS} steps and last"
            f" >= {DMPC_MIN_HORIZON_S} s, got {m.horizon_steps} x {m.step_s} s"
        )
    for name in ("terminal_weight", "slack_l1", "slack_l2", "osqp_eps"):
        _positive(getattr(m, name), f"dmpc.{name}")
    for name in ("w_pos", "w_speed", "w_heading", "w_a", "w_omega", "w_da", "w_domega", "margin_m",
                 "speed_margin_m_s"):
        _positive(getattr(m, name), f"dmpc.{name}", allow_zero=True)
    if 2 * m.speed_margin_m_s >= s.bounds.v_max_m_s - s.bounds.v_min_m_s:
        raise ScenarioError("dmpc.speed_margin_m_s: leaves no speed between the tightened bounds")
    a = s.adversary
    for name in ("hold_s", "lookahead_s", "lookahead_step_s"):
        _positive(getattr(a, name), f"adversary.{name}")
    if a.lookahead_step_s > a.lookahead_s:
        raise ScenarioError("adversary.lookahead_step_s: must not exceed adversary.lookahead_s")


def _validate_jsbsim_mavlink(s: Scenario) -> None:
    """[jsbsim], [mavlink] and the swarm link's loss (used by ``plant = "jsbsim"`` runs)."""
    if not 0.0 <= s.swarm_link.loss_prob < 1.0:
        raise ScenarioError(f"swarm_link.loss_prob: must be in [0, 1), got {s.swarm_link.loss_prob}")
    j = s.jsbsim
    _one_of(j.turbulence, TURBULENCE_KINDS, "jsbsim.turbulence")
    if s.plant == "jsbsim":
        _check_aircraft(j.aircraft)
    for name in ("physics_dt_s", "autopilot_rate_hz", "altitude_m"):
        _positive(getattr(j, name), f"jsbsim.{name}")
    if not 0 <= j.turbulence_severity <= 7:
        raise ScenarioError(f"jsbsim.turbulence_severity: must be 0..7, got {j.turbulence_severity}")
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
    for name in ("guided_lead_s", "resend_s", "timeout_s", "failsafe_after_s", "failsafe_wait_s"):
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
    room, room_key = ((s.nominal.alpha1_m_s, "nominal.alpha1_m_s") if s.nominal.law == "paper"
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
    n = len(spd)
    for i in range(n):
        for j in range(i + 1, n):
            r = float(np.hypot(*(pos[i] - pos[j])))
            if r <= s.safety.d_s_m:
                raise ScenarioError(
                    f"uav[{j}].start_ned_m: starts {r:.2f} m from uav[{i}], inside safety.d_s_m {s.safety.d_s_m}"
                )
            geo = barrier_geometry(pos[i:i + 1], spd[i:i + 1], crs[i:i + 1], pos[None, j:j + 1],
                                   spd[None, j:j + 1], crs[None, j:j + 1], s.safety.d_s_m)
            psi = float(psi_bar_1(geo, spd[i:i + 1], spd[None, j:j + 1], s.hocbf.k4)[0, 0])
            if psi <= 0:
                log.warning("uav[%d] vs uav[%d]: psi_bar_1(0) = %.3f <= 0, outside the guaranteed set", i, j, psi)


def load_scenario(path: str | Path, sets: Sequence[str] = ()) -> Scenario:
    """Read a scenario file, apply ``--set`` overrides (:mod:`sitl.overrides`), type-check and validate it;
    raises ScenarioError with the field named."""
    return scenario_from_table(apply_sets(read_table(path), sets))


def scenario_from_table(table: dict) -> Scenario:
    """A scenario from its parsed TOML table: type-checked, its ``[dispersion]`` drawn from the seed
    (``sitl.dispersion``), then validated; raises ScenarioError naming the field."""
    scenario = apply_dispersion(load_table(Scenario, table))
    validate(scenario)
    return scenario
