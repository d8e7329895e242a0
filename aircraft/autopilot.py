"""Inner-loop autopilot: turns a commanded (a, omega) into elevator, aileron, rudder and throttle.

Pure Python/numpy (no JSBSim): the plant feeds it an :class:`AutopilotInput` every autopilot tick and
writes the returned :class:`SurfaceCommands` to its flight model.

Structure (one aircraft, scalar math; every angle in rad, every rate in rad/s, speeds in m/s):

- lateral: omega_cmd -> rate limit -> coordinated bank phi = atan(V_g omega / (g cos(crab))) (reduces to
  atan(V omega / g) in calm air) plus a small clamped integral of the course-rate error that runs only
  once the rate-limited command has caught up -> bank clip -> roll PI-D on the aileron; the rudder
  cancels adverse yaw and feeds back yaw-rate error (against the coordinated-turn yaw rate) and sideslip.
- speed: a_cmd -> rate limit -> a ground-speed reference integrated from it and kept within
  +-``speed_ref_lead_m_s`` of the measured ground speed -> throttle = trimmed feed-forward table
  thr(V_air, a + g sin(gamma_ref)) + PI with conditional integration (anti-windup). By default
  (``speed_loop_ground``) **the PI tracks ground speed**, the quantity the controller commands, and the
  airspeed is only guarded to [``airspeed_ref_min_m_s``, ``airspeed_ref_max_m_s``]; the alternative
  holds an airspeed reference derived with the steady wind (gusts then show up in ground speed).
- altitude: altitude error -> climb-rate command -> climb-rate PI -> pitch reference (trim alpha from a
  table, turn compensation for the load factor) -> pitch PD + I on the elevator, with trim feed-forward.

Surface gains are scheduled by (V_sched / V)^2. All gains live in one frozen :class:`AutopilotGains`
per aircraft (:data:`FW110_GAINS` for the project's ``fw110`` model).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass

import numpy as np

from controller.geometry import wrap_angle_float

GRAVITY_M_S2 = 9.80665
"""Standard gravity [m/s^2]."""

# Trim tables of the fw110 model (JSBSim 1.3.3 do_trim on a copy of the model whose propeller inertia is
# raised to 0.1 slug ft^2 so that trim converges; steady states do not depend on that inertia).
# Regenerate with: python bench/autopilot_tracking.py --trim-tables
_FW110_TRIM_SPEED_M_S = (12.0, 14.0, 16.0, 18.0, 20.0, 22.0, 24.0, 26.0, 28.0, 30.0, 32.0)
_FW110_TRIM_ALPHA_RAD = (
    0.1054,
    0.0645,
    0.0377,
    0.0191,
    0.0057,
    -0.0042,
    -0.0118,
    -0.0177,
    -0.0223,
    -0.0261,
    -0.0292,
)
_FW110_TRIM_ELEVATOR = (
    -0.5043,
    -0.3665,
    -0.2634,
    -0.1864,
    -0.1282,
    -0.0833,
    -0.0482,
    -0.0203,
    0.0027,
    0.0243,
    0.0421,
)
_FW110_TRIM_AILERON = (0.0669, 0.0531, 0.0447, 0.0385, 0.0343, 0.0321, 0.0313, 0.0307, 0.0304, 0.0312, 0.0319)
_FW110_TRIM_RUDDER = (-0.0002, 0.0081, 0.0132, 0.0169, 0.0194, 0.0208, 0.0212, 0.0216, 0.0218, 0.0213, 0.0208)
# Throttle for steady flight with specific excess power a [m/s^2] (trimmed as a climb with sin(gamma) = a/g),
# rows: _FW110_TRIM_SPEED_M_S, columns: _FW110_FF_ACCEL_M_S2; 0.0 / 1.0 where the trim saturates.
_FW110_FF_ACCEL_M_S2 = (-1.0, -0.5, 0.0, 0.5, 1.0, 1.5, 2.0)
_FW110_FF_THROTTLE = (
    (0.0, 0.0535, 0.1041, 0.167, 0.2392, 0.3169, 0.4002),
    (0.0199, 0.0639, 0.1212, 0.1822, 0.2571, 0.3394, 0.4271),
    (0.0322, 0.0796, 0.1442, 0.2102, 0.2816, 0.3674, 0.4591),
    (0.0504, 0.1028, 0.1705, 0.2449, 0.3207, 0.4016, 0.4971),
    (0.0752, 0.1324, 0.2028, 0.2861, 0.3672, 0.4524, 0.5416),
    (0.113, 0.1737, 0.2486, 0.3384, 0.4299, 0.5214, 0.6171),
    (0.1639, 0.2311, 0.3125, 0.4091, 0.5108, 0.6082, 0.7192),
    (0.2263, 0.2998, 0.3879, 0.4914, 0.6054, 0.7245, 0.8458),
    (0.301, 0.3808, 0.4782, 0.6014, 0.732, 0.8619, 0.9906),
    (0.3924, 0.4876, 0.6056, 0.738, 0.8773, 1.0, 1.0),
    (0.5169, 0.6199, 0.7529, 0.8946, 1.0, 1.0, 1.0),
)


@dataclass(frozen=True)
class AutopilotGains:
    """Gains, limits and trim tables of the inner loop for one aircraft.

    Surface outputs are normalised commands in [-1, 1] (throttle in [0, 1]). Sign conventions of the
    fw110 FCS: positive elevator = nose down, positive aileron = roll right, positive rudder = nose left.
    """

    # gain scheduling: every surface gain is multiplied by clip((schedule_speed / V)^2, min, max)
    schedule_speed_m_s: float = 20.0
    schedule_min: float = 0.4
    schedule_max: float = 2.5
    airspeed_floor_m_s: float = 8.0
    """Speeds below this are clamped before dividing (guards against nonsense at start-up)."""

    # command shaping
    omega_rate_limit_rad_s2: float = 2.0
    accel_rate_limit_m_s3: float = 20.0

    # lateral: course rate -> bank
    bank_max_rad: float = math.radians(45.0)
    course_rate_ki: float = 0.5
    """Bank [rad] per (rad/s of course-rate error) per second."""
    course_rate_int_max_rad: float = math.radians(5.0)
    course_rate_int_window_rad_s: float = 0.02
    """The course-rate integral runs only while |omega_cmd - omega_ratelimited| is below this ..."""
    course_rate_int_bank_window_rad: float = math.radians(3.0)
    """... and the bank is within this of its reference (no wind-up during the roll-in)."""
    min_cos_crab: float = 0.5

    # roll PI-D on aileron [per rad, per rad s, per rad/s]
    roll_kp: float = 2.5
    roll_ki: float = 0.3
    roll_kd: float = 0.12
    roll_int_max: float = 0.3
    """Clamp of the roll integral's contribution [aileron command]."""
    roll_rate_ff: float = 0.0
    """Fraction of the bank reference's rate fed forward into the roll damping term: the D term acts on
    (p - roll_rate_ff * bank_ref'), so a commanded roll-in is not damped as a disturbance (0 = off)."""

    # rudder: adverse-yaw cancellation [rudder per aileron], yaw-rate error [per rad/s], sideslip [per rad]
    yaw_k_aileron: float = 0.6
    yaw_k_rate: float = 0.6
    yaw_k_beta: float = 1.5
    yaw_ki_beta: float = 2.0
    """Rudder per (rad s) of integrated sideslip."""
    yaw_int_max: float = 0.2
    """Clamp of the sideslip integral's contribution [rudder command]."""

    # altitude -> climb rate -> pitch
    altitude_kp_1_s: float = 0.5
    climb_rate_max_m_s: float = 3.0
    climb_kp: float = 0.06
    """Pitch [rad] per (m/s of climb-rate error)."""
    climb_ki: float = 0.04
    climb_int_max_rad: float = math.radians(8.0)
    zero_lift_alpha_rad: float = -0.05
    """Alpha of zero lift: the turn compensation scales (alpha_trim - this) by the load factor."""
    pitch_min_rad: float = math.radians(-15.0)
    pitch_max_rad: float = math.radians(20.0)

    # pitch loop on elevator [per rad, per rad s, per rad/s]
    pitch_kp: float = 3.0
    pitch_ki: float = 1.0
    pitch_kd: float = 0.6
    pitch_int_max: float = 0.3

    # speed loop
    speed_loop_ground: bool = True
    """True: the throttle PI acts on the ground-speed error (the controller's v), the airspeed only
    guarded to [airspeed_ref_min, airspeed_ref_max]. False: it holds an airspeed reference derived
    from the ground-speed reference and the steady wind (gusts then show up in ground speed)."""
    speed_ref_lead_m_s: float = 1.5
    airspeed_ref_min_m_s: float = 13.0
    airspeed_ref_max_m_s: float = 30.0
    throttle_kp: float = 0.12
    """Throttle per (m/s of airspeed error)."""
    throttle_ki: float = 0.08
    throttle_int_max: float = 0.3

    # trim tables (see module constants); aileron/rudder trims cancel propeller torque and p-factor
    trim_speed_m_s: tuple[float, ...] = _FW110_TRIM_SPEED_M_S
    trim_alpha_rad: tuple[float, ...] = _FW110_TRIM_ALPHA_RAD
    trim_elevator: tuple[float, ...] = _FW110_TRIM_ELEVATOR
    trim_aileron: tuple[float, ...] = _FW110_TRIM_AILERON
    trim_rudder: tuple[float, ...] = _FW110_TRIM_RUDDER
    ff_accel_m_s2: tuple[float, ...] = _FW110_FF_ACCEL_M_S2
    ff_throttle: tuple[tuple[float, ...], ...] = _FW110_FF_THROTTLE

    def __post_init__(self) -> None:
        n = len(self.trim_speed_m_s)
        for name in ("trim_alpha_rad", "trim_elevator", "trim_aileron", "trim_rudder", "ff_throttle"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"AutopilotGains.{name} needs {n} entries (one per trim speed)")
        if any(len(row) != len(self.ff_accel_m_s2) for row in self.ff_throttle):
            raise ValueError("AutopilotGains.ff_throttle rows need one entry per ff_accel_m_s2 value")
        if list(self.trim_speed_m_s) != sorted(self.trim_speed_m_s):
            raise ValueError("AutopilotGains.trim_speed_m_s must be increasing")


