"""What a recording is made of, by name: the ``.rrd`` entity paths other tools rely on (DESIGN section 5), the
timeline, and the colours of the UAVs, the leader and the bounds (shared by the recording and the figures)."""

from __future__ import annotations

from dataclasses import dataclass

#: Rerun application id of every recording of this stack.
APPLICATION_ID = "formation-sitl"
#: The timeline (duration, seconds).
TIMELINE = "sim_time"

WORLD = "/world"
OBSTACLES = "/world/obstacles"
LEADER = "/world/leader"
#: Above this many UAVs a run is recorded in bulk (:class:`RecorderOptions`, ``sitl.runfile.save_run_npz``).
BULK_MIN_UAVS = 32
#: A swarm too large for an entity per UAV, as one point cloud (``sitl.recorder.RecorderOptions.per_uav_max``).
SWARM = "/world/swarm"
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

    A swarm of more than ``per_uav_max`` UAVs is recorded in bulk, so that the viewer stays readable and the file
    small: the world shows it as one point cloud ``/world/swarm`` (with ``heading`` arrows and ``slots``), and
    per-UAV entities (labels, trail, safety circle) only for the UAVs an event names (a collision, an infeasible QP,
    a speed or input fault); each per-UAV plot holds the min, mean and max over the swarm instead of N series.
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
    per_uav_max: int = BULK_MIN_UAVS
