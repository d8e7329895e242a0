"""The parameter protocol of a plant endpoint: a fixed, ordered table of named values, each range-checked.

PARAM_REQUEST_LIST answers every parameter as PARAM_VALUE with param_count and param_index 0..count-1;
PARAM_REQUEST_READ answers one (by index, or by name when param_index = -1); PARAM_SET of a known name
answers PARAM_VALUE: the new value when it was inside [min, max] (and :meth:`ParamSpec.check` allows it), the
unchanged value otherwise (ArduPilot's answer to a set it refuses).  Names that do not exist get no answer,
as on ArduPilot, and are counted.  Values travel as float (MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT); integer
parameters are typed MAV_PARAM_TYPE_INT32 and rounded.  A change takes effect at once (each parameter's
setter writes the live object) and is recorded as an event ``param`` (sim time, "NAME old -> new").

The table of a plant endpoint (:func:`build_table`): ArduPlane names where one means the same thing
(SYSID_THISMAV read only, ARSPD_FBW_MIN / ARSPD_FBW_MAX the speed bounds of every command [m/s],
TRIM_ARSPD_CM the operator modes' speed [cm/s], WP_LOITER_RAD, WP_RADIUS [m], NAVL1_PERIOD [s],
NAVL1_DAMPING, FS_SHORT_TIMEOUT the link-loss time [s], ROLL_LIMIT_DEG, PTCH_LIM_MAX_DEG, PTCH_LIM_MIN_DEG
[deg], TECS_CLMB_MAX [m/s]) and this project's names elsewhere (FORM_A_MAX [m/s^2], FORM_OMEGA_MAX
[rad/s]: the command box; AP_*: the inner loop's gains, :data:`AUTOPILOT_PARAMS`).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any, Protocol

from bridge.commands import CommandState
from bridge.navigation import NavSettings
from bridge.wire import mavlink

PARAM_ID_LEN = 16
PARAM_EVENT = "param"
REAL = mavlink.MAV_PARAM_TYPE_REAL32
INT = mavlink.MAV_PARAM_TYPE_INT32


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name (at most 16 characters), its live getter and setter, bounds, type."""

    name: str
    get: Callable[[], float]
    set: Callable[[float], None] | None
    """None: read only (a set answers the value unchanged)."""
    min: float
    max: float
    kind: int = REAL
    check: Callable[[float], bool] | None = None
    """Extra condition across parameters (e.g. minimum below maximum)."""

    def __post_init__(self) -> None:
        if not 0 < len(self.name) <= PARAM_ID_LEN:
            raise ValueError(f"parameter name {self.name!r} must have 1..{PARAM_ID_LEN} characters")


def _name(param_id: bytes | str) -> str:
    raw = param_id.encode("latin-1", "replace") if isinstance(param_id, str) else bytes(param_id)
    return raw.split(b"\0", 1)[0].decode("ascii", "replace")