FW110_GAINS = AutopilotGains()
"""Gains of the project's ``fw110`` model (tuned against ``bench/autopilot_tracking.py``)."""


@dataclass(frozen=True)
class AutopilotInput:
    """One aircraft's measurements at an autopilot tick (SI units, angles in rad, NED frame)."""

    airspeed_m_s: float
    ground_speed_m_s: float
    course_rad: float
    altitude_m: float
    climb_rate_m_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    p_rad_s: float
    q_rad_s: float
    r_rad_s: float
    sideslip_rad: float
    wind_north_m_s: float = 0.0
    """Steady (mean) wind, not the gusts: an estimate a real autopilot would also have."""
    wind_east_m_s: float = 0.0


@dataclass(frozen=True)
class SurfaceCommands:
    """Normalised surface commands: elevator/aileron/rudder in [-1, 1], throttle in [0, 1]."""

    elevator: float
    aileron: float
    rudder: float
    throttle: float


@dataclass
class AutopilotStatus:
    """Internal references after the last update, for telemetry (rad, m/s, m)."""

    omega_ref_rad_s: float = 0.0
    accel_ref_m_s2: float = 0.0
    bank_ref_rad: float = 0.0
    pitch_ref_rad: float = 0.0
    ground_speed_ref_m_s: float = 0.0
    airspeed_ref_m_s: float = 0.0
    altitude_ref_m: float = 0.0
    climb_rate_ref_m_s: float = 0.0


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else (hi if x > hi else x)


