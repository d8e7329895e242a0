"""The per-UAV safety QP of the paper's section 6, solved exactly in 2-D and, as a reference, with OSQP.

For each agent, with u = [a, omega]:

    minimise   |u - u_nom|^2
    subject to E_k u <= c_k        for the collision rows k (UAV pairs and obstacles)   (soft, see below)
               e_s u <= c_s        the speed-CBF row                                    (hard)
               |a| <= a_max, |omega| <= omega_max                                       (hard)

The box may instead be given per agent (``QpRows.box_lo`` / ``box_hi``, each inside the symmetric one): an
asymmetric, speed-dependent and rate-limited box (``controller.disturbance_observer.InputModel``).

This is the Euclidean projection of u_nom onto a convex polygon.  The exact solver enumerates the candidates
of every active set (u_nom itself, its projection onto each row's line, each intersection of two rows' lines),
keeps the feasible ones and takes the nearest: the optimum is always among them.  It is batched over agents.

Priorities when the rows are jointly infeasible: the box is physics and the speed row keeps the aircraft out of
a stall, so both stay hard (a speed row that involves omega, on the air-relative input of
``controller.disturbance_observer``, is kept by the penalty ``SPEED_SLACK_WEIGHT`` instead: the relaxation's
hard set must be a rectangle).  If even the speed row cannot be met inside the box it is tightened to the box
(full acceleration towards the centre speed; counted).  Then only the collision rows are relaxed, with slack
s >= 0 at a heavy quadratic penalty rho_k = ``slack_penalty`` times the row's weight (``QpRows.collision_weight``):

    minimise   |u - u_nom|^2 + sum_k rho_k s_k^2
    subject to E_k u <= c_k + s_k, s >= 0, speed row, box

The exact path (:class:`ExactQp`, the default) solves this relaxation exactly in 2-D as well (:func:`relax_exact`,
a semismooth Newton iteration over the hard rectangle); the reference path (:class:`OsqpQp`) solves it with OSQP
(:class:`SlackSolver`, one solver per row count, set up once and updated), and the tests compare the two.  The
result is finite whatever the input rows (non-finite rows are refused by the caller, see ``controller.agent``).

Both exact steps (the projection and the relaxation) run in numpy batches over the agents, or, for a call with
few agents to solve (``SCALAR_MAX_AGENTS``), one agent at a time in Python floats: numpy's fixed cost per
operation is what a batch of one or two agents spends its time on.  The per-agent code does the batch's
operations in the batch's order (einsum's left-to-right sums, numpy's pairwise row sums, ``argmin``'s first
minimum, ``clip``'s ties), so the two give the same bits; ``tests/test_qp.py`` holds them to it.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from controller.config import check_fields

if TYPE_CHECKING:  # OSQP and scipy are imported where they are used: the exact path needs neither
    import osqp
    from scipy import sparse

#: Relative tolerance of the exact solver's feasibility test.
FEAS_TOL = 1e-9
#: Two lines are treated as parallel when |det| < this times the product of their norms.
PARALLEL_TOL = 1e-12
#: OSQP accuracy for the reference and slack problems.
OSQP_EPS = 1e-9
OSQP_MAX_ITER = 20000
#: Fixed rho-adaptation interval: OSQP's default adapts on measured time, which makes runs irreproducible.
OSQP_RHO_INTERVAL = 25
OSQP_SETTINGS = {
    "eps_abs": OSQP_EPS,
    "eps_rel": OSQP_EPS,
    "max_iter": OSQP_MAX_ITER,
    "adaptive_rho_interval": OSQP_RHO_INTERVAL,
    "polishing": False,
    "verbose": False,
}
#: A collision row counts as active at the solution when E u >= c - this.
ACTIVE_TOL = 1e-6


@dataclass(frozen=True)
class QpParams:
    """Input bounds [m/s^2, rad/s] and the slack penalty (dimensionless weight on squared row violation)."""

    a_max_m_s2: float
    omega_max_rad_s: float
    slack_penalty: float = 1e4

    def __post_init__(self) -> None:
        check_fields(self, ("a_max_m_s2", "omega_max_rad_s", "slack_penalty"))


@dataclass(frozen=True)
class QpRows:
    """The rows of N agents' QPs: collision rows E (N, K, 2), c (N, K) and speed row e_s (N, 2), c_s (N,).

    ``collision_weight`` (N, K), optional: each collision row's slack penalty is ``slack_penalty`` times its
    weight (default 1), so rows with a larger weight are relaxed last when the rows are infeasible."""

    collision_e: np.ndarray
    collision_c: np.ndarray
    speed_e: np.ndarray
    speed_c: np.ndarray
    collision_weight: np.ndarray | None = None
    box_lo: np.ndarray | None = None  #: (N, 2) lower input bounds [a, omega]; None: -[a_max, omega_max]
    box_hi: np.ndarray | None = None  #: (N, 2) upper input bounds; None: [a_max, omega_max]

    def take(self, idx: np.ndarray, speed_c: np.ndarray) -> QpRows:
        """The rows of agents ``idx`` (M,), with speed-row right-hand sides ``speed_c`` (N,) (the tightened
        ones) in place of the rows' own."""
        def part(x: np.ndarray | None) -> np.ndarray | None:
            return None if x is None else x[idx]

        return QpRows(self.collision_e[idx], self.collision_c[idx], self.speed_e[idx], speed_c[idx],
                      part(self.collision_weight), part(self.box_lo), part(self.box_hi))

    def weights(self) -> np.ndarray:
        """Each collision row's weight (N, K) (1 where none is given)."""
        return np.ones(self.collision_c.shape) if self.collision_weight is None else self.collision_weight

    def speed_involves_omega(self) -> np.ndarray:
        """(N,) True where the speed row has an omega term (rows on the air-relative input)."""
        return self.speed_e[:, 1] != 0.0