class ParamTable:
    """The parameters of one endpoint and the counts of what it refused."""

    def __init__(self, specs: Sequence[ParamSpec]) -> None:
        self.specs = tuple(specs)
        self.index = {s.name: i for i, s in enumerate(self.specs)}
        if len(self.index) != len(self.specs):
            raise ValueError("parameter names must be unique")
        self.rejected: Counter[str] = Counter()
        self.events: list[tuple[float, str, str]] = []

    def value_msg(self, i: int) -> mavlink.MAVLink_message:
        s = self.specs[i]
        value = float(s.get())
        return mavlink.MAVLink_param_value_message(s.name.encode(), value, s.kind, len(self.specs), i)

    def all_msgs(self) -> list[mavlink.MAVLink_message]:
        return [self.value_msg(i) for i in range(len(self.specs))]

    def read(self, param_id: bytes | str, param_index: int) -> list[mavlink.MAVLink_message]:
        """PARAM_REQUEST_READ: the one PARAM_VALUE, or nothing (counted) when it does not exist."""
        if param_index >= 0:
            if param_index < len(self.specs):
                return [self.value_msg(param_index)]
            self.rejected["param.index"] += 1
            return []
        i = self.index.get(_name(param_id))
        if i is None:
            self.rejected["param.unknown"] += 1
            return []
        return [self.value_msg(i)]

    def set(self, param_id: bytes | str, value: float, now_s: float, source: str) -> list[mavlink.MAVLink_message]:
        """PARAM_SET: apply when allowed; answer the value in force; nothing for an unknown name."""
        i = self.index.get(_name(param_id))
        if i is None:
            self.rejected["param.unknown"] += 1
            return []
        s = self.specs[i]
        v = float(value)
        if s.kind == INT and math.isfinite(v):
            v = float(round(v))
        old = float(s.get())
        ok = (s.set is not None and math.isfinite(v) and s.min <= v <= s.max
              and (s.check is None or s.check(v)))
        if not ok:
            self.rejected[f"param.{s.name}"] += 1
        elif v != old:
            assert s.set is not None
            s.set(v)
            self.events.append((now_s, PARAM_EVENT, f"{s.name} {old:g} -> {float(s.get()):g} (set by {source})"))
        return [self.value_msg(i)]


# ---- the table of a plant endpoint --------------------------------------------------------------------------
class GainsHolder(Protocol):
    """What owns the inner loop's gains (an :class:`aircraft.autopilot.Autopilot`): a frozen dataclass in
    ``gains``, replaced whole when a parameter changes (``dataclasses.replace``)."""

    gains: Any


#: Ranges of the gains of an attitude PID loop (roll, pitch) a ground station may set: kp, ki, kd.
PID_GAIN_RANGES = {"kp": (0.0, 10.0), "ki": (0.0, 5.0), "kd": (0.0, 2.0)}


def _pid_params(name: str, loop: str) -> dict[str, tuple[str, float, float, float]]:
    """The parameters AP_<name>_KP, _KI, _KD of the PID loop whose gains are the fields ``<loop>_kp`` ... of
    AutopilotGains, in :data:`PID_GAIN_RANGES`."""
    return {f"AP_{name}_{gain.upper()}": (f"{loop}_{gain}", 1.0, lo, hi) for gain, (lo, hi) in PID_GAIN_RANGES.items()}


#: Autopilot gains exposed as parameters: name -> (field of AutopilotGains, unit scale to the wire, min, max).
#: ArduPlane names where one means the same thing; AP_* are this project's (ArduPlane's loops differ).
AUTOPILOT_PARAMS: dict[str, tuple[str, float, float, float]] = {
    "ROLL_LIMIT_DEG": ("bank_max_rad", math.degrees(1.0), 5.0, 60.0),
    "PTCH_LIM_MAX_DEG": ("pitch_max_rad", math.degrees(1.0), 5.0, 30.0),
    "PTCH_LIM_MIN_DEG": ("pitch_min_rad", math.degrees(1.0), -30.0, -5.0),
    "TECS_CLMB_MAX": ("climb_rate_max_m_s", 1.0, 0.5, 8.0),
    **_pid_params("ROLL", "roll"),
    **_pid_params("PTCH", "pitch"),
    "AP_ALT_KP": ("altitude_kp_1_s", 1.0, 0.05, 2.0),
    "AP_THR_KP": ("throttle_kp", 1.0, 0.0, 1.0),
    "AP_THR_KI": ("throttle_ki", 1.0, 0.0, 1.0),
    "AP_ASPD_MIN": ("airspeed_ref_min_m_s", 1.0, 10.0, 25.0),
    "AP_ASPD_MAX": ("airspeed_ref_max_m_s", 1.0, 20.0, 40.0),
}
CM_PER_M = 100.0
#: Bounds of the envelope parameters (what a ground station may set them to).
SPEED_PARAM_RANGE_M_S = (8.0, 40.0)
ACCEL_PARAM_RANGE_M_S2 = (0.1, 5.0)
TURN_PARAM_RANGE_RAD_S = (0.05, 1.0)
LOITER_RADIUS_RANGE_M = (20.0, 2000.0)
WAYPOINT_RADIUS_RANGE_M = (5.0, 500.0)
FAILSAFE_RANGE_S = (0.05, 30.0)
L1_PERIOD_RANGE_S = (5.0, 60.0)
L1_DAMPING_RANGE = (0.5, 1.0)


