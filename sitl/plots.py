"""Static PNG figures of a run, like the paper's: trajectories with obstacles and safety circles, min distance with
D_s, speeds with bounds, inputs with bounds, observer errors, formation error.

Built on :class:`matplotlib.figure.Figure` with the Agg canvas directly: nothing global (pyplot state, the backend)
is touched, at import time or later, and matplotlib is imported only when a figure is drawn.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sitl.entities import UAV_COLOURS
from sitl.outputs import write_atomic
from sitl.run import RunLog
from sitl.runfile import RUNLOG_NAME, RunContext, load_run_npz
from sitl.safety import safety_trace

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

logger = logging.getLogger(__name__)

#: Output resolution [dots per inch] and sizes [inch].
DPI = 130
SIZE_MAP_IN = (7.5, 7.5)
SIZE_PANEL_IN = (8.0, 3.0)
#: Formation snapshots on the trajectory figure: this many instants, evenly spread over the run.
N_SNAPSHOTS = 6
#: Subfolder of a run folder that receives the figures.
FIGURES_DIR = "figures"
BOUND_STYLE = {"color": "tab:red", "linestyle": "--", "linewidth": 1.2}
LEADER_STYLE = {"color": "black", "linestyle": ":", "linewidth": 1.5}
#: Upper end of the clearance axis [m] (far from every obstacle is not interesting) and the pad below its minimum.
CLEARANCE_VIEW_M = 10.0
CLEARANCE_PAD_M = 0.5
#: Floor of the log-scale observer error axes (errors below are shown at the floor).
LOG_FLOOR = 1e-6


def _rgb(i: int) -> tuple[float, float, float]:
    c = UAV_COLOURS[i % len(UAV_COLOURS)]
    return (c[0] / 255.0, c[1] / 255.0, c[2] / 255.0)


def _figure(size_in: tuple[float, float], rows: int = 1) -> tuple[Figure, list[Axes]]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size_in[0], size_in[1] * rows), dpi=DPI, layout="constrained")
    axes = fig.subplots(rows, 1, sharex=rows > 1, squeeze=False)[:, 0]
    return fig, list(axes)


def _save(fig: Figure, path: Path) -> Path:
    """PNG via the Agg canvas, written to a temporary name and renamed."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    return write_atomic(path, lambda fh: fig.savefig(fh, format="png"))


def _circle(ax: Axes, centre_ne: np.ndarray, radius: float, **style: object) -> None:
    ang = np.linspace(0.0, 2.0 * math.pi, 100)
    ax.plot(centre_ne[1] + radius * np.sin(ang), centre_ne[0] + radius * np.cos(ang), **style)


def trajectories(ctx: RunContext, log: RunLog) -> Figure:
    """Map (east right, north up): leader, each UAV's path, formation snapshots with D_s / 2 circles, obstacles."""
    k = log.ticks_done
    pos, lead = log.position_m[: k + 1], log.leader[: k + 1]
    fig, (ax,) = _figure(SIZE_MAP_IN)
    ax.plot(lead[:, 1], lead[:, 0], label="leader", **LEADER_STYLE)
    for j in range(ctx.obstacle_centre_m.shape[0]):
        c = ctx.obstacle_centre_m[j]
        ang = np.linspace(0.0, 2.0 * math.pi, 100)
        r = ctx.obstacle_radius_m[j]
        ax.fill(c[1] + r * np.sin(ang), c[0] + r * np.cos(ang), color="0.55", zorder=1,
                label="obstacle" if j == 0 else None)
        _circle(ax, c, float(ctx.obstacle_safe_radius_m[j]), color="tab:red", linewidth=1.0, linestyle="--",
                label="safe radius D_sO" if j == 0 else None)
    snaps = np.unique(np.linspace(0, k, N_SNAPSHOTS).round().astype(int))
    for i, uid in enumerate(ctx.uav_ids):
        col = _rgb(i)
        ax.plot(pos[:, i, 1], pos[:, i, 0], color=col, linewidth=1.2, label=f"uav {uid}")
        ax.plot(pos[0, i, 1], pos[0, i, 0], "o", color=col, markersize=4)
        for s in snaps:
            ax.plot(pos[s, i, 1], pos[s, i, 0], "^", color=col, markersize=5)
            _circle(ax, pos[s, i], ctx.d_s_m / 2.0, color=col, linewidth=0.6, alpha=0.7)
    for s in snaps:
        ax.plot(lead[s, 1], lead[s, 0], "k*", markersize=7)
        ax.annotate(f"{log.time_s[s]:.0f} s", (lead[s, 1], lead[s, 0]), textcoords="offset points",
                    xytext=(6, 4), fontsize=7)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_title(f"{ctx.scenario} ({ctx.method}): trajectories; circles of radius D_s/2 = {ctx.d_s_m / 2:g} m "
                 "at the marked times", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    return fig


def distances(ctx: RunContext, log: RunLog) -> Figure:
    """Min pairwise separation with D_s, and min obstacle clearance with 0, over time."""
    k = log.ticks_done
    t, pos = log.time_s[: k + 1], log.position_m[: k + 1]
    rows = 1 + int(ctx.obstacle_centre_m.shape[0] > 0)
    fig, axes = _figure(SIZE_PANEL_IN, rows)
    ax = axes[0]
    safety = safety_trace(log, ctx.d_s_m, ctx.obstacle_centre_m, ctx.obstacle_safe_radius_m)
    if pos.shape[1] > 1:
        min_sep = safety.min_separation_m
        ax.plot(t, min_sep, color="black", label=f"min separation (min {min_sep.min():.3f} m)")
    ax.axhline(ctx.d_s_m, label=f"D_s = {ctx.d_s_m:g} m", **BOUND_STYLE)
    ax.set_ylabel("distance [m]")
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    if rows > 1:
        clear = safety.clearance_m
        for i, uid in enumerate(ctx.uav_ids):
            axes[1].plot(t, clear[:, i], color=_rgb(i), linewidth=1.0, label=f"uav {uid}")
        axes[1].axhline(0.0, label="0 (safe radius)", **BOUND_STYLE)
        axes[1].set_ylim(min(0.0, float(clear.min())) - CLEARANCE_PAD_M, CLEARANCE_VIEW_M)
        axes[1].set_ylabel("|p - p_O| - D_sO [m]")
        axes[1].set_title(f"obstacle clearance (min {clear.min():.3f} m)", fontsize=9)
        axes[1].legend(fontsize=7, ncol=3)
        axes[1].grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    return fig


def speeds(ctx: RunContext, log: RunLog) -> Figure:
    """Speed of each UAV and of the leader with [v_min, v_max]."""
    k = log.ticks_done
    t = log.time_s[: k + 1]
    fig, (ax,) = _figure(SIZE_PANEL_IN)
    ax.plot(t, log.leader[: k + 1, 2], label="leader", **LEADER_STYLE)
    for i, uid in enumerate(ctx.uav_ids):
        ax.plot(t, log.speed_m_s[: k + 1, i], color=_rgb(i), linewidth=1.0, label=f"uav {uid}")
    ax.axhline(ctx.v_min_m_s, label="v_min, v_max", **BOUND_STYLE)
    ax.axhline(ctx.v_max_m_s, **BOUND_STYLE)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("speed [m/s]")
    ax.legend(fontsize=7, ncol=4)
    ax.grid(True, alpha=0.3)
    return fig


def inputs(ctx: RunContext, log: RunLog) -> Figure:
    """Commanded a and omega of each UAV with their bounds."""
    k = log.ticks_done
    t = log.time_s[:k]
    fig, axes = _figure(SIZE_PANEL_IN, 2)
    for ax, data, bound, label in ((axes[0], log.a_cmd, ctx.a_max_m_s2, "a [m/s²]"),
                                   (axes[1], log.omega_cmd, ctx.omega_max_rad_s, "omega [rad/s]")):
        for i, uid in enumerate(ctx.uav_ids):
            ax.plot(t, data[:k, i], color=_rgb(i), linewidth=0.8, label=f"uav {uid}")
        ax.axhline(bound, label="bounds", **BOUND_STYLE)
        ax.axhline(-bound, **BOUND_STYLE)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7, ncol=6)
    axes[-1].set_xlabel("time [s]")
    return fig


