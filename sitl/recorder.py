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

Plant extras: every array of ``log.extras`` whose first axis is T + 1 or T and which has one or two axes is plotted
under ``/plots/extra/<name>`` (rows that are NaN throughout, ticks on which the plant did not read it, are left out);
``log.events`` (``(t_s, level, text)``, level one of the TextLog levels such as ``"WARN"``) is copied to ``/events``
(plant events: failsafe, link loss, envelope, a process that died).
"""

from __future__ import annotations

import logging
import math
import os
import uuid
import warnings
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr

from controller.geometry import wrap_angle
from sitl.blueprint import blueprint
from sitl.entities import (
    APPLICATION_ID,
    BOUND_COLOUR,
    EVENTS,
    EXTRA_PREFIX,
    LEADER,
    LEADER_COLOUR,
    MARGIN_COLOUR,
    NOMINAL_COLOUR,
    OBSTACLE_COLOUR,
    OBSTACLES,
    PLOT_PATHS,
    SINGLE_COLOUR,
    SWARM,
    TIMELINE,
    UAV_COLOURS,
    US_PER_S,
    WORLD,
    RecorderOptions,
)
from sitl.events import flagged_uavs, run_events
from sitl.run import RunLog
from sitl.runfile import RunContext
from sitl.safety import safety_trace
from sitl.scenario import Scenario

logger = logging.getLogger(__name__)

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
        alt = log.extras.get("altitude_m")
        z = -np.asarray(alt[: k + 1], dtype=float) if alt is not None else np.zeros(pos.shape[:2])
        self.rec.send_recording_name(f"{ctx.scenario} / {ctx.method} / {ctx.plant}")
        self._static_world(ctx, pos)
        self._uavs(ctx, log, t, pos, z)
        self._leader(log, t)
        self._plots(ctx, log, t, pos)
        self._extras(log, t)
        self._events(ctx, log, t, pos, events)
        self.rec.send_blueprint(blueprint(ctx, log, pos, self.options.eye_height_factor))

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

    def _update_rows(self, t: np.ndarray) -> np.ndarray:
        """Rows of ``t`` every ``trail_update_s``, the last row included."""
        dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
        every = max(1, round(self.options.trail_update_s / dt))
        idx = np.arange(every, t.size, every)
        return idx if idx.size and idx[-1] == t.size - 1 else np.append(idx, t.size - 1)

    def _trail(self, path: str, t: np.ndarray, xyz: np.ndarray, colour: tuple[int, int, int]) -> None:
        o = self.options
        dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
        step = max(1, round(o.trail_step_s / dt))
        idx = self._update_rows(t)
        # strip m: every step-th vertex before idx[m], then the vertex at idx[m]
        counts = -(-idx // step) + 1
        flat = np.concatenate([np.vstack([xyz[:i:step], xyz[i:i + 1]]) for i in idx]).astype(np.float32)
        self.rec.log(path, rr.LineStrips3D.from_fields(radii=_ui(o.line_size_ui), colors=colour), static=True)
        self._cols(path, t[idx], rr.LineStrips3D.columns(strips=_strips_array(flat, counts)))

    def _bulk(self, n: int) -> bool:
        return n > self.options.per_uav_max

    def _uavs(self, ctx: RunContext, log: RunLog, t: np.ndarray, pos: np.ndarray, z: np.ndarray) -> None:
        o = self.options
        k1 = t.size
        n = pos.shape[1]
        shown = range(n)
        if self._bulk(n):
            colours = [UAV_COLOURS[i % len(UAV_COLOURS)] for i in range(n)]
            xyz_all = _xyz(pos.reshape(-1, 2), z.reshape(-1)).reshape(k1 * n, 3)
            parts = np.full(k1, n)
            self.rec.log(SWARM, rr.Points3D.from_fields(radii=_ui(o.uav_size_ui), colors=colours), static=True)
            self._cols(SWARM, t, rr.Points3D.columns(positions=xyz_all).partition(parts))
            # headings and slots change slowly: every trail_update_s is enough
            rows = self._update_rows(t)
            sub = (rows[:, None] * n + np.arange(n)[None, :]).ravel()
            self.rec.log(f"{SWARM}/heading", rr.Arrows3D.from_fields(colors=colours, radii=_ui(o.line_size_ui)),
                         static=True)
            vectors = _heading(log.course_rad[rows].reshape(-1), log.speed_m_s[rows].reshape(-1), o.heading_arrow_s)
            self._cols(f"{SWARM}/heading", t[rows], rr.Arrows3D.columns(
                origins=xyz_all[sub], vectors=vectors).partition(np.full(rows.size, n)))
            self.rec.log(f"{SWARM}/slots", rr.Points3D.from_fields(radii=_ui(o.slot_size_ui), colors=colours),
                         static=True)
            slots = _xyz(log.slot_m[rows].reshape(-1, 2), z[rows].reshape(-1))
            self._cols(f"{SWARM}/slots", t[rows], rr.Points3D.columns(positions=slots).partition(
                np.full(rows.size, n)))
            shown = flagged_uavs(ctx, log)
        circle = _circle(ctx.d_s_m / 2.0, o.circle_segments)
        for i in shown:
            uid = ctx.uav_ids[i]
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
        """Scalars (T,) or (T, S) on one entity with S named series; one series per UAV (S = N > per_uav_max,
        names ``uav ...``) becomes the min, mean and max over the swarm."""
        path = PLOT_PATHS.get(key_or_path, key_or_path)
        v = np.asarray(values, dtype=float)
        if v.ndim == 2 and self._bulk(v.shape[1]) and len(names) == v.shape[1]:
            label = names[0].split(" ", 2)[2] if names[0].count(" ") >= 2 else ""
            with np.errstate(invalid="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN sample (not measured) stays NaN
                v = np.stack([np.nanmin(v, axis=1), np.nanmean(v, axis=1), np.nanmax(v, axis=1)], axis=1)
            names = [f"{what} over {values.shape[1]} UAVs {label}".rstrip() for what in ("min", "mean", "max")]
            colours = [colours[0], SINGLE_COLOUR, colours[0]]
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
        safety = safety_trace(log, ctx.d_s_m, ctx.obstacle_centre_m, ctx.obstacle_safe_radius_m)
        if n > 1:
            self._series("sep_min", t, safety.min_separation_m, ["min separation"], [SINGLE_COLOUR], 2.0)
            self._bound("sep_bound", t, [ctx.d_s_m], ["D_s"])
        if ctx.obstacle_centre_m.shape[0]:
            clear = safety.clearance_m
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
            self._series("step_us", tk, log.step_time_s[:k] * US_PER_S, ["controller step, all agents"],
                         [(90, 90, 90)])
            for key, raw in (("a_raw", log.a_raw), ("w_raw", log.omega_raw)):
                self._series(key, tk, raw[:k], [f"{x} raw" for x in names], [NOMINAL_COLOUR] * n, 0.5)
            self._series("dist_a", tk, log.disturbance_a[:k], names, cols)
            self._bound("dist_a_bound", t, [-ctx.da_max_m_s2, ctx.da_max_m_s2], ["-da_max", "da_max"])
            self._series("dist_w", tk, log.disturbance_omega[:k], names, cols)
            self._bound("dist_w_bound", t, [-ctx.dw_max_rad_s, ctx.dw_max_rad_s], ["-dw_max", "dw_max"])
        form = np.hypot(*(pos - log.slot_m[: k + 1]).transpose(2, 0, 1))
        self._series("form_err", t, form, names, cols)
        self._series("form_err_mean", t, form.mean(axis=1), ["mean"], [SINGLE_COLOUR], 2.0)

    def _extras(self, log: RunLog, t: np.ndarray) -> None:
        for name in log.plottable_extras():
            v = log.extras[name]
            rows = t.size if v.shape[0] == log.time_s.shape[0] else t.size - 1
            if rows == 0:  # a per-command extra of a run interrupted before its first command
                continue
            data = np.asarray(v[:rows], dtype=float)
            read = np.isfinite(data).reshape(rows, -1).any(axis=1)  # rows the plant read (others are NaN)
            s = 1 if data.ndim == 1 else data.shape[1]
            labels = [name] if s == 1 else [f"{name}[{j}]" for j in range(s)]
            self._series(f"{EXTRA_PREFIX}/{name}", t[:rows][read], data[read], labels,
                         [UAV_COLOURS[j % len(UAV_COLOURS)] for j in range(s)])

    def _events(self, ctx: RunContext, log: RunLog, t: np.ndarray, pos: np.ndarray,
                events: Iterable[tuple[float, str, str]]) -> None:
        rows = list(run_events(ctx, log, t, pos))
        rows.extend((float(e[0]), str(e[1]), str(e[2])) for e in log.events)
        rows.extend((float(e[0]), str(e[1]), str(e[2])) for e in events)
        rows.sort(key=lambda r: r[0])
        self._cols(EVENTS, np.array([r[0] for r in rows]), rr.TextLog.columns(
            text=[r[2] for r in rows], level=[r[1] for r in rows]))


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