@dataclass(frozen=True)
class QpSolution:
    """Solved inputs u (N, 2) = [a, omega] and per-agent bookkeeping (each (N,))."""

    u: np.ndarray
    infeasible: np.ndarray  #: collision rows had to be relaxed
    slack_max: np.ndarray  #: largest collision-row relaxation applied (0 when feasible)
    speed_row_tightened: np.ndarray  #: speed row could not be met inside the box
    active_rows: np.ndarray  #: collision rows active at the solution


class QpSolver(Protocol):
    """What the controller needs of a QP solver: N agents' commands from their nominal commands and rows."""

    def solve(self, u_nom: np.ndarray, rows: QpRows) -> QpSolution:
        """u_nom (N, 2) [m/s^2, rad/s] and the rows of the N agents' QPs -> their solution."""
        ...


def input_box(rows: QpRows, params: QpParams) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper input bounds (N, 2) of N agents: the rows' own box, else the symmetric one."""
    n = rows.speed_c.shape[0]
    sym = np.array([params.a_max_m_s2, params.omega_max_rad_s])
    lo = np.broadcast_to(-sym, (n, 2)) if rows.box_lo is None else rows.box_lo
    hi = np.broadcast_to(sym, (n, 2)) if rows.box_hi is None else rows.box_hi
    return lo, hi