class _Table1D:
    """Clamped linear interpolation on scalars (faster than np.interp for one value)."""

    def __init__(self, x: tuple[float, ...], y: tuple[float, ...]) -> None:
        self.x = [float(v) for v in x]
        self.y = [float(v) for v in y]

    def index(self, xq: float) -> tuple[int, float]:
        """Segment index i and fraction f in [0, 1] with xq clamped to the table."""
        x = self.x
        if xq <= x[0]:
            return 0, 0.0
        if xq >= x[-1]:
            return len(x) - 2, 1.0
        i = bisect_right(x, xq) - 1
        return i, (xq - x[i]) / (x[i + 1] - x[i])

    def __call__(self, xq: float) -> float:
        i, f = self.index(xq)
        return self.y[i] + f * (self.y[i + 1] - self.y[i])

    def at(self, i: int, f: float) -> float:
        """The value at segment ``i``, fraction ``f`` (from :meth:`index` of a table on the same axis)."""
        return self.y[i] + f * (self.y[i + 1] - self.y[i])


@dataclass
class _LoopState:
    omega_f: float = 0.0
    accel_f: float = 0.0
    course_int_rad: float = 0.0
    beta_int: float = 0.0
    roll_int: float = 0.0
    climb_int_rad: float = 0.0
    pitch_int: float = 0.0
    throttle_int: float = 0.0
    ground_speed_ref_m_s: float = 0.0
    altitude_ref_m: float = 0.0
    bank_ref_prev_rad: float = 0.0


