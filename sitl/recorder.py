"""Rerun recording of a run: ``DIR/recording.rrd`` with a stored blueprint, written from a :class:`RunLog`.

The run loop already buffers everything in the RunLog's arrays, so the recorder runs once, after the run (or
after an interrupt, on the part flown), and sends whole columns with ``send_columns``: the run itself pays nothing
per tick.  The file is written to a temporary name and renamed when complete, so a reader never sees half a file.

Entity paths (DESIGN section 5), all on the ``sim_time`` timeline (duration, seconds), NED metres
(x north, y east, z down; z = -altitude when the log carries ``altitude_m``, else 0):

- ``/world`` declares RIGHT_HAND_Z_DOWN; ``/world/obstacles`` (static): obstacle bodies (Cylinders3D),
  ``/world/obstacles/safety_margin`` (static): circles of the safe radius D_sO = radius + margin.
- ``/world/uav/<id>``: Points3D, one point per tick (T + 1 rows), plus the component ``position_ned_m``: the
  exact float64 (north, east) of the RunLog (Points3D stores float32: up to 8e-6 m off at 140 m from the origin).
  Children: ``heading`` (Arrows3D), ``trail`` (LineStrips3D), ``safety_circle`` (a static circle of radius D_s / 2
  moved by a Transform3D: two circles overlap exactly when the pair is closer than D_s), ``slot`` (Points3D).
- ``/world/leader``: Points3D, with ``heading`` and ``trail``.
- ``/plots/...``: Scalars, see :data:`PLOT_PATHS`; ``/events``: TextLog.

Optional extras: any other array attribute of the log whose first axis is T + 1 or T and which has one or two axes
is plotted under ``/plots/extra/<name>``; ``log.events`` (an iterable of ``(t_s, level, text)``, level one of
the TextLog levels such as ``"WARN"``) is copied to ``/events`` (plant events: failsafe, link loss, envelope).
"""

from __future__ import annotations

import logging
import math
import os
import uuid
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from controller.geometry import wrap_angle
from sitl.atomic_file import replacing
from sitl.metrics import obstacle_clearance, separation_events
from sitl.run import RunLog
from sitl.scenario import Scenario

#: Neighbour-search radius of the separation checks, in units of D_s (any value is exact; larger is slower).
SEPARATION_PROBE_FACTOR = 4.0

logger = logging.getLogger(__name__)

#: File names a run writes next to summary.json.
RECORDING_NAME = "recording.rrd"
RUNLOG_NAME = "runlog.npz"
#: Rerun application id of every recording of this stack.
APPLICATION_ID = "formation-sitl"
#: The timeline (duration, seconds).
TIMELINE = "sim_time"

WORLD = "/world"
OBSTACLES = "/world/obstacles"
LEADER = "/world/leader"
EVENTS = "/events"

#: The time-series entities (each holds one series per UAV, or one series, with names stored as SeriesLines).
PLOT_PATHS: dict[str, str] = {
    "sep_min": "/plots/separation/min_m",
    "sep_bound": "/plots/separation/d_s_m",
    "clear_min": "/plots/obstacle_clearance/min_m",
    "clear_uav": "/plots/obstacle_clearance/per_uav_m",
    "clear_bound": "/plots/obstacle_clearance/zero_m",
    "speed": "/plots/speed/uav_m_s",
    "speed_leader": "/plots/speed/leader_m_s",
    "speed_bounds": "/plots/speed/bounds_m_s",
    "a_cmd": "/plots/a/commanded_m_s2",
    "a_nom": "/plots/a/nominal_m_s2",
    "a_ach": "/plots/a/achieved_m_s2",
    "a_bounds": "/plots/a/bounds_m_s2",
    "w_cmd": "/plots/omega/commanded_rad_s",
    "w_nom": "/plots/omega/nominal_rad_s",
    "w_ach": "/plots/omega/achieved_rad_s",
    "w_bounds": "/plots/omega/bounds_rad_s",
    "form_err": "/plots/formation_error/uav_m",
    "form_err_mean": "/plots/formation_error/mean_m",
    "obs_pos": "/plots/observer_error/position_m",
    "obs_speed": "/plots/observer_error/speed_m_s",
    "obs_course": "/plots/observer_error/course_rad",
    "obs_tol": "/plots/observer_error/tolerance",
    "slack": "/plots/qp/slack",
    "active_rows": "/plots/qp/active_rows",
    "infeasible": "/plots/qp/infeasible_agents",
    "solve_us": "/plots/qp/solve_us_per_agent",
    "step_us": "/plots/qp/controller_step_us",
    "a_raw": "/plots/a/raw_m_s2",
    "w_raw": "/plots/omega/raw_rad_s",
    "dist_a": "/plots/disturbance/a_m_s2",
    "dist_a_bound": "/plots/disturbance/da_max_m_s2",
    "dist_w": "/plots/disturbance/omega_rad_s",
    "dist_w_bound": "/plots/disturbance/dw_max_rad_s",
}
EXTRA_PREFIX = "/plots/extra"