def build_table(uav_id: int, commands: CommandState, nav: NavSettings, autopilot: GainsHolder | None) -> ParamTable:
    """The parameters of UAV ``uav_id``'s endpoint, bound to the live objects they change."""

    def limit(name: str) -> tuple[Callable[[], float], Callable[[float], None]]:
        return (lambda: getattr(commands.limits, name),
                lambda v: setattr(commands, "limits", replace(commands.limits, **{name: v})))

    def setting(name: str) -> tuple[Callable[[], float], Callable[[float], None]]:
        return lambda: getattr(nav, name), lambda v: setattr(nav, name, v)

    def l1(name: str) -> tuple[Callable[[], float], Callable[[float], None]]:
        return (lambda: getattr(nav.gains, name),
                lambda v: setattr(nav, "gains", replace(nav.gains, **{name: v})))

    specs = [
        ParamSpec("SYSID_THISMAV", lambda: float(uav_id), None, uav_id, uav_id, INT),
        ParamSpec("ARSPD_FBW_MIN", *limit("v_min_m_s"), *SPEED_PARAM_RANGE_M_S,
                  check=lambda v: v < commands.limits.v_max_m_s and v <= nav.cruise_speed_m_s),
        ParamSpec("ARSPD_FBW_MAX", *limit("v_max_m_s"), *SPEED_PARAM_RANGE_M_S,
                  check=lambda v: v > commands.limits.v_min_m_s and v >= nav.cruise_speed_m_s),
        ParamSpec("TRIM_ARSPD_CM", lambda: nav.cruise_speed_m_s * CM_PER_M,
                  lambda v: setattr(nav, "cruise_speed_m_s", v / CM_PER_M),
                  SPEED_PARAM_RANGE_M_S[0] * CM_PER_M, SPEED_PARAM_RANGE_M_S[1] * CM_PER_M, INT,
                  check=lambda v: commands.limits.v_min_m_s <= v / CM_PER_M <= commands.limits.v_max_m_s),
        ParamSpec("FORM_A_MAX", *limit("a_max_m_s2"), *ACCEL_PARAM_RANGE_M_S2),
        ParamSpec("FORM_OMEGA_MAX", *limit("omega_max_rad_s"), *TURN_PARAM_RANGE_RAD_S),
        ParamSpec("WP_LOITER_RAD", *setting("loiter_radius_m"), *LOITER_RADIUS_RANGE_M, INT),
        ParamSpec("WP_RADIUS", *setting("waypoint_radius_m"), *WAYPOINT_RADIUS_RANGE_M, INT),
        ParamSpec("NAVL1_PERIOD", *l1("l1_period_s"), *L1_PERIOD_RANGE_S),
        ParamSpec("NAVL1_DAMPING", *l1("l1_damping"), *L1_DAMPING_RANGE),
        ParamSpec("FS_SHORT_TIMEOUT", lambda: commands.failsafe_after_s,
                  lambda v: setattr(commands, "failsafe_after_s", v), *FAILSAFE_RANGE_S),
    ]
    if autopilot is not None:
        for name, (fld, scale, lo, hi) in AUTOPILOT_PARAMS.items():
            specs.append(ParamSpec(
                name, lambda f=fld, s=scale: getattr(autopilot.gains, f) * s,
                lambda v, f=fld, s=scale: setattr(autopilot, "gains", replace(autopilot.gains, **{f: v / s})),
                lo, hi))
    return ParamTable(specs)
