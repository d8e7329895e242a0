"""What a recording is made of, by name: the ``.rrd`` entity paths other tools rely on (DESIGN section 5), the
timeline, and the colours of the UAVs, the leader and the bounds (shared by the recording and the figures)."""

from __future__ import annotations

#: Rerun application id of every recording of this stack.
APPLICATION_ID = "formation-sitl"
#: The timeline (duration, seconds).
TIMELINE = "sim_time"

WORLD = "/world"
OBSTACLES = "/world/obstacles"
LEADER = "/world/leader"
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