def observer_errors(ctx: RunContext, log: RunLog) -> Figure:
    """Leader-estimate errors (position, speed, course) of each follower, log scale, with the convergence tolerance."""
    k = log.ticks_done
    t = log.time_s[:k]
    fig, axes = _figure(SIZE_PANEL_IN, 3)
    for ax, data, label in ((axes[0], log.obs_err_pos_m, "position [m]"),
                            (axes[1], log.obs_err_speed_m_s, "speed [m/s]"),
                            (axes[2], log.obs_err_course_rad, "course [rad]")):
        for i, uid in enumerate(ctx.uav_ids):
            ax.semilogy(t, np.maximum(data[:k, i], LOG_FLOOR), color=_rgb(i), linewidth=0.8, label=f"uav {uid}")
        ax.axhline(ctx.observer_tol, label="tolerance", **BOUND_STYLE)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7, ncol=6)
    axes[0].set_title(f"observer errors |estimate - leader| (values below {LOG_FLOOR:g} drawn at it)", fontsize=9)
    axes[-1].set_xlabel("time [s]")
    return fig


def formation_error(ctx: RunContext, log: RunLog) -> Figure:
    """|p_i - slot_i| of each UAV over time."""
    k = log.ticks_done
    t = log.time_s[: k + 1]
    err = np.hypot(*(log.position_m[: k + 1] - log.slot_m[: k + 1]).transpose(2, 0, 1))
    fig, (ax,) = _figure(SIZE_PANEL_IN)
    for i, uid in enumerate(ctx.uav_ids):
        ax.plot(t, err[:, i], color=_rgb(i), linewidth=1.0, label=f"uav {uid}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("formation error [m]")
    ax.legend(fontsize=7, ncol=5)
    ax.grid(True, alpha=0.3)
    return fig


#: File stem -> figure builder.
FIGURES = {
    "trajectories": trajectories,
    "min_distance": distances,
    "speeds": speeds,
    "inputs": inputs,
    "observer_errors": observer_errors,
    "formation_error": formation_error,
}


def write_figures(ctx: RunContext, log: RunLog, out_dir: Path) -> list[Path]:
    """Draw every figure of :data:`FIGURES` into ``out_dir/<name>.png``; returns the paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, build in FIGURES.items():
        written.append(_save(build(ctx, log), out_dir / f"{name}.png"))
    logger.info("wrote %d figures to %s", len(written), out_dir)
    return written


def plot_run_dir(run_dir: Path, out_dir: Path | None = None) -> list[Path]:
    """Figures of a run folder (it needs the ``runlog.npz`` that ``sitl run`` writes beside summary.json)."""
    npz = Path(run_dir) / RUNLOG_NAME
    if not npz.is_file():
        raise FileNotFoundError(f"{npz}: no run data (was the run made with --no-record?)")
    ctx, log = load_run_npz(npz)
    return write_figures(ctx, log, Path(out_dir) if out_dir else Path(run_dir) / FIGURES_DIR)
