"""The inner-loop autopilot of :mod:`aircraft.autopilot` as a JSBSim ``<system>``: the same loops, run in C++
by JSBSim's flight control system instead of in Python.

:func:`system_xml` writes the loops of :meth:`aircraft.autopilot.Autopilot.update_values` as JSBSim
``fcs_function`` components in one channel, in the order of the Python arithmetic. Every loop state (rate
limiters, the clamped integrators with their conditional integration, the ground-speed reference, the previous
bank reference) is a property that a component updates from its own previous value, so the discrete-time
loop is the Python one (forward Euler at the autopilot period), not a continuous re-design. The channel runs
every ``exec_rate``-th physics step (``execrate``), i.e. at the plant's ``autopilot_rate_hz``, and only while
``ap/engaged`` is 1.

Numbers are defined once, in :class:`~aircraft.autopilot.AutopilotGains`: the scalar gains and limits are
properties ``ap/gains/<field>`` that :class:`FcsAutopilot` writes from the dataclass (so a gain changed at run
time, e.g. by a MAVLink parameter, reaches the loop); the trim tables are written into the generated XML.

The Python side touches the loop once per control step (:meth:`FcsAutopilot.command`: the commanded a and
omega) and at start-up (:meth:`FcsAutopilot.reset`: states and the held altitude).

Differences from the Python autopilot, both below the bench's resolution: the loop reads the state JSBSim
has at the start of its own frame (propagated positions and rates of this frame, air data of the previous
one) where the Python loop reads it between frames, and the ground speed is sqrt(vn^2 + ve^2) rather than
``math.hypot``.
"""

from __future__ import annotations

import shutil
from dataclasses import fields
from pathlib import Path
from typing import TYPE_CHECKING
from xml.sax.saxutils import escape

from aircraft.autopilot import (
    GRAVITY_M_S2,
    Autopilot,
    AutopilotGains,
    AutopilotInput,
    AutopilotStatus,
    SurfaceCommands,
)

if TYPE_CHECKING:
    import jsbsim

M_PER_FT = 0.3048
SURFACE_MIN, SURFACE_MAX = -1.0, 1.0
"""Range of the normalised elevator, aileron and rudder commands."""
THROTTLE_MIN, THROTTLE_MAX = 0.0, 1.0
FLAG_TRUE_ABOVE = 0.5
"""A boolean gain (``speed_loop_ground``) is written as 1.0 / 0.0 and read as true above this."""

SYSTEM_NAME = "fcs_autopilot"
"""File stem of the generated system (``<model folder>/systems/fcs_autopilot.xml``)."""

TABLE_FIELDS = (
    "trim_speed_m_s", "trim_alpha_rad", "trim_elevator", "trim_aileron", "trim_rudder", "ff_accel_m_s2", "ff_throttle",
)
"""Fields of :class:`AutopilotGains` that are written into the XML (the rest are ``ap/gains/*`` properties)."""

SCALAR_FIELDS = tuple(f.name for f in fields(AutopilotGains) if f.name not in TABLE_FIELDS)

# input properties (set from Python)
ENGAGED = "ap/engaged"
PERIOD = "ap/period-s"
A_CMD = "ap/cmd/a-mps2"
OMEGA_CMD = "ap/cmd/omega-rad_sec"
ALT_REF = "ap/ref/altitude-sl-m"
"""Held altitude above sea level [m]."""
WIND_N = "ap/wind/north-mps"
WIND_E = "ap/wind/east-mps"
TICKS = "ap/ticks"
"""How many times the channel has run (a check that it runs when it should)."""

