"""The tables of a scenario file: one frozen dataclass per TOML table, and the names a table's keys may take.

Where a table holds the parameters of one object of ``controller/`` or ``aircraft/``, its dataclass is made from
that object's parameter dataclass (:func:`sitl.schema.table_of`), so each name, type and default is written once;
what the scenario fills in from other tables is left out.  Units are in the key names.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from aircraft.jsbsim_config import TURBULENCE_TYPES, JsbsimPlantConfig
from bridge.guard import load_key
from controller.agent import SOLVERS
from controller.disturbance_observer import InputModel
from controller.dmpc_params import DmpcParams
from controller.formation_law import LAWS, LookaheadParams
from controller.hocbf import HocbfParams
from controller.nominal import NominalParams
from controller.observer import ObserverParams
from controller.potential_field import PotentialFieldParams
from controller.qp import QpParams
from sitl.schema import table_of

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


#: ``[hocbf]``: the barrier gains of ``controller.hocbf.HocbfParams`` (its distance, speed and disturbance bounds
#: come from ``[safety]``, ``[bounds]`` and ``[disturbance_bounds]``; ``k4_obstacle`` not given: k4), the QP's
#: ``slack_penalty`` (``controller.qp.QpParams``) and the ``solver``.
HocbfSpec = table_of(HocbfParams, "HocbfSpec", "Barrier gains and the QP's settings.",
                     keep=("k4", "k5", "k6", "k4_obstacle"),
                     extra=(("slack_penalty", float, QpParams.slack_penalty), ("solver", str, SOLVERS[0])))


@dataclass(frozen=True)
class DisturbanceBoundSpec:
    """The disturbance bounds the controller assumes (rows and nominal law)."""

    da_max_m_s2: float
    dw_max_rad_s: float


#: ``[input_model]``: what the inner loop can really do, as method ``dob_hocbf`` sees it
#: (``controller.disturbance_observer.InputModel``): the identified a_min(v) table (``a_min_m_s2`` < 0 at the speeds
#: ``a_min_speed_m_s``, covering the speed bounds), the command rate limits [m/s^3, rad/s^2] (0 = none), the
#: air-relative input and the measured wind.  a_max and omega_max come from ``[bounds]``, the steady wind from
#: ``[jsbsim]``.
InputModelSpec = table_of(InputModel, "InputModelSpec", "What the inner loop can really do (method dob_hocbf).",
                          drop=("a_max_m_s2", "omega_max_rad_s", "wind_ned_m_s"))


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


#: ``[nominal] law``: "paper" or "lookahead", or "auto" (the default): the lookahead law for the new method on
#: the aircraft (``dob_hocbf`` on ``plant = "jsbsim"``), the paper's law otherwise, so that ``--set method=...``
#: alone switches between the paper's method and the new one (``sitl.builders.nominal_law``).
AUTO_LAW = "auto"
NOMINAL_LAWS = (AUTO_LAW, *LAWS)

#: ``[nominal]``: the paper's nominal law (``controller.nominal.NominalParams``; its disturbance bounds come from
#: ``[disturbance_bounds]``) and ``law``, the law the agents fly (``[lookahead]`` holds the other law's gains).
NominalSpec = table_of(
    NominalParams, "NominalSpec", "The paper's nominal law gains and the law the agents fly.",
    drop=("da_max_m_s2", "dw_max_rad_s"), extra=(("law", str, AUTO_LAW),))

#: ``[lookahead]``: the lookahead formation law (``controller.formation_law.LookaheadParams``; the speed bounds come
#: from ``[bounds]``).
LookaheadSpec = table_of(LookaheadParams, "LookaheadSpec", "Gains of the lookahead formation law.",
                         drop=("v_min_m_s", "v_max_m_s"))

#: ``[observer]``: the leader observer (``controller.observer.ObserverParams``; ``max_age_s`` comes from
#: ``[swarm_link]``).  A file that does not give ``gain_age_s`` gets 0.1 s, the age scaling every flown scenario
#: needs on a delayed link; the maths module's default (inf) is the paper's observer without it.
#: ``converged_tol`` [m, m/s, rad]: the error below which the run's report calls the observer converged.
ObserverSpec = table_of(ObserverParams, "ObserverSpec", "Gains of the leader observer.", drop=("max_age_s",),
                        defaults={"gain_age_s": 0.1}, extra=(("converged_tol", float, 0.01),))

#: ``[jsbsim]``: the JSBSim plant of every UAV, the scenario-wide part of ``aircraft.jsbsim_config.JsbsimPlantConfig``
#: (which holds the per-UAV starts, gains and envelope too; ``sitl.fleet.jsbsim_config`` maps one onto the other):
#: model, physics step [s], autopilot rate [Hz], altitude held above home [m] (one for all), steady wind [m/s NED],
#: turbulence kind and MIL-F-8785C severity, home point, where the inner loop runs (``autopilot``: ``python`` or
#: ``fcs``, the same loops in JSBSim's flight control system), and ``autopilot_airspeed_min_m_s``, the lowest
#: airspeed the autopilot's speed loop lets the aircraft fly [m/s] (not given: the aircraft's gains, 13 m/s for
#: the fw110; ``aircraft.autopilot.AutopilotGains.airspeed_ref_min_m_s``).  The speed loop holds the ground speed,
#: so a tailwind gust takes airspeed away; in gusty air a higher floor keeps a reserve above the stall.
JsbsimSpec = table_of(
    JsbsimPlantConfig, "JsbsimSpec", "The JSBSim plant of every UAV.",
    keep=("aircraft", "physics_dt_s", "autopilot_rate_hz", "wind_north_m_s", "wind_east_m_s", "turbulence",
          "turbulence_severity", "home_lat_deg", "home_lon_deg", "home_alt_m", "autopilot"),
    extra=(("altitude_m", float, JsbsimPlantConfig.__dataclass_fields__["altitude_m"].default),
           ("autopilot_airspeed_min_m_s", float | None, None)))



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


TURBULENCE_KINDS = tuple(TURBULENCE_TYPES)
#: What an aircraft model's name may hold (it becomes a folder name).
AIRCRAFT_NAME = re.compile(r"[A-Za-z0-9_-]+")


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
    command; repeatable) or ``wall`` (real-time pacing, ``speedup`` sim seconds per wall second, as ArduPilot
    SITL's ``--speedup``: a ground-station session that flies a mission takes a third of the time at 3).
    ``command_profile``: ``native`` or ``guided`` (``bridge.mapping``); ``guided_lead_s`` is the GUIDED
    speed-target lead.  ATTITUDE, VFR_HUD and GLOBAL_POSITION_INT go out every ``aux_every_ticks`` ticks (1 = the
    control rate), HEARTBEAT at 1 Hz.  ``plants_per_process`` / ``agents_per_process`` group several UAVs in one
    process.  A lockstep peer silent for ``resend_s`` is sent the last packets again; after ``timeout_s`` the run
    stops.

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
    speedup: float = 1.0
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


#: ``[potential_field]``: the potential-field baseline (``controller.potential_field.PotentialFieldParams``; the
#: safety distance and speed bounds come from ``[safety]`` and ``[bounds]``).
PotentialFieldSpec = table_of(PotentialFieldParams, "PotentialFieldSpec", "Gains of the potential-field baseline.",
                              drop=("d_s_m", "v_min_m_s", "v_max_m_s"))

#: ``[dmpc]``: the distributed MPC baseline (``controller.dmpc.DmpcParams``; safety distance, speed bounds and the
#: link delay come from ``[safety]``, ``[bounds]`` and ``[swarm_link]``).
DmpcSpec = table_of(DmpcParams, "DmpcSpec", "Horizon, weights and solver settings of the distributed MPC.",
                    drop=("d_s_m", "v_min_m_s", "v_max_m_s", "delay_ticks"))


@dataclass(frozen=True)
class AdversarySpec:
    """The ``adversarial`` disturbance (``aircraft.disturbance.AdversarialDisturbance``): decision period,
    look-ahead and its sampling step [s]; amplitudes come from ``[disturbance]``."""

    hold_s: float = 0.5
    lookahead_s: float = 3.0
    lookahead_step_s: float = 0.1
