"""Lookahead formation law: a damped, continuous nominal law for aircraft-scale formations (beside the paper's).

The paper's law (``controller.nominal``) normalises its errors by sqrt(1 + x_e^2 + y_e^2) with x_e, y_e in
metres: at aircraft scale (errors of tens of metres) it is a saturated law whose linear zone is one metre wide,
and its loops about the slot are under-damped (``docs/formation-law.md``).  This law keeps the paper's inputs
(the observer's estimates of the leader, the own state, the offsets d_i) and replaces the law itself.

Errors in the frame of the estimated leader course th0 (t = [cos, sin](th0) ahead, n = [-sin, cos](th0) to the
right; e = hat X - p - d, the vector from the UAV to its slot):

    e_al = e . t,   e_ct = e . n,   psi = wrap(theta - th0)    [m, m, rad]

Their rates with the slot moving at hat v0 t (world-frame offsets):

    e_al' = v0 - v cos(psi) + w0 e_ct,   e_ct' = -v sin(psi) - w0 e_al

Lateral (course): a lookahead of L = max(L_min, T_L v0) [m], scheduled on the estimated leader speed,

    psi_d  = chi_inf (2/pi) atan(e_ct / L'),   L' = L chi_inf (2/pi)   (slope 1/L at 0, |psi_d| < chi_inf)
    omega  = w0 + (d psi_d / d e_ct) e_ct' + k_course wrap(psi_d - psi)

Passing rule: a UAV that has to cross to the right aims ahead of its slot, one crossing to the left behind it,

    e_p = e_al + pass_m psi_d / chi_inf        (|shift| < pass_m; 0 at the slot)

so two UAVs that swap sides pass one in front of the other instead of meeting abreast, where the pair rows would
hold both (a deadlock seen with mirrored starts and after obstacles).

Longitudinal (speed): a closing speed g(e_p) = dv tanh(k_along e_p / dv), dv = v_max - margin - v0 ahead of
the slot's side and v0 - v_min - margin behind it (catch-up up to the speed bounds), then

    v_d = clip((v0 + w0 e_ct + g(e_p)) / max(cos psi, cos_floor), v_min + margin, v_max - margin)
    a   = a0 + g'(e_p) e_al' [only while v_d is not clipped] + k_speed (v_d - v)

(the feedforward leaves out the shift's own rate: it is the cross-track rate times a large gain, and noisy in
turbulence; the speed loop follows the shift as a reference instead).

Obstacle bypass: the slot of a follower may lie on an obstacle (the scenarios put obstacles on the followers'
tracks).  Flying at it head-on is the worst case of the obstacle row (psi_bar = v (1 - pi) + k4 h, zero at
h = 2.14 v / k4, where omega_max cannot turn away in time), so the law steers round it itself.  For the nearest
obstacle within ``bypass_range_m`` of clearance whose cone, of half-angle asin((D_sO + bypass_margin_m) / r) seen
from the UAV at distance r, holds the desired course theta0 + psi_d or the own course, the desired course becomes
the cone's edge on the side the own course leans to (the side the obstacle row turns to as well), and the
psi_d-rate feedforward and the 1/cos(psi) speed compensation are left out meanwhile (the latter would speed the
UAV up into its turn round the kept circle, whose rate v / (D_sO + bypass_margin_m) the speed sets).  Dead ahead
(within ``DEAD_AHEAD_RAD`` of the own course), where the own course and the row have no side, the side is the one
whose straight leg to the point the kept radius beside the obstacle passes farther from the sensed UAVs (each
flying straight on; the right on a tie or with none sensed): two UAVs that share a track, with neighbours on
either side, then part to the free sides instead of both pushing into the same neighbour.  Once the UAV turns,
the own course leans to the side it chose.

Linearised about the slot (leader straight, psi small, inner loops ideal) the feedforward terms make both loops
first-order cascades with real poles: lateral -k_course and -1/T_L, longitudinal -k_speed and -k_along (the
passing shift couples the lateral error into the speed loop one way only, so it moves no pole); the
inner-loop lag and the control tick add poles that ``lateral_loop`` and ``longitudinal_loop`` include (the
analysis and the gains are in ``docs/formation-law.md``).  Every term is continuous (no sign function, so
commands do not chatter) but the bypass's switches (side, feedforward, speed compensation), which act only with
an obstacle in the cone.

Units: positions [m], speeds [m/s], angles [rad], rates [1/s]; arrays have N rows (one per follower).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.config import ConfigError, check_fields
from controller.geometry import wrap_angle
from controller.neighbours import Obstacles, SensedUavs
from controller.nominal import NominalOutput
from controller.observer import LeaderEstimate

#: Names of the formation laws an agent can fly: the paper's (``controller.nominal``) and this module's.
LAWS = ("paper", "lookahead")
#: The least catch-up room [m/s] a speed estimate outside the bounds leaves (keeps g's tanh finite).
MIN_ROOM_M_S = 1e-3
#: An obstacle within this angle [rad] of the own course is dead ahead: the own course does not choose a side
#: there, so the bypass takes the side whose leg is clearer of the sensed UAVs.
DEAD_AHEAD_RAD = 0.035
#: The least speed [m/s] the time to a bypass point is computed with (a speed near zero leaves it finite).
MIN_SPEED_M_S = 1.0
#: The shortest leg [m] to a bypass point (a point at the UAV leaves its direction finite).
MIN_LEG_M = 1e-6
#: The least squared relative speed [m^2/s^2] of a closest approach (equal velocities: the gap stays as it is).
MIN_REL_SPEED2_M2_S2 = 1e-12


@dataclass(frozen=True)
class LookaheadParams:
    """Gains of the lookahead law.

    ``lookahead_s`` T_L [s] and ``min_lookahead_m`` L_min [m]; ``k_course_1_s``, ``k_speed_1_s``,
    ``k_along_1_s`` [1/s]; ``approach_deg`` chi_inf, the largest course offset from the leader's [deg];
    ``speed_margin_m_s`` kept from both speed bounds [m/s]; ``cos_floor`` caps the 1/cos(psi) compensation;
    ``pass_m`` the largest along-track shift of the passing rule [m] (0: no passing rule);
    ``bypass_range_m`` the clearance [m] within which obstacles are bypassed (0: no bypass) and
    ``bypass_margin_m`` [m] how far outside an obstacle's safety circle the bypass aims;
    ``v_min_m_s`` / ``v_max_m_s`` the speed bounds (from the scenario's ``[bounds]``).
    """

    v_min_m_s: float
    v_max_m_s: float
    lookahead_s: float = 3.0
    min_lookahead_m: float = 20.0
    k_course_1_s: float = 0.8
    k_speed_1_s: float = 1.0
    k_along_1_s: float = 0.3
    approach_deg: float = 60.0
    speed_margin_m_s: float = 2.0
    cos_floor: float = 0.5
    pass_m: float = 40.0
    bypass_range_m: float = 150.0
    bypass_margin_m: float = 20.0

    def __post_init__(self) -> None:
        check_fields(self, ("v_min_m_s", "v_max_m_s", "lookahead_s", "min_lookahead_m", "k_course_1_s", "k_speed_1_s",
                            "k_along_1_s", "approach_deg", "cos_floor"))
        check_fields(self, ("speed_margin_m_s", "pass_m", "bypass_range_m", "bypass_margin_m"), zero_ok=True)
        if self.approach_deg >= 90.0:
            raise ConfigError(f"approach_deg must be below 90, got {self.approach_deg}")
        if self.cos_floor > 1.0:
            raise ConfigError(f"cos_floor must be at most 1, got {self.cos_floor}")
        if self.v_min_m_s + self.speed_margin_m_s >= self.v_max_m_s - self.speed_margin_m_s:
            raise ConfigError("speed_margin_m_s leaves no speed between v_min_m_s and v_max_m_s")

    @property
    def v_low_m_s(self) -> float:
        return self.v_min_m_s + self.speed_margin_m_s

    @property
    def v_high_m_s(self) -> float:
        return self.v_max_m_s - self.speed_margin_m_s


def _closing_speed(e_al: np.ndarray, v0: np.ndarray, p: LookaheadParams) -> tuple[np.ndarray, np.ndarray]:
    """g(e_al) [m/s] and its slope g'(e_al) [1/s]: tanh with the room to each speed bound as its ceiling."""
    room = np.where(e_al >= 0, p.v_high_m_s - v0, v0 - p.v_low_m_s)
    room = np.maximum(room, MIN_ROOM_M_S)  # an estimate outside the bounds leaves no room, never a negative one
    th = np.tanh(p.k_along_1_s * e_al / room)
    return room * th, p.k_along_1_s * (1.0 - th * th)


def _leg_clearance(position_m: np.ndarray, speed_m_s: np.ndarray, target_m: np.ndarray,
                   sensed: SensedUavs | None, rows: np.ndarray) -> np.ndarray:
    """The closest approach [m] (R,) to any UAV its agent senses of a straight leg flown at the own speed from each
    of R UAVs (``rows`` of the N: position (R, 2), speed (R,)) to its point ``target_m`` (R, 2), the sensed UAVs
    flying straight on (inf: none sensed)."""
    if sensed is None or sensed.speed_m_s.shape[1] == 0:
        return np.full(rows.shape[0], np.inf)
    pos_o, v_o, th_o = sensed.position_m[rows], sensed.speed_m_s[rows], sensed.course_rad[rows]  # (R, K)
    ok = sensed.valid[rows] & np.isfinite(v_o + th_o) & np.isfinite(pos_o[..., 0] + pos_o[..., 1])
    leg = target_m - position_m  # (R, 2)
    speed = np.maximum(speed_m_s, MIN_SPEED_M_S)
    length = np.maximum(np.hypot(leg[:, 0], leg[:, 1]), MIN_LEG_M)
    t_leg = length / speed  # [s]
    vel = leg * (speed / length)[:, None]  # own velocity along the leg
    th_o = np.where(ok, th_o, 0.0)
    vel_o = np.where(ok, v_o, 0.0)[..., None] * np.stack([np.cos(th_o), np.sin(th_o)], axis=-1)  # (R, K, 2)
    r0 = position_m[:, None] - np.where(ok[..., None], pos_o, 0.0)  # own minus other
    w = vel[:, None] - vel_o  # relative velocity
    ww = np.maximum((w * w).sum(axis=-1), MIN_REL_SPEED2_M2_S2)
    tau = np.clip(-(r0 * w).sum(axis=-1) / ww, 0.0, t_leg[:, None])
    gap = r0 + w * tau[..., None]
    return np.where(ok, np.hypot(gap[..., 0], gap[..., 1]), np.inf).min(axis=-1)


def _bypass(position_m: np.ndarray, speed_m_s: np.ndarray, course_rad: np.ndarray, course_d: np.ndarray,
            obstacles: Obstacles, p: LookaheadParams, sensed: SensedUavs | None = None
            ) -> tuple[np.ndarray, np.ndarray]:
    """The desired course (N,) [rad] turned to the edge of the nearest obstacle cone that it or the own course
    points into, on the side the own course leans to; an obstacle dead ahead (``DEAD_AHEAD_RAD``) is passed on
    the side whose straight leg to the point the kept radius beside the obstacle keeps farther from the
    ``sensed`` UAVs (right on a tie or with none sensed).  Also the (N,) flags of the UAVs that bypass."""
    n = course_d.shape[0]
    if obstacles.m == 0 or p.bypass_range_m <= 0:
        return course_d, np.zeros(n, dtype=bool)
    rel = obstacles.centre_m[None] - position_m[:, None]
    dist = np.hypot(rel[..., 0], rel[..., 1])
    bearing = np.arctan2(rel[..., 1], rel[..., 0])
    off_d = wrap_angle(bearing - course_d[:, None])
    off = wrap_angle(bearing - course_rad[:, None])
    keep = obstacles.safe_radius_m[None] + p.bypass_margin_m
    half = np.arcsin(keep / np.maximum(dist, keep))  # pi/2 inside the kept circle
    near = dist - obstacles.safe_radius_m[None] < p.bypass_range_m
    blocking = near & ((np.abs(off_d) < half) | (np.abs(off) < half))
    nearest = np.argmin(np.where(blocking, dist, np.inf), axis=1)
    avoid = blocking.any(axis=1)
    each = np.arange(n)
    bearing, half, off = bearing[each, nearest], half[each, nearest], off[each, nearest]  # the nearest one's (N,)
    # the side the obstacle row turns to as well: obstacle right of the own course (off > 0) -> pass it on the
    # left; left of it -> on the right
    lean = off
    rows = np.flatnonzero(avoid & (np.abs(off) < DEAD_AHEAD_RAD))
    if rows.size:  # dead ahead the row has no side of its own: the side clearer of the other UAVs
        b = bearing[rows]
        beside = (obstacles.safe_radius_m[nearest[rows]] + p.bypass_margin_m)[:, None] * np.stack(
            [-np.sin(b), np.cos(b)], axis=-1)  # the kept radius to the right of the line of sight
        centre = obstacles.centre_m[nearest[rows]]
        pos, spd = position_m[rows], speed_m_s[rows]
        right = _leg_clearance(pos, spd, centre + beside, sensed, rows)
        left = _leg_clearance(pos, spd, centre - beside, sensed, rows)
        lean = lean.copy()
        lean[rows] = np.where(left > right, 1.0, -1.0)
    edge = np.where(lean > 0, bearing - half, bearing + half)
    return np.where(avoid, edge, course_d), avoid


def lookahead_step(
    position_m: np.ndarray,
    speed_m_s: np.ndarray,
    course_rad: np.ndarray,
    offset_d_m: np.ndarray,
    est: LeaderEstimate,
    phi: np.ndarray,
    params: LookaheadParams,
    obstacles: Obstacles | None = None,
    sensed: SensedUavs | None = None,
) -> NominalOutput:
    """Nominal commands of N followers: position (N, 2), speed (N,), course (N,), offsets d (N, 2); the static
    ``obstacles`` are bypassed (None: none), an obstacle dead ahead on the side clearer of the ``sensed`` UAVs
    (None: none sensed).

    ``phi`` (the paper's filter state) is passed through unchanged; ``body_error`` is the paper's (x_e, y_e,
    theta_e) in the UAV's own frame, so logs compare across laws."""
    p = params
    e = est.position_m - position_m - offset_d_m
    c0, s0 = np.cos(est.course_rad), np.sin(est.course_rad)
    e_al = c0 * e[:, 0] + s0 * e[:, 1]
    e_ct = -s0 * e[:, 0] + c0 * e[:, 1]
    psi = wrap_angle(course_rad - est.course_rad)
    v0, w0 = est.speed_m_s, est.course_rate_rad_s
    cpsi, spsi = np.cos(psi), np.sin(psi)
    e_al_dot = v0 - speed_m_s * cpsi + w0 * e_ct
    e_ct_dot = -speed_m_s * spsi - w0 * e_al
    # lateral: lookahead guidance with the desired offset's rate fed forward
    look = np.maximum(p.min_lookahead_m, p.lookahead_s * np.abs(v0))
    chi = math.radians(p.approach_deg)
    scale = chi * 2.0 / math.pi
    look_s = look * scale
    ratio = e_ct / look_s
    psi_d = scale * np.arctan(ratio)
    dpsi_d = scale / (look_s * (1.0 + ratio * ratio))
    course_d = est.course_rad + psi_d
    if obstacles is not None:
        course_d, avoid = _bypass(position_m, speed_m_s, course_rad, course_d, obstacles, p, sensed)
    else:
        avoid = np.zeros(course_d.shape[0], dtype=bool)
    ff = np.where(avoid, 0.0, dpsi_d * e_ct_dot)
    omega = w0 + ff + p.k_course_1_s * wrap_angle(course_d - course_rad)
    # longitudinal: closing speed on the along-track error shifted by the passing rule, speed up to the bounds
    e_p = e_al + (p.pass_m / chi) * psi_d
    g, dg = _closing_speed(e_p, v0, p)
    # no 1/cos compensation while bypassing: it would speed the UAV up into its turn round the obstacle
    want = (v0 + w0 * e_ct + g) / np.where(avoid, 1.0, np.maximum(cpsi, p.cos_floor))
    v_d = np.clip(want, p.v_low_m_s, p.v_high_m_s)
    free = want == v_d
    accel = est.accel_m_s2 + np.where(free, dg * e_al_dot, 0.0) + p.k_speed_1_s * (v_d - speed_m_s)
    c, s = np.cos(course_rad), np.sin(course_rad)
    body = np.stack([c * e[:, 0] + s * e[:, 1], -s * e[:, 0] + c * e[:, 1], -psi], axis=1)
    return NominalOutput(u_nom=np.stack([accel, omega], axis=1), phi_next=phi, body_error=body)


# ---- linearised loops about the slot (analysis; ``docs/formation-law.md``) ------------------------------------


@dataclass(frozen=True)
class InnerLoop:
    """The inner loop as the outer loop sees it: first-order lags [s] of the course rate and of the
    acceleration, a pure delay [s] (modelled by a first-order Pade term), and the control tick [s]
    (a zero-order hold adds half a tick of delay)."""

    tau_omega_s: float = 0.35
    tau_a_s: float = 0.15
    delay_s: float = 0.06
    tick_s: float = 0.02

    def total_delay_s(self) -> float:
        return self.delay_s + 0.5 * self.tick_s


def _lag_delay(tau: float, delay: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """State-space (A, B, C, D) of 1 / (1 + tau s) times the Pade delay (1 - s d/2) / (1 + s d/2)."""
    if delay <= 0:
        return np.array([[-1.0 / tau]]), np.array([[1.0 / tau]]), np.array([[1.0]]), np.array([[0.0]])
    # Pade stage: z' = -(2/d) z + u, y1 = -u + (4/d) z; lag stage: w' = (y1 - w) / tau, y = w
    k = 2.0 / delay
    a = np.array([[-k, 0.0], [2.0 * k / tau, -1.0 / tau]])
    b = np.array([[1.0], [-1.0 / tau]])
    c = np.array([[0.0, 1.0]])
    return a, b, c, np.array([[0.0]])


def lateral_loop(law: str, gains: dict[str, float], v0_m_s: float, inner: InnerLoop) -> np.ndarray:
    """Closed-loop matrix A of the lateral loop about the slot (leader straight at ``v0_m_s``).

    States: cross-track error y [m], course offset psi = theta - th0 [rad], then the inner-loop states.
    ``law`` "paper": omega = k3 v0 y + K_theta (-psi), K_theta = (dw_max + eps_w) / (2 layer_theta) (the linear
    zone of the paper's law; gains ``k3``, ``k_theta``); "lookahead": omega = (1/L)(-v0 psi) + k_course (y/L - psi)
    (gains ``lookahead_s``, ``k_course``; L = T_L v0).  The commanded omega passes the inner loop (lag and delay)
    before it turns the course: y' = -v0 psi, psi' = omega_applied.
    """
    ai, bi, ci, _ = _lag_delay(inner.tau_omega_s, inner.total_delay_s())
    m = ai.shape[0]
    if law == "paper":
        k_y, k_psi = gains["k3"] * v0_m_s, -gains["k_theta"]
    elif law == "lookahead":
        look = gains["lookahead_s"] * v0_m_s
        k_y, k_psi = gains["k_course"] / look, -v0_m_s / look - gains["k_course"]
    else:
        raise ConfigError(f"law must be one of {LAWS}, got {law!r}")
    a = np.zeros((2 + m, 2 + m))
    a[0, 1] = -v0_m_s
    a[1, 2:] = ci[0]
    a[2:, 2:] = ai
    a[2:, 0] = bi[:, 0] * k_y
    a[2:, 1] = bi[:, 0] * k_psi
    return a


def longitudinal_loop(law: str, gains: dict[str, float], inner: InnerLoop) -> np.ndarray:
    """Closed-loop matrix A of the along-track loop about the slot.

    States: along-track error x [m], speed error e_v = v - v0 [m/s], the paper's filter phi (paper only), then
    the inner-loop states.  "paper" (inside the boundary layer of sgn(s), K_s = (da_max + eps_a) / layer_s):
    a = -phi + alpha1 x - K_s (e_v - phi), phi' = -phi + alpha1 x (gains ``alpha1``, ``k_s``); "lookahead":
    a = k_along (-e_v) + k_speed (k_along x - e_v) (gains ``k_along``, ``k_speed``).  x' = -e_v, e_v' = a_applied.
    """
    ai, bi, ci, _ = _lag_delay(inner.tau_a_s, inner.total_delay_s())
    m = ai.shape[0]
    if law == "paper":
        al, ks = gains["alpha1"], gains["k_s"]
        a = np.zeros((3 + m, 3 + m))
        a[0, 1] = -1.0
        a[1, 3:] = ci[0]
        a[2, 0], a[2, 2] = al, -1.0
        a[3:, 3:] = ai
        # commanded a = alpha1 x - phi - k_s e_v + k_s phi
        a[3:, 0] = bi[:, 0] * al
        a[3:, 1] = bi[:, 0] * -ks
        a[3:, 2] = bi[:, 0] * (ks - 1.0)
        return a
    if law == "lookahead":
        kx, kv = gains["k_along"], gains["k_speed"]
        a = np.zeros((2 + m, 2 + m))
        a[0, 1] = -1.0
        a[1, 2:] = ci[0]
        a[2:, 2:] = ai
        a[2:, 0] = bi[:, 0] * kv * kx
        a[2:, 1] = bi[:, 0] * -(kx + kv)
        return a
    raise ConfigError(f"law must be one of {LAWS}, got {law!r}")


def damping(a: np.ndarray) -> tuple[float, float]:
    """(smallest damping ratio, its natural frequency [rad/s]) over the eigenvalues of a closed-loop matrix;
    a damping ratio below 0 means the loop is unstable."""
    eig = np.linalg.eigvals(a)
    wn = np.abs(eig)
    zeta = np.where(wn > 0, -eig.real / np.where(wn > 0, wn, 1.0), 1.0)
    k = int(np.argmin(zeta))
    return float(zeta[k]), float(wn[k])