# loop states
S_OMEGA = "ap/state/omega-f"
S_ACCEL = "ap/state/accel-f"
S_COURSE_INT = "ap/state/course-int"
S_BANK_PREV = "ap/state/bank-ref-prev"
S_ROLL_INT = "ap/state/roll-int"
S_BETA_INT = "ap/state/beta-int"
S_CLIMB_INT = "ap/state/climb-int"
S_PITCH_INT = "ap/state/pitch-int"
S_GS_REF = "ap/state/ground-speed-ref"
S_THR_INT = "ap/state/throttle-int"
STATES = (S_OMEGA, S_ACCEL, S_COURSE_INT, S_BANK_PREV, S_ROLL_INT, S_BETA_INT, S_CLIMB_INT, S_PITCH_INT, S_GS_REF,
          S_THR_INT)

# references read back for telemetry (AutopilotStatus)
BANK_REF = "ap/lat/bank-ref"
PITCH_REF = "ap/lon/pitch-ref"
CLIMB_REF = "ap/lon/climb-ref"
VA_REF = "ap/spd/airspeed-ref"


# ---- a small writer of JSBSim function XML -----------------------------------------------------------------
def _p(name: str) -> str:
    return f"<property>{name}</property>"


def _g(field_name: str) -> str:
    """A gain property."""
    return _p(f"ap/gains/{field_name}")


def _v(x: float) -> str:
    return f"<value>{float(x)!r}</value>"


def _op(tag: str, *args: str) -> str:
    return f"<{tag}>{''.join(args)}</{tag}>"


def _sum(*a: str) -> str:
    return _op("sum", *a)


def _prod(*a: str) -> str:
    return _op("product", *a)


def _diff(a: str, b: str) -> str:
    return _op("difference", a, b)


def _quot(a: str, b: str) -> str:
    return _op("quotient", a, b)


def _neg(a: str) -> str:
    return _prod(_v(-1.0), a)


def _clip(x: str, lo: str, hi: str) -> str:
    """clip(x, lo, hi) for lo <= hi (as ``aircraft.autopilot._clip``)."""
    return _op("max", lo, _op("min", x, hi))


def _sym(x: str, lim: str) -> str:
    return _clip(x, _neg(lim), lim)


def _if(cond: str, a: str, b: str) -> str:
    return _op("ifthen", cond, a, b)


def _saturation_ok(u: str, e: str, lo: float, hi: float) -> str:
    """The conditional-integration test: lo < u < hi, or saturated high with e < 0, or low with e > 0."""
    zero = _v(0.0)
    return _op(
        "or",
        _op("and", _op("gt", u, _v(lo)), _op("lt", u, _v(hi))),
        _op("and", _op("ge", u, _v(hi)), _op("lt", e, zero)),
        _op("and", _op("le", u, _v(lo)), _op("gt", e, zero)),
    )


def _table1(var: str, xs: tuple[float, ...], ys: tuple[float, ...]) -> str:
    rows = "\n".join(f"            {x!r} {y!r}" for x, y in zip(xs, ys, strict=True))
    return f"<table><independentVar>{var}</independentVar><tableData>\n{rows}\n          </tableData></table>"


def _table2(row: str, col: str, rows_x: tuple[float, ...], cols_x: tuple[float, ...],
            data: tuple[tuple[float, ...], ...]) -> str:
    head = "            " + " ".join(repr(float(c)) for c in cols_x)
    body = "\n".join(
        f"            {float(r)!r} " + " ".join(repr(float(v)) for v in vals)
        for r, vals in zip(rows_x, data, strict=True)
    )
    return (f'<table><independentVar lookup="row">{row}</independentVar>'
            f'<independentVar lookup="column">{col}</independentVar><tableData>\n{head}\n{body}\n'
            f"          </tableData></table>")