def box_rows(n: int, params: QpParams, lo: np.ndarray | None = None,
             hi: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The four box rows as G (N, 4, 2), h (N, 4): symmetric, or from bounds lo, hi (N, 2)."""
    g = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    if lo is None or hi is None:
        h = np.array([params.a_max_m_s2, params.a_max_m_s2, params.omega_max_rad_s, params.omega_max_rad_s])
        return np.broadcast_to(g, (n, 4, 2)), np.broadcast_to(h, (n, 4))
    return np.broadcast_to(g, (n, 4, 2)), np.stack([hi[:, 0], -lo[:, 0], hi[:, 1], -lo[:, 1]], axis=1)


def tighten_speed_row(rows: QpRows, params: QpParams) -> tuple[np.ndarray, np.ndarray]:
    """Speed-row right-hand sides made feasible inside the box (N,), and where that changed them (N,)."""
    lo, hi = input_box(rows, params)
    es = rows.speed_e[:, 0]
    reach = np.where(es > 0, es * lo[:, 0], es * hi[:, 0])  # smallest e_s u over the box
    if np.any(rows.speed_involves_omega()):
        ew = rows.speed_e[:, 1]
        reach = reach + np.where(ew > 0, ew * lo[:, 1], ew * hi[:, 1])
    tightened = rows.speed_c < reach
    return np.where(tightened, reach, rows.speed_c), tightened


def speed_lhs(rows: QpRows, u: np.ndarray) -> np.ndarray:
    """e_s u (N,) of the speed rows at inputs (N, 2); the omega term only where a row has one."""
    lhs = rows.speed_e[:, 0] * u[:, 0]
    if np.any(rows.speed_involves_omega()):
        lhs = lhs + rows.speed_e[:, 1] * u[:, 1]
    return lhs


def soft_speed_rows(rows: QpRows) -> QpRows:
    """For the relaxation, whose hard set must be a rectangle: a speed row that involves omega becomes one more
    collision row with weight ``SPEED_SLACK_WEIGHT``, and its hard row an empty one (K + 1 collision rows)."""
    soft = rows.speed_involves_omega()
    e = np.concatenate([rows.collision_e, np.where(soft[:, None], rows.speed_e, 0.0)[:, None, :]], axis=1)
    c = np.concatenate([rows.collision_c, np.where(soft, rows.speed_c, 0.0)[:, None]], axis=1)
    weight = rows.weights()
    w = np.concatenate([weight, np.full((weight.shape[0], 1), SPEED_SLACK_WEIGHT)], axis=1)
    return dataclasses.replace(rows, collision_e=e, collision_c=c, speed_e=np.where(soft[:, None], 0.0, rows.speed_e),
                               speed_c=np.where(soft, 0.0, rows.speed_c), collision_weight=w)


@functools.lru_cache(maxsize=64)
def _pairs(m: int) -> tuple[np.ndarray, np.ndarray]:
    return np.triu_indices(m, 1)


def project_polygon(u_nom: np.ndarray, g: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact projection of u_nom (N, 2) onto {u : g u <= h} with g (N, M, 2), h (N, M).

    Returns u (N, 2) and a feasibility flag (N,); where the polygon is empty u is NaN.  Agents whose u_nom is
    already feasible are answered without enumeration; rows that hold no constraint are packed out first.
    """
    tol = FEAS_TOL * (1.0 + np.abs(h))
    nom_ok = np.all(g[..., 0] * u_nom[:, 0:1] + g[..., 1] * u_nom[:, 1:2] <= h + tol, axis=1)
    if np.all(nom_ok):
        return u_nom.copy(), nom_ok
    u = u_nom.copy()
    ok = nom_ok.copy()
    idx = np.flatnonzero(~nom_ok)
    u[idx], ok[idx] = _enumerate(u_nom[idx], g[idx], h[idx])
    return u, ok


def _enumerate(u_nom: np.ndarray, g: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Active-set enumeration for agents whose u_nom is infeasible; shapes as in project_polygon.

    Only active sets that contain a row violated by u_nom can be optimal (KKT: u_nom - u* is a non-negative
    combination of the active rows' normals, so some active row k has g_k u_nom > h_k).  Phase 1 tries the
    projection onto each violated row's line: a feasible one is the optimum, since the polygon lies inside that
    row's half-plane.  Phase 2, for the agents left, tries every vertex of a violated row with any other row.
    :func:`_enumerate_one` is the same for one agent in Python floats.
    """
    tol = FEAS_TOL * (1.0 + np.abs(h))
    viol = g[..., 0] * u_nom[:, 0:1] + g[..., 1] * u_nom[:, 1:2] > h + tol
    # rows that hold no constraint can never be violated: order violated rows first, then live, then dead
    live = (g[..., 0] != 0.0) | (g[..., 1] != 0.0)
    rank = np.where(viol, 0, np.where(live, 1, 2))
    order = np.argsort(rank, axis=1, kind="stable")[:, : int(live.sum(axis=1).max())]
    g = np.take_along_axis(g, order[..., None], axis=1)
    h = np.take_along_axis(h, order, axis=1)
    tol = np.take_along_axis(tol, order, axis=1)
    n_viol = int(viol.sum(axis=1).max())
    m = h.shape[1]
    g0, g1 = g[..., 0], g[..., 1]
    un0, un1 = u_nom[:, 0:1], u_nom[:, 1:2]
    norm2 = g0 * g0 + g1 * g1
    row_viol = np.take_along_axis(viol, order, axis=1)

    def pick(c0: np.ndarray, c1: np.ndarray, cand_ok: np.ndarray, sel: slice | np.ndarray) -> tuple[np.ndarray, ...]:
        """Nearest feasible candidate (c0, c1 of shape (n, C)) of the agents ``sel``, and whether one exists."""
        lhs = c0[:, :, None] * g0[sel][:, None, :] + c1[:, :, None] * g1[sel][:, None, :]
        feasible = cand_ok & np.all(lhs <= (h[sel] + tol[sel])[:, None, :], axis=2)
        dist = np.where(feasible, (c0 - un0[sel]) ** 2 + (c1 - un1[sel]) ** 2, np.inf)
        best = np.argmin(dist, axis=1)
        idx = np.arange(c0.shape[0])
        return np.stack([c0[idx, best], c1[idx, best]], axis=1), np.isfinite(dist[idx, best])

    # phase 1: projections onto the violated rows' lines
    gv0, gv1, hv = g0[:, :n_viol], g1[:, :n_viol], h[:, :n_viol]
    with np.errstate(divide="ignore", invalid="ignore"):  # a violated zero row: no candidate (pick drops NaN)
        t = (gv0 * un0 + gv1 * un1 - hv) / np.where(row_viol[:, :n_viol], norm2[:, :n_viol], 1.0)
        u, ok = pick(un0 - t * gv0, un1 - t * gv1, row_viol[:, :n_viol], slice(None))
    left = np.flatnonzero(~ok)
    if left.size == 0 or m < 2:
        u[~ok] = np.nan
        return u, ok
    # phase 2: vertices of a violated row k with any later row l
    iu, ju = _pairs(m)
    keep = iu < n_viol
    iu, ju = iu[keep], ju[keep]
    a0, a1, b0, b1 = g0[left][:, iu], g1[left][:, iu], g0[left][:, ju], g1[left][:, ju]
    ha, hb = h[left][:, iu], h[left][:, ju]
    det = a0 * b1 - a1 * b0
    nl = norm2[left]
    vert_ok = row_viol[left][:, iu] & (np.abs(det) > PARALLEL_TOL * np.sqrt(nl[:, iu] * nl[:, ju]))
    safe_det = np.where(vert_ok, det, 1.0)
    u_v, ok_v = pick((ha * b1 - hb * a1) / safe_det, (a0 * hb - b0 * ha) / safe_det, vert_ok, left)
    u[left], ok[left] = u_v, ok_v
    u[~ok] = np.nan
    return u, ok


def _meets(c0: float, c1: float, tests: list[tuple[float, float, float]]) -> bool:
    """Whether the point (c0, c1) meets every row (g0, g1, bound) of ``tests``: g0 c0 + g1 c1 <= bound (a NaN
    point meets none)."""
    return all(c0 * x + c1 * y <= bound for x, y, bound in tests)


def _enumerate_one(un0: float, un1: float, g: list[list[float]], h: list[float]) -> tuple[float, float, bool]:
    """:func:`_enumerate` of one agent in Python floats: u_nom (un0, un1), rows g (M, 2), h (M,); returns u (NaN
    where the polygon is empty) and whether it is not.

    The candidates, their feasibility tests and distances are those of the batch, operation for operation and
    in the same order; the nearest feasible one is the first of least distance, as ``np.argmin`` takes it.  A
    candidate is tested only if it is nearer than the best so far, which changes no answer.  Rows with g = 0
    that u_nom meets are left out: such a row passes every finite candidate, and a candidate that is not finite
    fails a box row in the batch as well.
    """
    viol: list[tuple[float, float, float, float, float]] = []
    rest: list[tuple[float, float, float, float, float]] = []
    for (g0, g1), hk in zip(g, h, strict=True):
        bound = hk + FEAS_TOL * (1.0 + abs(hk))
        row = (g0, g1, hk, bound, g0 * g0 + g1 * g1)
        if g0 * un0 + g1 * un1 > bound:
            viol.append(row)
        elif g0 != 0.0 or g1 != 0.0:
            rest.append(row)
    rows = viol + rest
    tests = [(g0, g1, bound) for g0, g1, _, bound, _ in rows]
    # phase 1: projections onto the violated rows' lines
    best, u0, u1 = np.inf, np.nan, np.nan
    for g0, g1, hk, _, norm2 in viol:
        if norm2 == 0.0:  # a violated zero row: the batch's candidate is NaN, and no point meets the row
            continue
        t = (g0 * un0 + g1 * un1 - hk) / norm2
        c0, c1 = un0 - t * g0, un1 - t * g1
        dist = (c0 - un0) * (c0 - un0) + (c1 - un1) * (c1 - un1)
        if dist < best and _meets(c0, c1, tests):
            best, u0, u1 = dist, c0, c1
    if best < np.inf:
        return u0, u1, True
    # phase 2: vertices of a violated row with any later row
    for i, (a0, a1, ha, _, na) in enumerate(viol):
        for b0, b1, hb, _, nb in rows[i + 1:]:
            det = a0 * b1 - a1 * b0
            if not abs(det) > PARALLEL_TOL * math.sqrt(na * nb):
                continue
            c0, c1 = (ha * b1 - hb * a1) / det, (a0 * hb - b0 * ha) / det
            dist = (c0 - un0) * (c0 - un0) + (c1 - un1) * (c1 - un1)
            if dist < best and _meets(c0, c1, tests):
                best, u0, u1 = dist, c0, c1
    if best < np.inf:
        return u0, u1, True
    return np.nan, np.nan, False


#: Iteration cap of the exact slack solver's Newton loop (it normally stops after 2-5 rounds).
SLACK_MAX_ROUNDS = 100
#: Step halvings of its line search, and the step below which an agent's iterate has converged.
SLACK_MAX_HALVINGS = 40
SLACK_STEP_TOL = 1e-12
#: Up to this many agents to enumerate or relax, the exact path solves each in Python floats (the same bits),
#: more as one numpy batch: numpy's fixed cost per operation (a few us) is paid once for a batch, but a batch of
#: few agents is all fixed cost.
SCALAR_MAX_AGENTS = 8
#: Slack weight, relative to a UAV-pair row, of a speed row that involves omega (rows on the air-relative
#: input): the relaxation keeps a rectangle as its hard set, so such a row is kept by this penalty instead.
SPEED_SLACK_WEIGHT = 1e4
#: Round-off the box QP allows a candidate outside its rectangle [m/s^2, rad/s].
BOX_TOL = 1e-12


def relax_exact(u_nom: np.ndarray, rows: QpRows, params: QpParams,
                scalar_max_agents: int = SCALAR_MAX_AGENTS) -> tuple[np.ndarray, np.ndarray]:
    """The penalised-slack problem of N agents, solved exactly in 2-D: the rows ``rows`` (their speed rows
    involve a only, with right-hand sides already tightened into the box; the rows' box, or the symmetric one).

    With s_k = max(0, E_k u - c_k) eliminated it reads min |u - u_nom|^2 + rho sum_k w_k max(0, E_k u - c_k)^2
    over the hard set, which is a rectangle: the box, with the a-interval narrowed by the speed row (which
    involves a only).  For a guessed set A of violated rows the objective is the quadratic u'Qu - 2 b'u with
    Q = I + sum_A rho w_k E_k E_k', b = u_nom + sum_A rho w_k c_k E_k, minimised exactly over the rectangle
    (interior, or the best point of its four edges).  That minimiser gives a descent direction (at the current
    point the quadratic and the true objective share their gradient); a backtracking line search on the true
    objective takes the step, A is updated to the rows violated at the new point, and the loop stops when the
    point no longer moves (semismooth Newton with a line search; the objective is convex, so the fixed point is
    the minimum).  Every iterate is inside the rectangle and finite.

    Up to ``scalar_max_agents`` agents are solved one by one in Python floats (:func:`_relax_one`), more as one
    numpy batch (:func:`relax_batched`): the same iteration, operation for operation, so both give the same
    bits; the batch pays numpy's fixed cost per operation once for all its agents, the scalar loop not at all.

    Shapes: u_nom (N, 2), rows of N agents with K collision rows.  Returns u (N, 2) and the largest
    collision-row violation at u (N,).
    """
    n = u_nom.shape[0]
    if n > scalar_max_agents:
        return relax_batched(u_nom, rows, params)
    speed_e, speed_c = rows.speed_e, rows.speed_c
    sym_a, sym_w = params.a_max_m_s2, params.omega_max_rad_s
    if rows.box_lo is None:
        bounds = [(-sym_a, sym_a, -sym_w, sym_w)] * n
    else:
        bounds = [(lo[0], hi[0], lo[1], hi[1])
                  for lo, hi in zip(rows.box_lo.tolist(), rows.box_hi.tolist(), strict=True)]
    e0s, e1s = rows.collision_e[..., 0].tolist(), rows.collision_e[..., 1].tolist()
    cs, rhos = rows.collision_c.tolist(), (params.slack_penalty * rows.weights()).tolist()
    u = np.empty((n, 2))
    slack = np.empty(n)
    for i, ((un0, un1), es, sc, (a_lo, a_hi, w_lo, w_hi)) in enumerate(
        zip(u_nom.tolist(), speed_e[:, 0].tolist(), speed_c.tolist(), bounds, strict=True)
    ):
        # the a-interval narrowed by the speed row, as relax_batched does it (numpy's min / max on ties)
        bound = sc / es if es != 0 else 0.0
        if es > 0:
            a_hi = a_hi if a_hi < bound else bound
        if es < 0:
            a_lo = a_lo if a_lo > bound else bound
        a_lo = a_lo if a_lo < a_hi else a_hi
        e0, e1 = e0s[i], e1s[i]
        live = [x != 0.0 or y != 0.0 for x, y in zip(e0, e1, strict=True)]
        u[i, 0], u[i, 1], slack[i] = _relax_one(un0, un1, e0, e1, cs[i], live, rhos[i], (a_lo, a_hi, w_lo, w_hi))
    return u, slack


def _clip(x: float, lo: float, hi: float) -> float:
    """``np.clip`` of one float, ties and signed zeros included."""
    x = x if x > lo else lo
    return x if x < hi else hi


def _sum(x: list[float]) -> float:
    """numpy's sum of a contiguous float64 row, in its order: sequential below 8 terms, else 8 partial sums
    (pairwise halves above ``_PAIRWISE_BLOCK`` terms)."""
    n = len(x)
    if n < _PAIRWISE_MIN:
        res = 0.0
        for v in x:
            res += v
        return res
    if n > _PAIRWISE_BLOCK:
        half = n // 2
        half -= half % _PAIRWISE_MIN
        return _sum(x[:half]) + _sum(x[half:])
    r = x[:_PAIRWISE_MIN]
    i = _PAIRWISE_MIN
    while i < n - n % _PAIRWISE_MIN:
        for j in range(_PAIRWISE_MIN):
            r[j] += x[i + j]
        i += _PAIRWISE_MIN
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    for v in x[i:]:
        res += v
    return res


#: numpy's pairwise summation: 8 partial sums from this many terms on, halves above ``_PAIRWISE_BLOCK``.
_PAIRWISE_MIN = 8
_PAIRWISE_BLOCK = 128


def _relax_one(un0: float, un1: float, e0: list[float], e1: list[float], c: list[float], live: list[bool],
               rho: list[float], rect: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """One agent of :func:`relax_exact` in Python floats: u_nom (un0, un1), rows E (e0, e1), c, which rows hold a
    constraint, penalties rho = slack_penalty w (K each), the rectangle (a_lo, a_hi, w_lo, w_hi) [m/s^2, rad/s].

    Every operation is that of :func:`relax_batched` on one agent, in the same order (numpy's einsum sums its
    products left to right from zero, its row sums as :func:`_sum`), so the result is the same to the bit.
    Returns a [m/s^2], omega [rad/s] and the largest collision-row violation.
    """
    a_lo, a_hi, w_lo, w_hi = rect
    rows = [(x, y, ck, rk) for x, y, ck, rk, lv in zip(e0, e1, c, rho, live, strict=True) if lv]
    dead = len(c) - len(rows)

    def objective(x0: float, x1: float) -> tuple[float, list[float]]:
        dots = [x * x0 + y * x1 for x, y, _, _ in rows]
        pen = []
        for (_, _, ck, rk), dk in zip(rows, dots, strict=True):
            v = dk - ck
            v = v if v > 0.0 else 0.0
            pen.append(rk * v * v)
        d0, d1 = x0 - un0, x1 - un1
        if dead and len(c) >= _PAIRWISE_MIN:  # the dead rows' zeros sit where numpy's partial sums put them
            full = iter(pen)
            pen = [next(full) if lv else 0.0 for lv in live]
        return (d0 * d0 + d1 * d1) + _sum(pen), dots

    u0, u1 = _clip(un0, a_lo, a_hi), _clip(un1, w_lo, w_hi)
    f, dots = objective(u0, u1)
    for _ in range(SLACK_MAX_ROUNDS):
        s00 = s01 = s10 = s11 = t0 = t1 = 0.0
        for (x, y, ck, rk), dk in zip(rows, dots, strict=True):
            if dk > ck:
                wx, wy, wc = rk * x, rk * y, rk * ck
                s00 += wx * x
                s01 += wx * y
                s10 += wy * x
                s11 += wy * y
                t0 += wc * x
                t1 += wc * y
        q00, q01, q10, q11 = 1.0 + s00, 0.0 + s01, 0.0 + s10, 1.0 + s11
        b0, b1 = un0 + t0, un1 + t1
        c0, c1 = _box_qp_one(q00, q01, q10, q11, b0, b1, a_lo, a_hi, w_lo, w_hi)
        st0, st1 = c0 - u0, c1 - u1
        tr0, tr1 = u0 + st0, u1 + st1
        f_trial, dots_trial = objective(tr0, tr1)
        t = 1.0
        for _ in range(SLACK_MAX_HALVINGS):
            if not f_trial > f:
                break
            t *= 0.5
            tr0, tr1 = u0 + t * st0, u1 + t * st1
            f_trial, dots_trial = objective(tr0, tr1)
        moved = abs(tr0 - u0)
        m1 = abs(tr1 - u1)
        moved = moved if moved > m1 else m1
        if f_trial <= f:
            u0, u1, f, dots = tr0, tr1, f_trial, dots_trial
        if moved <= SLACK_STEP_TOL:
            break
    u0, u1 = _clip(u0, a_lo, a_hi), _clip(u1, w_lo, w_hi)
    worst = 0.0
    for x, y, ck, _ in rows:
        v = (x * u0 + y * u1) - ck
        worst = v if v > worst else worst
    return u0, u1, worst


def _box_qp_one(q00: float, q01: float, q10: float, q11: float, b0: float, b1: float, a_lo: float, a_hi: float,
                w_lo: float, w_hi: float) -> tuple[float, float]:
    """:func:`_box_qp` of one agent in Python floats, the same operations in the same order."""
    det = q00 * q11 - q01 * q10
    # an edge's candidate lies on the rectangle by construction; only the free minimiser can be outside (and
    # where det rounds to 0 the batch's is inf or NaN, so outside too)
    best, best0, best1 = np.inf, np.nan, np.nan
    if det != 0.0:
        f0, f1 = (q11 * b0 - q01 * b1) / det, (q00 * b1 - q10 * b0) / det
        if a_lo - BOX_TOL <= f0 <= a_hi + BOX_TOL and w_lo - BOX_TOL <= f1 <= w_hi + BOX_TOL:
            best, best0, best1 = (((f0 * q00) * f0 + (f0 * q01) * f1) + (f1 * q10) * f0 + (f1 * q11) * f1
                                  - 2.0 * (f0 * b0 + f1 * b1)), f0, f1
    for c0, c1 in (
        (a_lo, _clip((b1 - q10 * a_lo) / q11, w_lo, w_hi)),
        (a_hi, _clip((b1 - q10 * a_hi) / q11, w_lo, w_hi)),
        (_clip((b0 - q01 * w_lo) / q00, a_lo, a_hi), w_lo),
        (_clip((b0 - q01 * w_hi) / q00, a_lo, a_hi), w_hi),
    ):
        value = (((c0 * q00) * c0 + (c0 * q01) * c1) + (c1 * q10) * c0 + (c1 * q11) * c1) - 2.0 * (c0 * b0 + c1 * b1)
        if value < best:
            best, best0, best1 = value, c0, c1
    return best0, best1


def relax_batched(u_nom: np.ndarray, rows: QpRows, params: QpParams) -> tuple[np.ndarray, np.ndarray]:
    """:func:`relax_exact` of N agents as one numpy batch (the iteration described there); arguments and
    returns as there."""
    n = u_nom.shape[0]
    coll_e, coll_c, speed_c = rows.collision_e, rows.collision_c, rows.speed_c
    if rows.box_lo is None:
        a_lo, a_hi = np.full(n, -params.a_max_m_s2), np.full(n, params.a_max_m_s2)
        w_lo, w_hi = np.full(n, -params.omega_max_rad_s), np.full(n, params.omega_max_rad_s)
    else:
        lo, hi = rows.box_lo, rows.box_hi
        a_lo, a_hi, w_lo, w_hi = lo[:, 0].copy(), hi[:, 0].copy(), lo[:, 1], hi[:, 1]
    es = rows.speed_e[:, 0]
    bound = np.divide(speed_c, es, out=np.zeros(n), where=es != 0)
    a_hi = np.where(es > 0, np.minimum(a_hi, bound), a_hi)
    a_lo = np.where(es < 0, np.maximum(a_lo, bound), a_lo)
    a_lo = np.minimum(a_lo, a_hi)  # the tightened speed row always leaves at least one a
    lo = np.stack([a_lo, w_lo], axis=1)
    hi = np.stack([a_hi, w_hi], axis=1)
    rho = params.slack_penalty * rows.weights()
    live = np.any(coll_e != 0.0, axis=2)

    def objective(u: np.ndarray, idx: np.ndarray | slice = slice(None)) -> np.ndarray:
        viol = np.maximum(np.einsum("nkd,nd->nk", coll_e[idx], u) - coll_c[idx], 0.0) * live[idx]
        return np.sum((u - u_nom[idx]) ** 2, axis=1) + np.sum(rho[idx] * viol * viol, axis=1)

    u = np.clip(u_nom, lo, hi)
    f = objective(u)
    done = np.zeros(n, dtype=bool)
    for _ in range(SLACK_MAX_ROUNDS):
        active = (np.einsum("nkd,nd->nk", coll_e, u) > coll_c) & live
        wa = rho * active
        q = np.eye(2)[None] + np.einsum("nk,nki,nkj->nij", wa, coll_e, coll_e)
        b = u_nom + np.einsum("nk,nk,nki->ni", wa, coll_c, coll_e)
        step = _box_qp(q, b, lo, hi) - u
        # backtracking on the true objective: the step is a descent direction (same gradient at u)
        t = np.ones(n)
        trial = u + step
        f_trial = objective(trial)
        for _ in range(SLACK_MAX_HALVINGS):
            worse = (f_trial > f) & ~done
            if not worse.any():
                break
            t[worse] *= 0.5
            trial[worse] = u[worse] + t[worse, None] * step[worse]
            f_trial[worse] = objective(trial[worse], np.flatnonzero(worse))
        accept = (f_trial <= f) & ~done
        moved = np.max(np.abs(trial - u), axis=1)
        u[accept], f[accept] = trial[accept], f_trial[accept]
        done |= moved <= SLACK_STEP_TOL
        if done.all():
            break
    u = np.clip(u, lo, hi)  # the rectangle test of _box_qp allows round-off; the box itself is exact
    return u, max_violation(coll_e, coll_c, u)


def max_violation(coll_e: np.ndarray, coll_c: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The largest violation max(0, E_k u - c_k) over the live collision rows (N, K, 2), (N, K) at u (N, 2): (N,)."""
    live = np.any(coll_e != 0.0, axis=2)
    viol = np.maximum(np.einsum("nkd,nd->nk", coll_e, u) - coll_c, 0.0) * live
    return viol.max(axis=1, initial=0.0)


def _box_qp(q: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """argmin u'Qu - 2 b'u over the rectangle lo <= u <= hi, exactly (Q (N, 2, 2) positive definite)."""
    det = q[:, 0, 0] * q[:, 1, 1] - q[:, 0, 1] * q[:, 1, 0]
    free = np.stack([q[:, 1, 1] * b[:, 0] - q[:, 0, 1] * b[:, 1], q[:, 0, 0] * b[:, 1] - q[:, 1, 0] * b[:, 0]],
                    axis=1) / det[:, None]
    cands = [free]
    for axis in (0, 1):
        other = 1 - axis
        for edge in (lo, hi):
            c = np.empty_like(b)
            c[:, axis] = edge[:, axis]
            # minimise over the other coordinate with this one fixed, then clip to the edge
            c[:, other] = np.clip((b[:, other] - q[:, other, axis] * edge[:, axis]) / q[:, other, other],
                                  lo[:, other], hi[:, other])
            cands.append(c)
    cand = np.stack(cands, axis=1)  # (N, 5, 2)
    inside = np.all((cand >= lo[:, None] - BOX_TOL) & (cand <= hi[:, None] + BOX_TOL), axis=2)
    value = np.einsum("nci,nij,ncj->nc", cand, q, cand) - 2.0 * np.einsum("nci,ni->nc", cand, b)
    value = np.where(inside, value, np.inf)
    return cand[np.arange(cand.shape[0]), np.argmin(value, axis=1)]


class SlackSolver:
    """Penalised-slack QP of one agent, solved with OSQP; one solver per collision-row count, set up once."""

    def __init__(self, params: QpParams) -> None:
        self._params = params
        self._solvers: dict[int, osqp.OSQP] = {}

    @property
    def params(self) -> QpParams:
        return self._params

    def solve(
        self,
        u_nom: np.ndarray,
        coll_e: np.ndarray,
        coll_c: np.ndarray,
        speed_e: np.ndarray,
        speed_c: float,
        weight: np.ndarray | None = None,
        lo: np.ndarray | None = None,
        hi: np.ndarray | None = None,
    ) -> tuple[np.ndarray, float]:
        """One agent: u_nom (2,), coll_e (K, 2), coll_c (K,), speed row, per-row penalty weights (K,), input
        bounds lo, hi (2,) (None: the symmetric box); returns u (2,) and the largest relaxation of a collision
        row."""
        k = coll_c.shape[0]
        sym = np.array([self._params.a_max_m_s2, self._params.omega_max_rad_s])
        lo = -sym if lo is None else np.asarray(lo, dtype=float)
        hi = sym if hi is None else np.asarray(hi, dtype=float)
        solver = self._solvers.get(k)
        a_data = _slack_matrix_data(coll_e, speed_e)
        q = np.concatenate([-2.0 * u_nom, np.zeros(k)])
        lower, upper = self._bounds(coll_c, speed_c, lo, hi)
        w = np.ones(k) if weight is None else np.asarray(weight, dtype=float)
        p_diag = np.concatenate([[2.0, 2.0], 2.0 * self._params.slack_penalty * w])
        if solver is None:
            import osqp
            from scipy import sparse

            solver = osqp.OSQP()
            p_mat = sparse.diags(p_diag).tocsc()
            solver.setup(
                P=p_mat,
                q=q,
                A=_slack_matrix(k, a_data),
                l=lower,
                u=upper,
                **OSQP_SETTINGS,
            )
            self._solvers[k] = solver
        else:
            solver.update(q=q, l=lower, u=upper, Ax=a_data, Px=p_diag)
        res = solver.solve(raise_error=False)
        x = np.asarray(res.x, dtype=float)
        if x.shape != (2 + k,) or not np.all(np.isfinite(x[:2])):
            # OSQP gave up: the hard rows alone are always feasible (speed row tightened to the box), so
            # fall back to the exact projection onto them, which ignores the collision rows.
            g_hard, h_hard = self._hard_rows(speed_e, speed_c, lo, hi)
            u, _ = project_polygon(u_nom[None, :], g_hard[None], h_hard[None])
            slack = np.maximum(coll_e @ u[0] - coll_c, 0.0)
            return u[0], float(slack.max(initial=0.0))
        u = np.clip(x[:2], lo, hi)
        slack = np.maximum(coll_e @ u - coll_c, 0.0)
        return u, float(slack.max(initial=0.0))

    def _bounds(self, coll_c: np.ndarray, speed_c: float, lo: np.ndarray,
                hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = coll_c.shape[0]
        lower = np.concatenate([np.full(k, -np.inf), np.zeros(k), [-np.inf, lo[0], lo[1]]])
        upper = np.concatenate([coll_c, np.full(k, np.inf), [speed_c, hi[0], hi[1]]])
        return lower, upper

    def _hard_rows(self, speed_e: np.ndarray, speed_c: float, lo: np.ndarray,
                   hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        g_box, h_box = box_rows(1, self._params, lo[None], hi[None])
        return np.vstack([speed_e[None, :], g_box[0]]), np.concatenate([[speed_c], h_box[0]])


def _slack_matrix(k: int, data: np.ndarray) -> sparse.csc_matrix:
    """Constraint matrix of the slack QP.

    Variables [a, omega, s_1..s_K]; rows [collision (K); s >= 0 (K); speed; box a; box omega].

    Built by hand in CSC form so that no structural zero is dropped and ``Ax`` updates keep their order.
    """
    rows_a = [*range(k), 2 * k, 2 * k + 1]
    rows_w = [*range(k), 2 * k, 2 * k + 2]
    indices = [rows_a, rows_w] + [[r, k + r] for r in range(k)]
    indptr = np.cumsum([0] + [len(col) for col in indices])
    from scipy import sparse

    return sparse.csc_matrix((data, np.concatenate(indices).astype(int), indptr), shape=(2 * k + 3, 2 + k))


def _slack_matrix_data(coll_e: np.ndarray, speed_e: np.ndarray) -> np.ndarray:
    k = coll_e.shape[0]
    col_a = np.concatenate([coll_e[:, 0], [speed_e[0], 1.0]])
    col_w = np.concatenate([coll_e[:, 1], [speed_e[1], 1.0]])
    slack_cols = np.tile([-1.0, 1.0], k)
    return np.concatenate([col_a, col_w, slack_cols])


class ExactQp:
    """The exact batched solver with the exact penalised-slack fallback (``relax_exact``).

    ``scalar_max_agents``: up to this many agents of a call are solved one by one in Python floats, more as
    numpy batches (0: always batched; the same bits either way)."""

    def __init__(self, params: QpParams, scalar_max_agents: int = SCALAR_MAX_AGENTS) -> None:
        self.params = params
        self.scalar_max_agents = scalar_max_agents

    def solve(self, u_nom: np.ndarray, rows: QpRows) -> QpSolution:
        """Solve N agents' QPs; u_nom (N, 2)."""
        p = self.params
        speed_c, tightened = tighten_speed_row(rows, p)
        e, c = rows.collision_e, rows.collision_c
        lo, hi = input_box(rows, p)
        # agents whose nominal command already satisfies every row keep it (the common case)
        lhs = e[..., 0] * u_nom[:, 0:1] + e[..., 1] * u_nom[:, 1:2]
        keep = (
            np.all(lhs <= c + FEAS_TOL * (1.0 + np.abs(c)), axis=1)
            & (speed_lhs(rows, u_nom) <= speed_c + FEAS_TOL * (1.0 + np.abs(speed_c)))
            & np.all((u_nom >= lo) & (u_nom <= hi), axis=1)
        )
        u = u_nom.copy()
        ok = keep.copy()
        idx = np.flatnonzero(~keep)
        if idx.size:
            u[idx], ok[idx] = self._project(u_nom, rows, speed_c, lo, hi, idx)
        return _finish(self._relax, u_nom, rows, speed_c, tightened, u, ok, lhs, idx)

    def _project(self, u_nom: np.ndarray, rows: QpRows, speed_c: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                 idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The exact projection of the agents ``idx`` onto their rows, speed row (rhs ``speed_c``) and box lo, hi:
        u (M, 2) (NaN where the rows are infeasible) and whether they are feasible (M,)."""
        e, c = rows.collision_e, rows.collision_c
        if idx.size > self.scalar_max_agents:
            g_box, h_box = box_rows(idx.size, self.params, lo[idx], hi[idx])
            g = np.concatenate([e[idx], rows.speed_e[idx, None, :], g_box], axis=1)
            h = np.concatenate([c[idx], speed_c[idx, None], h_box], axis=1)
            return _enumerate(u_nom[idx], g, h)
        u = np.empty((idx.size, 2))
        ok = np.empty(idx.size, dtype=bool)
        for m, (un, ei, ci, si, sci, (lo0, lo1), (hi0, hi1)) in enumerate(zip(
            u_nom[idx].tolist(), e[idx].tolist(), c[idx].tolist(), rows.speed_e[idx].tolist(), speed_c[idx].tolist(),
            lo[idx].tolist(), hi[idx].tolist(), strict=True,
        )):
            # the rows in the batch's order: collision, speed, then box_rows' four
            g = [*ei, si, [1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]
            h = [*ci, sci, hi0, -lo0, hi1, -lo1]
            u[m, 0], u[m, 1], ok[m] = _enumerate_one(un[0], un[1], g, h)
        return u, ok

    def _relax(self, u_nom: np.ndarray, rows: QpRows, speed_c: np.ndarray,
               bad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The exact penalised-slack QP of the agents ``bad``."""
        sub = rows.take(bad, speed_c)
        if not np.any(sub.speed_involves_omega()):
            return relax_exact(u_nom[bad], sub, self.params, self.scalar_max_agents)
        u, _ = relax_exact(u_nom[bad], soft_speed_rows(sub), self.params, self.scalar_max_agents)
        return u, max_violation(sub.collision_e, sub.collision_c, u)  # of the collision rows only


class OsqpQp:
    """Reference path: one OSQP solver per agent, set up on the first call and updated afterwards."""

    def __init__(self, params: QpParams) -> None:
        self.params = params
        self._slack = SlackSolver(params)
        self._solvers: list[osqp.OSQP] = []
        self._k = -1

    def solve(self, u_nom: np.ndarray, rows: QpRows) -> QpSolution:
        """Solve N agents' QPs one by one; u_nom (N, 2)."""
        n, k = rows.collision_c.shape
        speed_c, tightened = tighten_speed_row(rows, self.params)
        if k != self._k or len(self._solvers) != n:
            self._solvers = [self._setup(k) for _ in range(n)]
            self._k = k
        import osqp

        u = np.full((n, 2), np.nan)
        ok = np.zeros(n, dtype=bool)
        lo, hi = input_box(rows, self.params)
        for i, solver in enumerate(self._solvers):
            col_a = np.concatenate([rows.collision_e[i, :, 0], [rows.speed_e[i, 0], 1.0]])
            col_w = np.concatenate([rows.collision_e[i, :, 1], [rows.speed_e[i, 1], 1.0]])
            lower = np.concatenate([np.full(k + 1, -np.inf), lo[i]])
            upper = np.concatenate([rows.collision_c[i], [speed_c[i]], hi[i]])
            solver.update(q=-2.0 * u_nom[i], l=lower, u=upper, Ax=np.concatenate([col_a, col_w]))
            res = solver.solve(raise_error=False)
            if res.info.status_val in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE):
                u[i] = res.x
                ok[i] = True
        return _finish(self._relax, u_nom, rows, speed_c, tightened, u, ok)

    def _relax(self, u_nom: np.ndarray, rows: QpRows, speed_c: np.ndarray,
               bad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The penalised-slack QP of the agents ``bad``, one OSQP problem each."""
        weight = rows.collision_weight
        lo, hi = (None, None) if rows.box_lo is None else input_box(rows, self.params)
        u, slack = np.empty((bad.size, 2)), np.empty(bad.size)
        for m, i in enumerate(bad):
            u[m], slack[m] = self._slack.solve(
                u_nom[i], rows.collision_e[i], rows.collision_c[i], rows.speed_e[i], float(speed_c[i]),
                None if weight is None else weight[i], None if lo is None else lo[i], None if hi is None else hi[i],
            )
        return u, slack

    def _setup(self, k: int) -> osqp.OSQP:
        import osqp
        from scipy import sparse

        rows_a = [*range(k + 1), k + 1]
        rows_w = [*range(k + 1), k + 2]
        indptr = np.array([0, k + 2, 2 * k + 4])
        data = np.ones(2 * k + 4)
        a_mat = sparse.csc_matrix((data, np.array(rows_a + rows_w), indptr), shape=(k + 3, 2))
        solver = osqp.OSQP()
        p = self.params
        solver.setup(
            P=sparse.diags([2.0, 2.0]).tocsc(),
            q=np.zeros(2),
            A=a_mat,
            l=np.concatenate([np.full(k + 1, -np.inf), [-p.a_max_m_s2, -p.omega_max_rad_s]]),
            u=np.concatenate([np.full(k + 1, np.inf), [p.a_max_m_s2, p.omega_max_rad_s]]),
            **OSQP_SETTINGS,
        )
        return solver


#: How a solver relaxes the agents ``bad`` (M,) whose rows are infeasible: their commands (M, 2) and largest
#: slacks (M,), from (u_nom, rows, tightened speed rhs, bad).
Relax = Callable[[np.ndarray, QpRows, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def _finish(
    relax: Relax,
    u_nom: np.ndarray,
    rows: QpRows,
    speed_c: np.ndarray,
    tightened: np.ndarray,
    u: np.ndarray,
    ok: np.ndarray,
    lhs: np.ndarray | None = None,
    changed: np.ndarray | None = None,
) -> QpSolution:
    """Relax the agents whose rows were infeasible (with the solver's ``relax``) and count the collision rows
    active at u.

    ``lhs`` (N, K) may hold E u for the agents not in ``changed`` (their u is u_nom); an empty row slot has
    c = INACTIVE_RHS and is never counted."""
    slack_max = np.zeros(u.shape[0])
    bad = np.flatnonzero(~ok)
    if bad.size:
        u[bad], slack_max[bad] = relax(u_nom, rows, speed_c, bad)
    e = rows.collision_e
    if lhs is None or changed is None:
        lhs = e[..., 0] * u[:, 0:1] + e[..., 1] * u[:, 1:2]
    elif changed.size:
        lhs = lhs.copy()
        lhs[changed] = e[changed, :, 0] * u[changed, 0:1] + e[changed, :, 1] * u[changed, 1:2]
    active = np.count_nonzero(lhs >= rows.collision_c - ACTIVE_TOL, axis=1)
    return QpSolution(u=u, infeasible=~ok, slack_max=slack_max, speed_row_tightened=tightened, active_rows=active)
