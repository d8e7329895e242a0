"""Settled-flight and recovery figures of a run: wing rocking, recovery after the obstacles, start-up.

From a :class:`~sitl.runlog.RunLog` (and, for JSBSim runs over MAVLink, its ``roll_rad`` extra, which the plants
record at the aux rate), :func:`settling_report` gives per UAV:

- ``omega_cmd_p2p_rad_s`` and ``roll_p2p_deg``: peak-to-peak over the last ``window_s`` of the run;
- ``last_obstacle_passed_s``: the latest time at which a UAV is closest to an obstacle (the formation has then
  passed them all; None without obstacles);
- ``recovered_s``: from when on the mean formation error stays below ``tol_m`` (None if it does not end below);
- ``formation_error_at_m``: the mean formation error at the times asked for.

Units: seconds, metres, rad/s, degrees as the names say.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from sitl.metrics import settled_time

if TYPE_CHECKING:
    from sitl.run import RunLog
    from sitl.scenario import Scenario

#: The window of "settled flight" at the end of a run [s] and the formation-error tolerance of recovery [m].
SETTLED_WINDOW_S = 30.0
RECOVERED_TOL_M = 2.0


def settling_report(s: Scenario, log: RunLog, roll_rad: np.ndarray | None = None,
                    window_s: float = SETTLED_WINDOW_S, tol_m: float = RECOVERED_TOL_M,
                    at_s: tuple[float, ...] = ()) -> dict[str, Any]:
    """The figures of the module docstring (lists have one entry per UAV)."""
    k = log.ticks_done
    t = log.time_s[: k + 1]
    pos = log.position_m[: k + 1]
    err = np.hypot(*(pos - log.slot_m[: k + 1]).transpose(2, 0, 1))
    mean_err = err.mean(axis=1)
    last = t[:k] >= t[k] - window_s
    w = log.omega_cmd[:k][last]
    report: dict[str, Any] = {
        "window_s": window_s,
        "omega_cmd_p2p_rad_s": np.ptp(w, axis=0).tolist() if w.size else None,
        "roll_p2p_deg": None,
        "last_obstacle_passed_s": None,
        "recovered_s": settled_time(t, mean_err[:, None], tol_m),
        "recovered_tol_m": tol_m,
        "final_formation_error_max_m": float(err[-1].max()),
        "formation_error_at_m": {f"{a:g}": float(mean_err[min(np.searchsorted(t, a), k)]) for a in at_s},
    }
    if roll_rad is not None:
        r = roll_rad[: k + 1][t >= t[k] - window_s]
        report["roll_p2p_deg"] = np.degrees(np.nanmax(r, axis=0) - np.nanmin(r, axis=0)).tolist()
    obst = s.obstacles()
    if obst.m:
        dist = np.hypot(*(pos[:, :, None, :] - obst.centre_m[None, None]).transpose(3, 0, 1, 2))
        report["last_obstacle_passed_s"] = float(t[np.argmin(dist, axis=0)].max())
    return report