def system_xml(gains: AutopilotGains, exec_rate: int) -> str:
    """The autopilot as a JSBSim ``<system>`` document; runs every ``exec_rate``-th physics step.

    The component order and arithmetic follow :meth:`Autopilot.update_values` line by line (its comments
    name the same blocks). Units inside: m, m/s, rad (JSBSim's feet are converted on reading).
    """
    if exec_rate < 1:
        raise ValueError("exec_rate must be a positive number of physics steps")
    g = _g
    dt = _p(PERIOD)
    ft = _v(M_PER_FT)
    grav = _v(GRAVITY_M_S2)
    one, zero = _v(1.0), _v(0.0)
    smin, smax = _v(SURFACE_MIN), _v(SURFACE_MAX)
    va_raw, va, vn, ve = "ap/m/va-raw", "ap/m/va", "ap/m/vn", "ap/m/ve"
    gs_raw, vg, course, sched = "ap/m/gs-raw", "ap/m/vg", "ap/m/course", "ap/m/sched"
    cphi, sphi, ctheta = "ap/m/cos-phi", "ap/m/sin-phi", "ap/m/cos-theta"
    phi, theta, psi = _p("attitude/phi-rad"), _p("attitude/theta-rad"), _p("attitude/psi-rad")
    p_rate, q_rate = _p("velocities/p-rad_sec"), _p("velocities/q-rad_sec")
    r_rate, beta = _p("velocities/r-rad_sec"), _p("aero/beta-rad")
    cos_crab, course_rate = "ap/lat/cos-crab", "ap/lat/course-rate"
    bank_ff, bank_ref0 = "ap/lat/bank-ff", "ap/lat/bank-ref0"
    e_roll, p_ref, ail_trim, ail_fb = "ap/lat/e-roll", "ap/lat/p-ref", "ap/lat/aileron-trim", "ap/lat/aileron-fb"
    ail_ki, roll_new = "ap/lat/aileron-ki", "ap/lat/roll-int-new"
    ail_unsat, r_ref, rud_trim = "ap/lat/aileron-unsat", "ap/lat/r-ref", "ap/lat/rudder-trim"
    ail_out, rud_out, elev_out, thr_out = "ap/out/aileron", "ap/out/rudder", "ap/out/elevator", "ap/out/throttle"
    alt, e_climb, gamma_ref = "ap/lon/altitude-sl", "ap/lon/e-climb", "ap/lon/gamma-ref"
    alpha_trim, elev_trim = "ap/lon/alpha-trim", "ap/lon/elevator-trim"
    q_ref, e_pitch = "ap/lon/q-ref", "ap/lon/e-pitch"
    e_v, ff_accel, thr_ff, thr_unsat = "ap/spd/e-v", "ap/spd/ff-accel", "ap/spd/throttle-ff", "ap/spd/throttle-unsat"
    ts = gains.trim_speed_m_s

    comps: list[tuple[str, str, str | None]] = []  # (name, function body, output property)

    def c(name: str, expr: str, output: str | None = None) -> None:
        comps.append((name, expr, output))

    P = _p
    # ---- measurements
    c(va_raw, _prod(P("velocities/vt-fps"), ft))
    c(va, _op("max", P(va_raw), g("airspeed_floor_m_s")))
    c(vn, _prod(P("velocities/v-north-fps"), ft))
    c(ve, _prod(P("velocities/v-east-fps"), ft))
    c(gs_raw, _op("sqrt", _sum(_prod(P(vn), P(vn)), _prod(P(ve), P(ve)))))
    c(vg, _op("max", P(gs_raw), g("airspeed_floor_m_s")))
    c(course, _op("atan2", P(ve), P(vn)))
    c(sched, _clip(_op("pow", _quot(g("schedule_speed_m_s"), P(va)), _v(2.0)), g("schedule_min"), g("schedule_max")))
    c(cphi, _op("cos", phi))
    c(sphi, _op("sin", phi))
    c(ctheta, _op("cos", theta))
    # ---- command shaping (rate limits)
    d_om = _prod(g("omega_rate_limit_rad_s2"), dt)
    c(S_OMEGA, _sum(P(S_OMEGA), _sym(_diff(P(OMEGA_CMD), P(S_OMEGA)), d_om)))
    d_a = _prod(g("accel_rate_limit_m_s3"), dt)
    c(S_ACCEL, _sum(P(S_ACCEL), _sym(_diff(P(A_CMD), P(S_ACCEL)), d_a)))
    # ---- lateral: course rate -> bank -> aileron; rudder for coordination
    c(cos_crab, _op("max", _op("cos", _diff(P(course), psi)), g("min_cos_crab")))
    psi_dot = _quot(_sum(_prod(q_rate, P(sphi)), _prod(r_rate, P(cphi))), _op("max", P(ctheta), g("min_cos_crab")))
    c(course_rate, _quot(_prod(psi_dot, P(va), P(cos_crab)), P(vg)))
    c(bank_ff, _op("atan", _quot(_prod(P(S_OMEGA), P(vg)), _prod(grav, P(cos_crab)))))
    c(bank_ref0, _sym(_sum(P(bank_ff), P(S_COURSE_INT)), g("bank_max_rad")))
    window = _op(
        "and",
        _op("lt", _op("abs", _diff(P(OMEGA_CMD), P(S_OMEGA))), g("course_rate_int_window_rad_s")),
        _op("lt", _op("abs", _diff(P(bank_ref0), phi)), g("course_rate_int_bank_window_rad")),
    )
    course_step = _sym(
        _sum(P(S_COURSE_INT), _prod(g("course_rate_ki"), _diff(P(S_OMEGA), P(course_rate)), dt)),
        g("course_rate_int_max_rad"),
    )
    c(S_COURSE_INT, _if(window, course_step, P(S_COURSE_INT)))
    c(BANK_REF, _sym(_sum(P(bank_ff), P(S_COURSE_INT)), g("bank_max_rad")))
    c(e_roll, _diff(P(BANK_REF), phi))
    c(p_ref, _quot(_prod(g("roll_rate_ff"), _diff(P(BANK_REF), P(S_BANK_PREV))), dt))
    c(S_BANK_PREV, P(BANK_REF))
    c(ail_trim, _table1(va, ts, gains.trim_aileron))
    c(ail_fb, _prod(P(sched), _diff(_prod(g("roll_kp"), P(e_roll)), _prod(g("roll_kd"), _diff(p_rate, P(p_ref))))))
    c(ail_ki, _prod(P(sched), g("roll_ki")))
    c(roll_new, _sum(P(S_ROLL_INT), _prod(P(e_roll), dt)))
    c(ail_unsat, _sum(P(ail_trim), P(ail_fb), _prod(P(ail_ki), P(roll_new))))
    roll_kept = _if(_saturation_ok(P(ail_unsat), P(e_roll), SURFACE_MIN, SURFACE_MAX), P(roll_new), P(S_ROLL_INT))
    c(S_ROLL_INT, _if(_op("gt", P(ail_ki), zero), _sym(roll_kept, _quot(g("roll_int_max"), P(ail_ki))), roll_kept))
    c(ail_out, _clip(_sum(P(ail_trim), P(ail_fb), _prod(P(ail_ki), P(S_ROLL_INT))), smin, smax),
      "fcs/aileron-cmd-norm")
    c(r_ref, _quot(_prod(grav, P(sphi), P(ctheta)), P(va)))
    c(S_BETA_INT, _if(_op("gt", g("yaw_ki_beta"), zero),
                      _sym(_sum(P(S_BETA_INT), _prod(beta, dt)), _quot(g("yaw_int_max"), g("yaw_ki_beta"))),
                      P(S_BETA_INT)))
    rud = _sum(
        P(rud_trim),
        _prod(P(sched), _sum(
            _neg(_prod(g("yaw_k_aileron"), _diff(P(ail_out), P(ail_trim)))),
            _prod(g("yaw_k_rate"), _diff(r_rate, P(r_ref))),
            _neg(_prod(g("yaw_k_beta"), beta)),
            _neg(_prod(g("yaw_ki_beta"), P(S_BETA_INT))),
        )),
    )
    c(rud_trim, _table1(va, ts, gains.trim_rudder))
    c(rud_out, _clip(rud, smin, smax), "fcs/rudder-cmd-norm")
    # ---- longitudinal: altitude -> climb rate -> pitch -> elevator
    c(alt, _prod(P("position/h-sl-ft"), ft))
    c(CLIMB_REF, _sym(_prod(g("altitude_kp_1_s"), _diff(P(ALT_REF), P(alt))), g("climb_rate_max_m_s")))
    c(e_climb, _diff(P(CLIMB_REF), _prod(P("velocities/h-dot-fps"), ft)))
    c(S_CLIMB_INT, _sym(_sum(P(S_CLIMB_INT), _prod(g("climb_ki"), P(e_climb), dt)), g("climb_int_max_rad")))
    c(gamma_ref, _op("asin", _clip(_quot(P(CLIMB_REF), P(va)), _v(-1.0), one)))
    c(alpha_trim, _table1(va, ts, gains.trim_alpha_rad))
    load = _quot(one, _op("max", P(cphi), g("min_cos_crab")))
    alpha_turn = _sum(g("zero_lift_alpha_rad"), _prod(_diff(P(alpha_trim), g("zero_lift_alpha_rad")), load))
    c(PITCH_REF, _clip(
        _sum(P(gamma_ref), _prod(alpha_turn, P(cphi)), _prod(g("climb_kp"), P(e_climb)), P(S_CLIMB_INT)),
        g("pitch_min_rad"), g("pitch_max_rad"),
    ))
    c(q_ref, _quot(_prod(grav, P(sphi), _quot(P(sphi), _op("max", P(cphi), g("min_cos_crab"))), P(ctheta)), P(va)))
    c(e_pitch, _diff(P(PITCH_REF), theta))
    c(S_PITCH_INT, _sym(_sum(P(S_PITCH_INT), _prod(P(e_pitch), dt)), _quot(g("pitch_int_max"), g("pitch_ki"))))
    elev = _diff(
        P(elev_trim),
        _prod(P(sched), _sum(
            _prod(g("pitch_kp"), P(e_pitch)),
            _prod(g("pitch_ki"), P(S_PITCH_INT)),
            _neg(_prod(g("pitch_kd"), _diff(q_rate, P(q_ref)))),
        )),
    )
    c(elev_trim, _table1(va, ts, gains.trim_elevator))
    c(elev_out, _clip(elev, smin, smax), "fcs/elevator-cmd-norm")
    # ---- speed: a -> ground-speed reference -> speed error (ground or air) -> throttle
    c(S_GS_REF, _clip(_sum(P(S_GS_REF), _prod(P(S_ACCEL), dt)),
                      _diff(P(gs_raw), g("speed_ref_lead_m_s")), _sum(P(gs_raw), g("speed_ref_lead_m_s"))))
    e_ground = _clip(_diff(P(S_GS_REF), P(gs_raw)),
                     _diff(g("airspeed_ref_min_m_s"), P(va_raw)), _diff(g("airspeed_ref_max_m_s"), P(va_raw)))
    air_n = _diff(_prod(P(S_GS_REF), _op("cos", P(course))), P(WIND_N))
    air_e = _diff(_prod(P(S_GS_REF), _op("sin", P(course))), P(WIND_E))
    va_air = _clip(_op("sqrt", _sum(_prod(air_n, air_n), _prod(air_e, air_e))),
                   g("airspeed_ref_min_m_s"), g("airspeed_ref_max_m_s"))
    c(e_v, _if(_op("gt", g("speed_loop_ground"), _v(FLAG_TRUE_ABOVE)), e_ground, _diff(va_air, P(va_raw))))
    c(VA_REF, _sum(P(va_raw), P(e_v)))
    c(ff_accel, _sum(P(S_ACCEL), _prod(grav, _op("sin", P(gamma_ref)))))
    c(thr_ff, _table2(va, ff_accel, ts, gains.ff_accel_m_s2, gains.ff_throttle))
    c(thr_unsat, _sum(P(thr_ff), _prod(g("throttle_kp"), P(e_v)), _prod(g("throttle_ki"), P(S_THR_INT))))
    thr_step = _sym(_sum(P(S_THR_INT), _prod(P(e_v), dt)), _quot(g("throttle_int_max"), g("throttle_ki")))
    c(S_THR_INT, _if(_saturation_ok(P(thr_unsat), P(e_v), THROTTLE_MIN, THROTTLE_MAX), thr_step, P(S_THR_INT)))
    c(thr_out, _clip(_sum(P(thr_ff), _prod(g("throttle_kp"), P(e_v)), _prod(g("throttle_ki"), P(S_THR_INT))),
                     _v(THROTTLE_MIN), _v(THROTTLE_MAX)), "fcs/throttle-cmd-norm")
    c(TICKS, _sum(P(TICKS), one))

    inputs = (ENGAGED, PERIOD, A_CMD, OMEGA_CMD, ALT_REF, WIND_N, WIND_E, *STATES, TICKS,
              *(f"ap/gains/{name}" for name in SCALAR_FIELDS))
    lines = [
        '<?xml version="1.0"?>',
        "<!-- Generated by aircraft/fcs_autopilot.py from AutopilotGains: edit the generator, not this file. -->",
        f'<system name="{SYSTEM_NAME}">',
        *(f'  <property value="0">{name}</property>' for name in inputs),
        f'  <channel name="autopilot" execrate="{exec_rate}" execute="{ENGAGED}">',
    ]
    for name, expr, output in comps:
        out = f"\n    <output>{output}</output>" if output else ""
        lines.append(f'    <fcs_function name="{escape(name)}">\n      <function>{expr}</function>{out}\n'
                     "    </fcs_function>")
    lines += ["  </channel>", "</system>", ""]
    return "\n".join(lines)