#: RunLog fields (npz round trip); the optional ones plotted in their own panels; anything else is an extra.
_KNOWN = frozenset(f.name for f in fields(RunLog))
_OPTIONAL_PLOTTED = frozenset({"a_raw", "omega_raw", "step_time_s"})

#: Colours (RGB) per UAV, cycled; the leader's and the bounds'.
UAV_COLOURS: tuple[tuple[int, int, int], ...] = (
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
)
LEADER_COLOUR = (235, 235, 235)
SINGLE_COLOUR = (235, 235, 235)
BOUND_COLOUR = (200, 30, 30)
NOMINAL_COLOUR = (150, 150, 150)
OBSTACLE_COLOUR = (110, 110, 110)
MARGIN_COLOUR = (200, 60, 60)
US_PER_S = 1e6


@dataclass(frozen=True)
class RecorderOptions:
    """How a run is recorded.

    ``enabled`` False writes nothing.  Trail: vertices every ``trail_step_s`` [s] of flight, the strip updated every
    ``trail_update_s`` [s].  Arrows are ``heading_arrow_s`` [s] of flight at the current speed long.
    Marker sizes ``*_ui`` are screen points (visible at any zoom); the safety circles are in metres.
    ``eye_height_factor`` puts the initial camera that many flown-area extents above its centre, looking down.
    """

    enabled: bool = True
    trail_step_s: float = 0.25
    trail_update_s: float = 0.5
    heading_arrow_s: float = 3.0
    circle_segments: int = 72
    uav_size_ui: float = 5.0
    slot_size_ui: float = 3.0
    leader_size_ui: float = 6.0
    line_size_ui: float = 1.5
    circle_line_size_ui: float = 1.0
    obstacle_height_m: float = 0.2
    eye_height_factor: float = 1.2


@dataclass(frozen=True, eq=False)
class RunContext:
    """The scenario facts the recorder and the figures need (saved with the log, so ``sitl plot`` needs no TOML).

    ``n_ticks``: the planned run length (0 if unknown).
    Obstacles: ``obstacle_centre_m`` (M, 2), ``obstacle_radius_m`` / ``obstacle_safe_radius_m`` (M,).
    """

    scenario: str
    method: str
    plant: str
    uav_ids: tuple[int, ...]
    d_s_m: float
    v_min_m_s: float
    v_max_m_s: float
    a_max_m_s2: float
    omega_max_rad_s: float
    da_max_m_s2: float
    dw_max_rad_s: float
    observer_tol: float
    transient_s: float
    n_ticks: int = 0
    obstacle_centre_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    obstacle_radius_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    obstacle_safe_radius_m: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @staticmethod
    def from_scenario(s: Scenario, method: str | None = None, plant: str | None = None) -> RunContext:
        obst = s.obstacles()
        return RunContext(
            scenario=s.name,
            method=method or s.method,
            plant=plant or s.plant,
            uav_ids=tuple(u.id for u in s.uav),
            d_s_m=s.safety.d_s_m,
            v_min_m_s=s.bounds.v_min_m_s,
            v_max_m_s=s.bounds.v_max_m_s,
            a_max_m_s2=s.bounds.a_max_m_s2,
            omega_max_rad_s=s.bounds.omega_max_rad_s,
            da_max_m_s2=s.disturbance_bounds.da_max_m_s2,
            dw_max_rad_s=s.disturbance_bounds.dw_max_rad_s,
            observer_tol=s.observer.converged_tol,
            transient_s=s.transient_s,
            n_ticks=s.n_ticks,
            obstacle_centre_m=obst.centre_m.copy(),
            obstacle_radius_m=np.array([o.radius_m for o in s.obstacle], dtype=float).reshape(-1),
            obstacle_safe_radius_m=obst.safe_radius_m.copy(),
        )


# ---- npz of a run (for `sitl plot DIR`) --------------------------------------------------------------------------
_CTX_PREFIX = "ctx__"


def save_run_npz(path: Path, ctx: RunContext, log: RunLog) -> Path:
    """Write the log's arrays (extras included) and the context to ``path`` atomically (temp file + rename)."""
    arrays: dict[str, np.ndarray] = {}
    for name, value in vars(log).items():
        if isinstance(value, np.ndarray):
            arrays[name] = value
        elif isinstance(value, int | float) and not isinstance(value, bool):
            arrays[name] = np.asarray(value)
    for f in fields(RunContext):
        arrays[_CTX_PREFIX + f.name] = np.asarray(getattr(ctx, f.name))
    path.parent.mkdir(parents=True, exist_ok=True)
    with replacing(path) as tmp, tmp.open("wb") as fh:
        np.savez(fh, **arrays)
    return path