class Autopilot:
    """Inner loop of one aircraft, run at a fixed period ``dt_s`` [s].

    Call :meth:`reset` once with the first measurement, then :meth:`update` every tick.
    """

    def __init__(self, gains: AutopilotGains, dt_s: float) -> None:
        if dt_s <= 0.0:
            raise ValueError("autopilot period must be positive")
        self.gains = gains
        self.dt_s = float(dt_s)
        self._trim_alpha = _Table1D(gains.trim_speed_m_s, gains.trim_alpha_rad)
        self._trim_elevator = _Table1D(gains.trim_speed_m_s, gains.trim_elevator)
        self._trim_aileron = _Table1D(gains.trim_speed_m_s, gains.trim_aileron)
        self._trim_rudder = _Table1D(gains.trim_speed_m_s, gains.trim_rudder)
        self._ff_speed = _Table1D(gains.trim_speed_m_s, gains.trim_speed_m_s)
        self._ff_accel = _Table1D(gains.ff_accel_m_s2, gains.ff_accel_m_s2)
        self._ff_throttle = np.asarray(gains.ff_throttle, dtype=float).tolist()
        self._s = _LoopState()
        self.status = AutopilotStatus()

    # --- trim look-ups -------------------------------------------------------------------------
    def trim_alpha_rad(self, airspeed_m_s: float) -> float:
        """Level-flight trim angle of attack [rad] at an airspeed [m/s]."""
        return self._trim_alpha(airspeed_m_s)

    def trim_surfaces(self, airspeed_m_s: float) -> SurfaceCommands:
        """Level-flight trimmed surfaces and throttle at an airspeed [m/s]."""
        return SurfaceCommands(
            elevator=self._trim_elevator(airspeed_m_s),
            aileron=self._trim_aileron(airspeed_m_s),
            rudder=self._trim_rudder(airspeed_m_s),
            throttle=self.feedforward_throttle(airspeed_m_s, 0.0),
        )

    def feedforward_throttle(self, airspeed_m_s: float, accel_m_s2: float) -> float:
        """Trimmed throttle for airspeed [m/s] and specific excess power [m/s^2] (bilinear, clamped)."""
        i, fi = self._ff_speed.index(airspeed_m_s)
        return self._feedforward_at(i, fi, accel_m_s2)

    def _feedforward_at(self, i: int, fi: float, accel_m_s2: float) -> float:
        """:meth:`feedforward_throttle` with the airspeed already looked up (segment i, fraction fi)."""
        j, fj = self._ff_accel.index(accel_m_s2)
        t = self._ff_throttle
        lo = t[i][j] + fj * (t[i][j + 1] - t[i][j])
        hi = t[i + 1][j] + fj * (t[i + 1][j + 1] - t[i + 1][j])
        return lo + fi * (hi - lo)

    # --- loop ----------------------------------------------------------------------------------
    def reset(self, meas: AutopilotInput, altitude_ref_m: float | None = None) -> None:
        """Start from the current flight condition: references = measurements, integrators zero."""
        self._s = _LoopState(
            ground_speed_ref_m_s=meas.ground_speed_m_s,
            altitude_ref_m=meas.altitude_m if altitude_ref_m is None else float(altitude_ref_m),
            bank_ref_prev_rad=meas.roll_rad,
        )
        self.status = AutopilotStatus(
            ground_speed_ref_m_s=meas.ground_speed_m_s,
            airspeed_ref_m_s=meas.airspeed_m_s,
            altitude_ref_m=self._s.altitude_ref_m,
        )

    def set_altitude_ref(self, altitude_m: float) -> None:
        """Change the held altitude [m].

        No MAVLink command maps to it yet; the tests use it to force an altitude loss (the envelope events)."""
        self._s.altitude_ref_m = float(altitude_m)

    def update(self, meas: AutopilotInput, a_cmd_m_s2: float, omega_cmd_rad_s: float) -> SurfaceCommands:
        """One tick: commanded ground-speed acceleration [m/s^2] and course rate [rad/s] -> surfaces."""
        return SurfaceCommands(*self.update_values(
            meas.airspeed_m_s, meas.ground_speed_m_s, meas.course_rad, meas.altitude_m, meas.climb_rate_m_s,
            meas.roll_rad, meas.pitch_rad, meas.yaw_rad, meas.p_rad_s, meas.q_rad_s, meas.r_rad_s,
            meas.sideslip_rad, meas.wind_north_m_s, meas.wind_east_m_s, a_cmd_m_s2, omega_cmd_rad_s,
        ))

    def update_values(
        self,
        airspeed_m_s: float,
        ground_speed_m_s: float,
        course_rad: float,
        altitude_m: float,
        climb_rate_m_s: float,
        roll_rad: float,
        pitch_rad: float,
        yaw_rad: float,
        p_rad_s: float,
        q_rad_s: float,
        r_rad_s: float,
        sideslip_rad: float,
        wind_north_m_s: float,
        wind_east_m_s: float,
        a_cmd_m_s2: float,
        omega_cmd_rad_s: float,
    ) -> tuple[float, float, float, float]:
        """:meth:`update` on plain floats (the fields of :class:`AutopilotInput`, then a [m/s^2] and omega
        [rad/s]); returns (elevator, aileron, rudder, throttle). The plant's hot path: it skips building the
        input and output records and looks the airspeed up once in the trim tables (all share one speed axis),
        with the same arithmetic as :meth:`update`."""
        g = self.gains
        s = self._s
        dt = self.dt_s
        clip = _clip
        va = max(airspeed_m_s, g.airspeed_floor_m_s)
        vg = max(ground_speed_m_s, g.airspeed_floor_m_s)
        sched = clip((g.schedule_speed_m_s / va) ** 2, g.schedule_min, g.schedule_max)
        phi = roll_rad
        theta = pitch_rad
        cphi = math.cos(phi)
        sphi = math.sin(phi)
        ctheta = math.cos(theta)
        # one look-up of va on the shared speed axis of the trim tables (same i, f as each table's own)
        i_va, f_va = self._trim_alpha.index(va)

        # ---- command shaping (rate limits)
        d_om = g.omega_rate_limit_rad_s2 * dt
        s.omega_f += clip(omega_cmd_rad_s - s.omega_f, -d_om, d_om)
        d_a = g.accel_rate_limit_m_s3 * dt
        s.accel_f += clip(a_cmd_m_s2 - s.accel_f, -d_a, d_a)

        # ---- lateral: course rate -> bank -> aileron; rudder for coordination
        cos_crab = max(math.cos(wrap_angle_float(course_rad - yaw_rad)), g.min_cos_crab)
        psi_dot = (q_rad_s * sphi + r_rad_s * cphi) / max(ctheta, g.min_cos_crab)
        course_rate = psi_dot * va * cos_crab / vg
        bank_ff = math.atan(s.omega_f * vg / (GRAVITY_M_S2 * cos_crab))
        bank_ref = clip(bank_ff + s.course_int_rad, -g.bank_max_rad, g.bank_max_rad)
        if (
            abs(omega_cmd_rad_s - s.omega_f) < g.course_rate_int_window_rad_s
            and abs(bank_ref - phi) < g.course_rate_int_bank_window_rad
        ):
            s.course_int_rad = clip(
                s.course_int_rad + g.course_rate_ki * (s.omega_f - course_rate) * dt,
                -g.course_rate_int_max_rad,
                g.course_rate_int_max_rad,
            )
        bank_ref = clip(bank_ff + s.course_int_rad, -g.bank_max_rad, g.bank_max_rad)
        e_roll = bank_ref - phi
        p_ref = g.roll_rate_ff * (bank_ref - s.bank_ref_prev_rad) / dt
        s.bank_ref_prev_rad = bank_ref
        ail_trim = self._trim_aileron.at(i_va, f_va)
        ail_fb = sched * (g.roll_kp * e_roll - g.roll_kd * (p_rad_s - p_ref))
        ail_int_gain = sched * g.roll_ki
        new_int = s.roll_int + e_roll * dt
        ail = ail_trim + ail_fb + ail_int_gain * new_int
        if -1.0 < ail < 1.0 or (ail >= 1.0 and e_roll < 0.0) or (ail <= -1.0 and e_roll > 0.0):
            s.roll_int = new_int
        if ail_int_gain > 0.0:
            lim = g.roll_int_max / ail_int_gain
            s.roll_int = clip(s.roll_int, -lim, lim)
        ail = clip(ail_trim + ail_fb + ail_int_gain * s.roll_int, -1.0, 1.0)

        r_ref = GRAVITY_M_S2 * sphi * ctheta / va
        if g.yaw_ki_beta > 0.0:
            lim = g.yaw_int_max / g.yaw_ki_beta
            s.beta_int = clip(s.beta_int + sideslip_rad * dt, -lim, lim)
        rud = self._trim_rudder.at(i_va, f_va) + sched * (
            -g.yaw_k_aileron * (ail - ail_trim)
            + g.yaw_k_rate * (r_rad_s - r_ref)
            - g.yaw_k_beta * sideslip_rad
            - g.yaw_ki_beta * s.beta_int
        )
        rud = clip(rud, -1.0, 1.0)

        # ---- longitudinal: altitude -> climb rate -> pitch -> elevator
        climb_ref = clip(
            g.altitude_kp_1_s * (s.altitude_ref_m - altitude_m),
            -g.climb_rate_max_m_s,
            g.climb_rate_max_m_s,
        )
        e_climb = climb_ref - climb_rate_m_s
        s.climb_int_rad = clip(
            s.climb_int_rad + g.climb_ki * e_climb * dt, -g.climb_int_max_rad, g.climb_int_max_rad
        )
        gamma_ref = math.asin(clip(climb_ref / va, -1.0, 1.0))
        load = 1.0 / max(cphi, g.min_cos_crab)
        alpha_trim = self._trim_alpha.at(i_va, f_va)
        alpha_turn = g.zero_lift_alpha_rad + (alpha_trim - g.zero_lift_alpha_rad) * load
        pitch_ref = clip(
            gamma_ref + alpha_turn * cphi + g.climb_kp * e_climb + s.climb_int_rad,
            g.pitch_min_rad,
            g.pitch_max_rad,
        )
        q_ref = GRAVITY_M_S2 * sphi * (sphi / max(cphi, g.min_cos_crab)) * ctheta / va
        e_pitch = pitch_ref - theta
        s.pitch_int = clip(
            s.pitch_int + e_pitch * dt, -g.pitch_int_max / g.pitch_ki, g.pitch_int_max / g.pitch_ki
        )
        elev = self._trim_elevator.at(i_va, f_va) - sched * (
            g.pitch_kp * e_pitch + g.pitch_ki * s.pitch_int - g.pitch_kd * (q_rad_s - q_ref)
        )
        elev = clip(elev, -1.0, 1.0)

        # ---- speed: a -> ground-speed reference -> speed error (ground or air) -> throttle
        s.ground_speed_ref_m_s = clip(
            s.ground_speed_ref_m_s + s.accel_f * dt,
            ground_speed_m_s - g.speed_ref_lead_m_s,
            ground_speed_m_s + g.speed_ref_lead_m_s,
        )
        if g.speed_loop_ground:
            e_v = s.ground_speed_ref_m_s - ground_speed_m_s
            # airspeed guard: never push the airspeed outside [airspeed_ref_min, airspeed_ref_max]
            e_v = clip(
                e_v,
                g.airspeed_ref_min_m_s - airspeed_m_s,
                g.airspeed_ref_max_m_s - airspeed_m_s,
            )
            va_ref = airspeed_m_s + e_v
        else:
            air_n = s.ground_speed_ref_m_s * math.cos(course_rad) - wind_north_m_s
            air_e = s.ground_speed_ref_m_s * math.sin(course_rad) - wind_east_m_s
            va_ref = clip(math.hypot(air_n, air_e), g.airspeed_ref_min_m_s, g.airspeed_ref_max_m_s)
            e_v = va_ref - airspeed_m_s
        thr_ff = self._feedforward_at(i_va, f_va, s.accel_f + GRAVITY_M_S2 * math.sin(gamma_ref))
        thr_unsat = thr_ff + g.throttle_kp * e_v + g.throttle_ki * s.throttle_int
        if 0.0 < thr_unsat < 1.0 or (thr_unsat >= 1.0 and e_v < 0.0) or (thr_unsat <= 0.0 and e_v > 0.0):
            lim = g.throttle_int_max / g.throttle_ki
            s.throttle_int = clip(s.throttle_int + e_v * dt, -lim, lim)
        thr = clip(thr_ff + g.throttle_kp * e_v + g.throttle_ki * s.throttle_int, 0.0, 1.0)

        st = self.status
        st.omega_ref_rad_s = s.omega_f
        st.accel_ref_m_s2 = s.accel_f
        st.bank_ref_rad = bank_ref
        st.pitch_ref_rad = pitch_ref
        st.ground_speed_ref_m_s = s.ground_speed_ref_m_s
        st.airspeed_ref_m_s = va_ref
        st.altitude_ref_m = s.altitude_ref_m
        st.climb_rate_ref_m_s = climb_ref
        return elev, ail, rud, thr


__all__ = [
    "FW110_GAINS",
    "GRAVITY_M_S2",
    "Autopilot",
    "AutopilotGains",
    "AutopilotInput",
    "AutopilotStatus",
    "SurfaceCommands",
]