def install_model(src_root: Path, aircraft: str, dest_root: Path, gains: AutopilotGains, exec_rate: int) -> None:
    """Copy ``src_root/aircraft/<aircraft>`` to ``dest_root/aircraft/<aircraft>`` with the generated system
    added (``systems/fcs_autopilot.xml``, loaded by a ``<system file=...>`` before the model's own
    ``<flight_control>``, so the surface channels see this frame's commands)."""
    src = src_root / "aircraft" / aircraft
    dst = dest_root / "aircraft" / aircraft
    shutil.copytree(src, dst)
    (dst / "systems").mkdir(exist_ok=True)
    (dst / "systems" / f"{SYSTEM_NAME}.xml").write_text(system_xml(gains, exec_rate), encoding="utf-8")
    model = dst / f"{aircraft}.xml"
    text = model.read_text(encoding="utf-8")
    at = text.find("<flight_control")
    if at < 0:
        raise ValueError(f"{model} has no <flight_control> to put the autopilot system before")
    model.write_text(text[:at] + f'<system file="{SYSTEM_NAME}"/>\n\n  ' + text[at:], encoding="utf-8")


class FcsAutopilot:
    """The JSBSim-side autopilot of one ``FGFDMExec`` (a model installed by :func:`install_model`).

    Offers what the plant and the MAVLink parameters use of :class:`~aircraft.autopilot.Autopilot`:
    ``gains`` (assigning a new dataclass rewrites the ``ap/gains/*`` properties; the trim tables are part of
    the loaded model and cannot change), ``status``, ``set_altitude_ref``, ``reset`` and the trim look-ups.
    """

    def __init__(self, fdm: jsbsim.FGFDMExec, gains: AutopilotGains, dt_s: float, home_alt_m: float) -> None:
        self._fdm = fdm
        self._home_alt_m = float(home_alt_m)
        self._tables = Autopilot(gains, dt_s)
        pm = fdm.get_property_manager()
        self._node = {name: pm.get_node(name, False) for name in (A_CMD, OMEGA_CMD, ALT_REF, BANK_REF, PITCH_REF,
                                                                   CLIMB_REF, VA_REF, S_OMEGA, S_ACCEL, S_GS_REF)}
        missing = [name for name, node in self._node.items() if node is None]
        if missing:
            raise ValueError(f"the model has no FCS autopilot properties {missing}")
        self.set_a = self._node[A_CMD].set_double_value
        self.set_omega = self._node[OMEGA_CMD].set_double_value
        fdm[PERIOD] = float(dt_s)
        self._gains = gains
        self._write_gains(gains)

    @property
    def gains(self) -> AutopilotGains:
        return self._gains

    @gains.setter
    def gains(self, new: AutopilotGains) -> None:
        for name in TABLE_FIELDS:
            if getattr(new, name) != getattr(self._gains, name):
                raise ValueError(f"AutopilotGains.{name} is part of the loaded FCS model and cannot change in flight")
        self._write_gains(new)
        self._gains = new

    def _write_gains(self, gains: AutopilotGains) -> None:
        for name in SCALAR_FIELDS:
            self._fdm[f"ap/gains/{name}"] = float(getattr(gains, name))

    def trim_alpha_rad(self, airspeed_m_s: float) -> float:
        """Level-flight trim angle of attack [rad] at an airspeed [m/s]."""
        return self._tables.trim_alpha_rad(airspeed_m_s)

    def trim_surfaces(self, airspeed_m_s: float) -> SurfaceCommands:
        """Level-flight trimmed surfaces and throttle at an airspeed [m/s]."""
        return self._tables.trim_surfaces(airspeed_m_s)

    def reset(self, meas: AutopilotInput, altitude_ref_m: float, wind_north_m_s: float, wind_east_m_s: float) -> None:
        """States as :meth:`Autopilot.reset` (references = measurements, integrators zero); altitudes above
        home [m], steady wind [m/s]."""
        fdm = self._fdm
        for name in STATES:
            fdm[name] = 0.0
        fdm[S_GS_REF] = meas.ground_speed_m_s
        fdm[S_BANK_PREV] = meas.roll_rad
        fdm[WIND_N] = float(wind_north_m_s)
        fdm[WIND_E] = float(wind_east_m_s)
        fdm[BANK_REF] = 0.0
        fdm[PITCH_REF] = 0.0
        fdm[CLIMB_REF] = 0.0
        fdm[VA_REF] = meas.airspeed_m_s
        self.set_altitude_ref(altitude_ref_m)

    def engage(self, on: bool) -> None:
        """Run the channel (True) or leave the surfaces to whoever writes them (False)."""
        self._fdm[ENGAGED] = 1.0 if on else 0.0

    def set_altitude_ref(self, altitude_m: float) -> None:
        """Change the held altitude [m above home]."""
        self._node[ALT_REF].set_double_value(self._home_alt_m + float(altitude_m))

    def command(self, a_cmd_m_s2: float, omega_cmd_rad_s: float) -> None:
        """The commanded ground-speed acceleration [m/s^2] and course rate [rad/s] until the next call."""
        self.set_a(a_cmd_m_s2)
        self.set_omega(omega_cmd_rad_s)

    @property
    def ticks(self) -> int:
        """How many times the JSBSim channel has run."""
        return round(self._fdm[TICKS])

    @property
    def status(self) -> AutopilotStatus:
        """Internal references after the last channel run, read from the properties (rad, m/s, m)."""
        n = self._node
        return AutopilotStatus(
            omega_ref_rad_s=n[S_OMEGA].get_double_value(),
            accel_ref_m_s2=n[S_ACCEL].get_double_value(),
            bank_ref_rad=n[BANK_REF].get_double_value(),
            pitch_ref_rad=n[PITCH_REF].get_double_value(),
            ground_speed_ref_m_s=n[S_GS_REF].get_double_value(),
            airspeed_ref_m_s=n[VA_REF].get_double_value(),
            altitude_ref_m=n[ALT_REF].get_double_value() - self._home_alt_m,
            climb_rate_ref_m_s=n[CLIMB_REF].get_double_value(),
        )


__all__ = ["SCALAR_FIELDS", "SYSTEM_NAME", "FcsAutopilot", "install_model", "system_xml"]
