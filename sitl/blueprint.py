"""The stored blueprint of a recording: how the Rerun viewer lays out a run when it opens the ``.rrd``."""

from __future__ import annotations

import numpy as np
import rerun.blueprint as rrb

from sitl.entities import EVENTS, EXTRA_PREFIX, PLOT_PATHS, TIMELINE, WORLD
from sitl.runfile import RunContext
from sitl.runlog import RunLog


def blueprint(ctx: RunContext, log: RunLog, pos: np.ndarray, eye_height_factor: float) -> rrb.Blueprint:
    """The stored layout: the world from above (north up) with the events below it, and tabs of plots: Safety,
    Inputs, Tracking, QP and Plant (disturbance and the plant extras)."""
    pts = pos.reshape(-1, 2)
    if ctx.obstacle_centre_m.shape[0]:
        pts = np.vstack([pts, ctx.obstacle_centre_m])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = (lo + hi) / 2.0
    extent = float(max(hi - lo)) if pts.size else 1.0
    eye = rrb.EyeControls3D(
        position=(float(centre[0]), float(centre[1]), -eye_height_factor * max(extent, 1.0)),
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
    if log.plottable_extras():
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