def load_run_npz(path: Path) -> tuple[RunContext, RunLog]:
    """Read what :func:`save_run_npz` wrote; extra arrays come back as attributes of the log."""
    with np.load(path, allow_pickle=False) as data:
        items = {k: data[k] for k in data.files}
    ctx_kw: dict[str, Any] = {}
    for f in fields(RunContext):
        v = items.pop(_CTX_PREFIX + f.name)
        if f.name == "uav_ids":
            ctx_kw[f.name] = tuple(int(i) for i in v)
        elif v.ndim == 0:
            ctx_kw[f.name] = v.item()
        else:
            ctx_kw[f.name] = v
    known = {k: (v.item() if v.ndim == 0 else v) for k, v in items.items() if k in _KNOWN}
    log = RunLog(**known)
    for k, v in items.items():
        if k not in _KNOWN:
            setattr(log, k, v)
    return RunContext(**ctx_kw), log


# ---- the recording --------------------------------------------------------------------------------------------------
def _ui(size: float) -> float:
    """A radius in screen points (Rerun encodes those as negative radii)."""
    return float(rr.Radius.ui_points(size))


def _circle(radius_m: float, n: int, centre: Sequence[float] = (0.0, 0.0), z: float = 0.0) -> np.ndarray:
    """A closed circle in the NE plane: (n + 1, 3)."""
    ang = np.linspace(0.0, 2.0 * math.pi, n + 1)
    return np.column_stack([centre[0] + radius_m * np.cos(ang), centre[1] + radius_m * np.sin(ang),
                            np.full(n + 1, z)])


def _xyz(ne: np.ndarray, z: np.ndarray | float) -> np.ndarray:
    """(..., 2) north/east plus z (broadcast) -> (..., 3) float32."""
    out = np.empty((*ne.shape[:-1], 3), dtype=np.float32)
    out[..., :2] = ne
    out[..., 2] = z
    return out


def _heading(course_rad: np.ndarray, speed_m_s: np.ndarray, arrow_s: float) -> np.ndarray:
    """Arrow vectors (..., 3) along the course, ``speed * arrow_s`` long."""
    length = speed_m_s * arrow_s
    return _xyz(np.stack([length * np.cos(course_rad), length * np.sin(course_rad)], axis=-1), 0.0)


def _strips_array(flat_xyz: np.ndarray, counts: np.ndarray) -> pa.Array:
    """Line strips as one Arrow list array (vertices (P, 3) float32, ``counts`` per strip): the SDK's per-strip
    conversion costs about 25 us a strip, this costs a few us in all."""
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    points = pa.FixedSizeListArray.from_arrays(pa.array(flat_xyz.reshape(-1), type=pa.float32()), 3)
    return pa.ListArray.from_arrays(pa.array(offsets), points).cast(rr.components.LineStrip3DBatch._ARROW_DATATYPE)


def _episodes(flags: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index pairs of the runs of True in a 1-D bool array."""
    padded = np.concatenate([[False], flags.astype(bool), [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


class RunRecorder:
    """Writes one run's recording: ``RunRecorder(path).write(ctx, log)`` or as a context manager."""

    def __init__(self, path: Path, options: RecorderOptions | None = None) -> None:
        self.path = Path(path)
        self.options = options or RecorderOptions()
        self._tmp = self.path.with_name(self.path.name + ".tmp")
        self._rec: rr.RecordingStream | None = None

    # -- lifecycle --
    def __enter__(self) -> RunRecorder:
        self.open()
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        self.close(commit=exc_type is None)

    def open(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # a fresh id per file: the viewer merges recordings that share one
        self._rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4().hex)
        self._rec.save(self._tmp)

    def close(self, commit: bool = True) -> None:
        """Flush and close the file; ``commit`` renames it to its final name (else the temporary file is removed)."""
        if self._rec is None:
            return
        rec, self._rec = self._rec, None
        rec.flush()
        rec.disconnect()
        if commit:
            os.replace(self._tmp, self.path)
        else:
            self._tmp.unlink(missing_ok=True)

    @property
    def rec(self) -> rr.RecordingStream:
        if self._rec is None:
            raise RuntimeError("RunRecorder is not open")
        return self._rec

    # -- content --
    def write(self, ctx: RunContext, log: RunLog, events: Iterable[tuple[float, str, str]] = ()) -> None:
        """Send the whole run (the part flown: ``ticks_done`` ticks) and the blueprint."""
        k = log.ticks_done
        t = np.asarray(log.time_s[: k + 1], dtype=float)
        pos = log.position_m[: k + 1]
        z = -np.asarray(log.altitude_m[: k + 1]) if hasattr(log, "altitude_m") else np.zeros(pos.shape[:2])
        self.rec.send_recording_name(f"{ctx.scenario} / {ctx.method} / {ctx.plant}")
        self._static_world(ctx, pos)
        self._uavs(ctx, log, t, pos, z)
        self._leader(log, t)
        self._plots(ctx, log, t, pos)
        self._extras(log, t)
        self._events(ctx, log, t, pos, events)
        self.rec.send_blueprint(self._blueprint(ctx, log, pos))

    def _cols(self, path: str, t: np.ndarray, columns: Iterable[Any]) -> None:
        self.rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=t)], columns=columns)

    def _static_world(self, ctx: RunContext, pos: np.ndarray) -> None:
        o = self.options
        self.rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_DOWN, static=True)
        m = ctx.obstacle_centre_m.shape[0]
        if m == 0:
            self.rec.log(OBSTACLES, rr.Points3D(np.zeros((0, 3))), static=True)
            return
        centres = _xyz(ctx.obstacle_centre_m, 0.0)
        self.rec.log(OBSTACLES, rr.Cylinders3D(
            lengths=np.full(m, o.obstacle_height_m), radii=ctx.obstacle_radius_m, centers=centres,
            colors=[OBSTACLE_COLOUR] * m, fill_mode="solid", labels=[f"obstacle {j}" for j in range(m)],
        ), static=True)
        circles = [_circle(r, o.circle_segments, c) for c, r in
                   zip(ctx.obstacle_centre_m, ctx.obstacle_safe_radius_m, strict=True)]
        self.rec.log(f"{OBSTACLES}/safety_margin", rr.LineStrips3D(
            circles, radii=_ui(o.line_size_ui), colors=[MARGIN_COLOUR] * m), static=True)

    def _trail(self, path: str, t: np.ndarray, xyz: np.ndarray, colour: tuple[int, int, int]) -> None:
        o = self.options
        dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
        step = max(1, round(o.trail_step_s / dt))
        every = max(1, round(o.trail_update_s / dt))
        idx = np.arange(every, t.size, every)
        if idx.size == 0 or idx[-1] != t.size - 1:
            idx = np.append(idx, t.size - 1)
        # strip m: every step-th vertex before idx[m], then the vertex at idx[m]
        counts = -(-idx // step) + 1
        flat = np.concatenate([np.vstack([xyz[:i:step], xyz[i:i + 1]]) for i in idx]).astype(np.float32)
        self.rec.log(path, rr.LineStrips3D.from_fields(radii=_ui(o.line_size_ui), colors=colour), static=True)
        self._cols(path, t[idx], rr.LineStrips3D.columns(strips=_strips_array(flat, counts)))

    def _uavs(self, ctx: RunContext, log: RunLog, t: np.ndarray, pos: np.ndarray, z: np.ndarray) -> None:
        o = self.options
        k1 = t.size
        circle = _circle(ctx.d_s_m / 2.0, o.circle_segments)
        for i, uid in enumerate(ctx.uav_ids):
            colour = UAV_COLOURS[i % len(UAV_COLOURS)]
            base = f"{WORLD}/uav/{uid}"
            xyz = _xyz(pos[:, i], z[:, i])
            self.rec.log(base, rr.Points3D.from_fields(
                radii=_ui(o.uav_size_ui), colors=colour, labels=f"uav {uid}", show_labels=True), static=True)
            self._cols(base, t, [
                *rr.Points3D.columns(positions=xyz),
                *rr.AnyValues.columns(position_ned_m=np.ascontiguousarray(pos[:, i], dtype=float).ravel())
                .partition(np.full(k1, 2)),
            ])
            self.rec.log(f"{base}/heading", rr.Arrows3D.from_fields(colors=colour, radii=_ui(o.line_size_ui)),
                         static=True)
            self._cols(f"{base}/heading", t, rr.Arrows3D.columns(
                origins=xyz, vectors=_heading(log.course_rad[:k1, i], log.speed_m_s[:k1, i], o.heading_arrow_s)))
            self._trail(f"{base}/trail", t, xyz, colour)
            self.rec.log(f"{base}/safety_circle", rr.LineStrips3D(
                [circle], radii=_ui(o.circle_line_size_ui), colors=colour), static=True)
            self._cols(f"{base}/safety_circle", t, rr.Transform3D.columns(translation=xyz))
            self.rec.log(f"{base}/slot", rr.Points3D.from_fields(
                radii=_ui(o.slot_size_ui), colors=colour, labels=f"slot {uid}"), static=True)
            self._cols(f"{base}/slot", t, rr.Points3D.columns(positions=_xyz(log.slot_m[:k1, i], z[:, i])))

    def _leader(self, log: RunLog, t: np.ndarray) -> None:
        o = self.options
        k1 = t.size
        lead = log.leader[:k1]
        xyz = _xyz(lead[:, 0:2], 0.0)
        self.rec.log(LEADER, rr.Points3D.from_fields(
            radii=_ui(o.leader_size_ui), colors=LEADER_COLOUR, labels="leader", show_labels=True), static=True)
        self._cols(LEADER, t, rr.Points3D.columns(positions=xyz))
        self.rec.log(f"{LEADER}/heading", rr.Arrows3D.from_fields(colors=LEADER_COLOUR, radii=_ui(o.line_size_ui)),
                     static=True)
        self._cols(f"{LEADER}/heading", t, rr.Arrows3D.columns(
            origins=xyz, vectors=_heading(lead[:, 3], lead[:, 2], o.heading_arrow_s)))
        self._trail(f"{LEADER}/trail", t, xyz, LEADER_COLOUR)

    def _series(self, key_or_path: str, t: np.ndarray, values: np.ndarray, names: Sequence[str],
                colours: Sequence[tuple[int, int, int]], width: float = 1.0) -> None:
        """Scalars (T,) or (T, S) on one entity with S named series."""
        path = PLOT_PATHS.get(key_or_path, key_or_path)
        v = np.asarray(values, dtype=float)
        v2 = v.reshape(v.shape[0], -1)
        s = v2.shape[1]
        self.rec.log(path, rr.SeriesLines(names=list(names)[:s], colors=list(colours)[:s], widths=[width] * s),
                     static=True)
        self._cols(path, t[: v2.shape[0]], rr.Scalars.columns(scalars=v2.ravel()).partition(np.full(v2.shape[0], s)))

    def _bound(self, key: str, t: np.ndarray, values: Sequence[float], names: Sequence[str]) -> None:
        """Constant bound lines, sent at the first and last time only."""
        ends = t[[0, -1]] if t.size > 1 else t
        self._series(key, ends, np.tile(np.asarray(values, dtype=float), (ends.size, 1)), names,
                     [BOUND_COLOUR] * len(values), width=1.5)

    def _plots(self, ctx: RunContext, log: RunLog, t: np.ndarray, pos: np.ndarray) -> None:
        k = log.ticks_done
        n = pos.shape[1]
        names = [f"uav {u}" for u in ctx.uav_ids]
        cols = [UAV_COLOURS[i % len(UAV_COLOURS)] for i in range(n)]
        tk = t[:k]
        if n > 1:
            min_sep, _ = separation_events(pos, ctx.d_s_m, SEPARATION_PROBE_FACTOR * ctx.d_s_m)
            self._series("sep_min", t, min_sep, ["min separation"], [SINGLE_COLOUR], 2.0)
            self._bound("sep_bound", t, [ctx.d_s_m], ["D_s"])
        if ctx.obstacle_centre_m.shape[0]:
            clear = obstacle_clearance(pos, ctx.obstacle_centre_m, ctx.obstacle_safe_radius_m).min(axis=2)
            self._series("clear_min", t, clear.min(axis=1), ["min clearance"], [SINGLE_COLOUR], 2.0)
            self._series("clear_uav", t, clear, names, cols)
            self._bound("clear_bound", t, [0.0], ["0 (safe radius)"])
        self._series("speed", t, log.speed_m_s[: k + 1], names, cols)
        self._series("speed_leader", t, log.leader[: k + 1, 2], ["leader"], [LEADER_COLOUR], 2.0)
        self._bound("speed_bounds", t, [ctx.v_min_m_s, ctx.v_max_m_s], ["v_min", "v_max"])
        if k:
            dt = np.diff(t)[:, None]
            self._series("a_cmd", tk, log.a_cmd[:k], [f"{x} cmd" for x in names], cols)
            self._series("a_nom", tk, log.a_nom[:k], [f"{x} nominal" for x in names], [NOMINAL_COLOUR] * n, 0.5)
            self._series("a_ach", tk, np.diff(log.speed_m_s[: k + 1], axis=0) / dt,
                         [f"{x} achieved" for x in names], cols, 0.5)
            self._bound("a_bounds", t, [-ctx.a_max_m_s2, ctx.a_max_m_s2], ["-a_max", "a_max"])
            self._series("w_cmd", tk, log.omega_cmd[:k], [f"{x} cmd" for x in names], cols)
            self._series("w_nom", tk, log.omega_nom[:k], [f"{x} nominal" for x in names], [NOMINAL_COLOUR] * n, 0.5)
            self._series("w_ach", tk, wrap_angle(np.diff(log.course_rad[: k + 1], axis=0)) / dt,
                         [f"{x} achieved" for x in names], cols, 0.5)
            self._bound("w_bounds", t, [-ctx.omega_max_rad_s, ctx.omega_max_rad_s], ["-omega_max", "omega_max"])
            self._series("obs_pos", tk, log.obs_err_pos_m[:k], names, cols)
            self._series("obs_speed", tk, log.obs_err_speed_m_s[:k], names, cols)
            self._series("obs_course", tk, log.obs_err_course_rad[:k], names, cols)
            self._bound("obs_tol", t, [ctx.observer_tol], ["tolerance"])
            self._series("slack", tk, log.slack[:k], names, cols)
            self._series("active_rows", tk, log.active_rows[:k], names, cols)
            self._series("infeasible", tk, log.infeasible[:k].sum(axis=1), ["infeasible agents"], [BOUND_COLOUR])
            self._series("solve_us", tk, log.qp_time_s[:k] / max(n, 1) * US_PER_S, ["QP solve per agent"],
                         [SINGLE_COLOUR])
            step = getattr(log, "step_time_s", None)
            if step is not None:
                self._series("step_us", tk, step[:k] * US_PER_S, ["controller step, all agents"], [(90, 90, 90)])
            for key, attr in (("a_raw", "a_raw"), ("w_raw", "omega_raw")):
                raw = getattr(log, attr, None)
                if raw is not None:
                    self._series(key, tk, raw[:k], [f"{x} raw" for x in names], [NOMINAL_COLOUR] * n, 0.5)
            self._series("dist_a", tk, log.disturbance_a[:k], names, cols)
            self._bound("dist_a_bound", t, [-ctx.da_max_m_s2, ctx.da_max_m_s2], ["-da_max", "da_max"])
            self._series("dist_w", tk, log.disturbance_omega[:k], names, cols)
            self._bound("dist_w_bound", t, [-ctx.dw_max_rad_s, ctx.dw_max_rad_s], ["-dw_max", "dw_max"])
        form = np.hypot(*(pos - log.slot_m[: k + 1]).transpose(2, 0, 1))
        self._series("form_err", t, form, names, cols)
        self._series("form_err_mean", t, form.mean(axis=1), ["mean"], [SINGLE_COLOUR], 2.0)

    def _extras(self, log: RunLog, t: np.ndarray) -> None:
        for name in extra_arrays(log):
            v = getattr(log, name)
            rows = t.size if v.shape[0] == log.time_s.shape[0] else t.size - 1
            data = np.asarray(v[:rows], dtype=float)
            s = 1 if data.ndim == 1 else data.shape[1]
            labels = [name] if s == 1 else [f"{name}[{j}]" for j in range(s)]
            self._series(f"{EXTRA_PREFIX}/{name}", t, data, labels,
                         [UAV_COLOURS[j % len(UAV_COLOURS)] for j in range(s)])

    def _events(self, ctx: RunContext, log: RunLog, t: np.ndarray, pos: np.ndarray,
                events: Iterable[tuple[float, str, str]]) -> None:
        rows = list(run_events(ctx, log, t, pos))
        rows.extend((float(e[0]), str(e[1]), str(e[2])) for e in getattr(log, "events", ()))
        rows.extend((float(e[0]), str(e[1]), str(e[2])) for e in events)
        rows.sort(key=lambda r: r[0])
        self._cols(EVENTS, np.array([r[0] for r in rows]), rr.TextLog.columns(
            text=[r[2] for r in rows], level=[r[1] for r in rows]))

    def _blueprint(self, ctx: RunContext, log: RunLog, pos: np.ndarray) -> rrb.Blueprint:
        o = self.options
        pts = pos.reshape(-1, 2)
        if ctx.obstacle_centre_m.shape[0]:
            pts = np.vstack([pts, ctx.obstacle_centre_m])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        centre = (lo + hi) / 2.0
        extent = float(max(hi - lo)) if pts.size else 1.0
        eye = rrb.EyeControls3D(
            position=(float(centre[0]), float(centre[1]), -o.eye_height_factor * max(extent, 1.0)),
            look_target=(float(centre[0]), float(centre[1]), 0.0),
            eye_up=(1.0, 0.0, 0.0),
        )

        whole_run = rrb.TimeAxis(view_range=rrb.TimeRange(
            start=rrb.TimeRangeBoundary.absolute(seconds=float(log.time_s[0])),
            end=rrb.TimeRangeBoundary.absolute(seconds=float(log.time_s[log.ticks_done]))))

        def ts(name: str, origin: str, contents: list[str] | None = None) -> rrb.TimeSeriesView:
            return rrb.TimeSeriesView(origin=origin, name=name, contents=contents or "$origin/**", axis_x=whole_run)

        plant_views: list[rrb.View] = [
            ts("disturbance a [m/s²]", "/plots/disturbance", [PLOT_PATHS["dist_a"], PLOT_PATHS["dist_a_bound"]]),
            ts("disturbance omega [rad/s]", "/plots/disturbance", [PLOT_PATHS["dist_w"], PLOT_PATHS["dist_w_bound"]]),
        ]
        if extra_arrays(log):
            plant_views.append(ts("extras", EXTRA_PREFIX))
        plots = rrb.Tabs(
            rrb.Vertical(ts("min separation vs D_s [m]", "/plots/separation"),
                         ts("obstacle clearance [m]", "/plots/obstacle_clearance"),
                         ts("speed vs bounds [m/s]", "/plots/speed"), name="Safety"),
            rrb.Vertical(ts("a: commanded, nominal, achieved, bounds [m/s²]", "/plots/a"),
                         ts("omega: commanded, nominal, achieved, bounds [rad/s]", "/plots/omega"), name="Inputs"),
            rrb.Vertical(ts("formation error [m]", "/plots/formation_error"),
                         ts("observer position error [m]", "/plots/observer_error",
                            [PLOT_PATHS["obs_pos"], PLOT_PATHS["obs_tol"]]),
                         ts("observer speed [m/s] / course [rad] error", "/plots/observer_error",
                            [PLOT_PATHS["obs_speed"], PLOT_PATHS["obs_course"]]),
                         name="Tracking"),
            rrb.Vertical(ts("QP slack", "/plots/qp/slack"), ts("active rows", "/plots/qp/active_rows"),
                         ts("infeasible agents", "/plots/qp/infeasible_agents"),
                         ts("QP solve per agent, controller step [us]", "/plots/qp",
                            [PLOT_PATHS["solve_us"], PLOT_PATHS["step_us"]]),
                         name="QP"),
            rrb.Vertical(*plant_views, name="Plant"),
        )
        world = rrb.Spatial3DView(origin=WORLD, name=f"{ctx.scenario}: world (NED)", eye_controls=eye)
        return rrb.Blueprint(
            rrb.Horizontal(
                rrb.Vertical(world, rrb.TextLogView(origin=EVENTS, name="events"), row_shares=[4, 1]),
                plots,
                column_shares=[3, 2],
            ),
            rrb.BlueprintPanel(state="collapsed"),
            rrb.SelectionPanel(state="collapsed"),
            rrb.TimePanel(state="collapsed", timeline=TIMELINE, play_state="following"),
        )


def extra_arrays(log: RunLog) -> list[str]:
    """Names of the log's optional numeric arrays (first axis T + 1 or T, one or two axes)."""
    t1 = log.time_s.shape[0]
    out = []
    for name, v in vars(log).items():
        if name in _KNOWN or name in _OPTIONAL_PLOTTED:
            continue
        if not isinstance(v, np.ndarray) or v.ndim not in (1, 2):
            continue
        if v.shape[0] in (t1, t1 - 1) and (np.issubdtype(v.dtype, np.number) or v.dtype == bool):
            out.append(name)
    return out


def run_events(ctx: RunContext, log: RunLog, t: np.ndarray, pos: np.ndarray) -> list[tuple[float, str, str]]:
    """Events found in the arrays: (t_s, level, text) for QP infeasibility, non-finite inputs, safety and speed
    violations (episodes per UAV or pair), and the end of the run."""
    k = log.ticks_done
    ids = ctx.uav_ids
    out: list[tuple[float, str, str]] = [(float(t[0]), "INFO", f"run start: {ctx.scenario}, {ctx.method}, "
                                          f"{ctx.plant}, {len(ids)} UAVs")]
    for i, uid in enumerate(ids):
        for a, b in _episodes(log.infeasible[:k, i]):
            out.append((float(t[a]), "WARN", f"uav {uid}: QP infeasible for {b - a} tick(s), collision rows relaxed, "
                        f"max slack {float(log.slack[a:b, i].max()):.3g}"))
        for a, b in _episodes(log.nonfinite_input[:k, i]):
            out.append((float(t[a]), "ERROR", f"uav {uid}: non-finite controller input for {b - a} tick(s)"))
        speed = log.speed_m_s[: k + 1, i]
        bad = ((speed < ctx.v_min_m_s) | (speed > ctx.v_max_m_s)) & (t >= ctx.transient_s)
        for a, b in _episodes(bad):
            out.append((float(t[a]), "WARN", f"uav {uid}: speed outside [{ctx.v_min_m_s}, {ctx.v_max_m_s}] m/s "
                        f"for {b - a} sample(s)"))
    n = pos.shape[1]
    if n > 1:
        _, episodes = separation_events(pos, ctx.d_s_m, SEPARATION_PROBE_FACTOR * ctx.d_s_m)
        for ep in episodes:
            out.append((float(t[ep.start]), "ERROR", f"uav {ids[ep.i]} - uav {ids[ep.j]}: separation "
                        f"{ep.min_m:.3f} m < D_s {ctx.d_s_m} m"))
    if ctx.obstacle_centre_m.shape[0]:
        clear = obstacle_clearance(pos, ctx.obstacle_centre_m, ctx.obstacle_safe_radius_m)
        for i, j in np.ndindex(clear.shape[1], clear.shape[2]):
            for a, b in _episodes(clear[:, i, j] < 0):
                out.append((float(t[a]), "ERROR", f"uav {ids[i]}: inside obstacle {j}'s safe radius "
                            f"(clearance {float(clear[a:b, i, j].min()):.3f} m)"))
    total = ctx.n_ticks or log.infeasible.shape[0]  # a truncated log has lost the planned length
    end = "run completed" if k == total else f"run interrupted after {k} of {total} ticks"
    out.append((float(t[-1]), "INFO", f"{end} (sim time {float(t[-1]):.2f} s)"))
    return out


def record_run(
    scenario: Scenario | RunContext,
    log: RunLog,
    path: Path,
    options: RecorderOptions | None = None,
    events: Iterable[tuple[float, str, str]] = (),
    method: str | None = None,
    plant: str | None = None,
) -> Path | None:
    """Write ``path`` (normally ``DIR/recording.rrd``) for the part of ``log`` flown; returns it, or None when
    recording is off.  ``events``: extra ``(t_s, level, text)`` rows for the event log."""
    opts = options or RecorderOptions()
    if not opts.enabled:
        return None
    ctx = scenario if isinstance(scenario, RunContext) else RunContext.from_scenario(scenario, method, plant)
    with RunRecorder(Path(path), opts) as recorder:
        recorder.write(ctx, log, events)
    logger.info("wrote %s", path)
    return Path(path)


#: Headless screenshots: how long to wait for the viewer to load a file and paint [s], and how often to ask.
SCREENSHOT_LOAD_TIMEOUT_S = 60.0
SCREENSHOT_POLL_S = 0.25
#: Frames the software rasterizer gets after loading, so every view has painted its data before the shot [s].
SCREENSHOT_SETTLE_S = 3.0


def screenshot(rrd: Path, png: Path, window_size: tuple[int, int] = (1280, 720), port: int | None = None) -> Path:
    """A PNG of the viewer showing ``rrd`` with its stored blueprint, from a headless viewer (needs a Vulkan
    driver; on a CPU-only Debian machine ``mesa-vulkan-drivers`` and ``libvulkan1``).  ``rerun --screenshot-to``
    shoots before a large file has loaded, so this drives the viewer: open, wait for the load, shoot, quit.
    The viewer's server listens on 127.0.0.1:``port`` (a free one by default) for the few seconds this takes."""
    import shutil
    import socket
    import subprocess
    import sys
    import time

    from rerun.experimental import ViewerClient

    if port is None:
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            port = int(sock.getsockname()[1])
    exe = Path(sys.executable).with_name("rerun")
    exe_s = str(exe) if exe.exists() else shutil.which("rerun") or "rerun"
    proc = subprocess.Popen(
        [exe_s, "--headless", "--window-size", f"{window_size[0]}x{window_size[1]}", "--port", str(port),
         "--bind", "127.0.0.1", "--hide-welcome-screen"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + SCREENSHOT_LOAD_TIMEOUT_S
        client = None
        while client is None:
            try:
                client = ViewerClient.connect(f"rerun+http://127.0.0.1:{port}/proxy")
                client.get_state()
            except Exception:  # the server is not up yet
                client = None
                if time.monotonic() > deadline or proc.poll() is not None:
                    raise RuntimeError("the headless viewer did not start") from None
                time.sleep(SCREENSHOT_POLL_S)
        client.open(str(Path(rrd).resolve()))
        while client.get_state().loading:
            if time.monotonic() > deadline:
                raise RuntimeError(f"{rrd}: the viewer did not finish loading")
            time.sleep(SCREENSHOT_POLL_S)
        time.sleep(SCREENSHOT_SETTLE_S)
        png = Path(png).resolve()
        png.parent.mkdir(parents=True, exist_ok=True)
        client.save_screenshot(str(png))
    finally:
        if proc.poll() is None:
            proc.terminate()
        proc.wait(timeout=SCREENSHOT_LOAD_TIMEOUT_S)
    return png


def write_run_artefacts(
    out_dir: Path,
    scenario: Scenario,
    log: RunLog,
    record: bool = True,
    plots: bool = False,
    method: str | None = None,
    plant: str | None = None,
) -> list[Path]:
    """What a run leaves beside summary.json: ``recording.rrd`` and ``runlog.npz`` (unless ``record`` is False)
    and, with ``plots``, the PNG figures under ``figures/``.  Returns the paths written."""
    ctx = RunContext.from_scenario(scenario, method, plant)
    written: list[Path] = []
    if record:
        written.append(save_run_npz(out_dir / RUNLOG_NAME, ctx, log))
        rrd = record_run(ctx, log, out_dir / RECORDING_NAME)
        if rrd is not None:
            written.append(rrd)
    if plots:
        from sitl.plots import write_figures  # matplotlib only when figures are asked for

        written.extend(write_figures(ctx, log, out_dir / "figures"))
    return written
