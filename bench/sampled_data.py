"""Sampled-data margin: how far the barriers fall between control ticks, measured over the Monte Carlo campaigns.

The rows hold at the samples; between two ticks the commands are held while the state moves on.  This flies
each run with the kinematic plant cut into ``--pieces`` equal parts per tick (the same RK4 integrator, the
commands held over the whole tick) and compares, per run:

* h = r - D for every UAV pair and UAV-obstacle pair: the largest dip of h between two ticks below the smaller of
  its two sampled values, against the bound M dt^2 / 8 of ``controller.hocbf.intersample_dip_bound_m`` taken at
  r = D (the largest value it has inside the safe set);
* the smallest separation and clearance over the fine samples against those over the ticks;
* the smallest psi_bar_1 (the barrier the rows keep) of the pairs within the sensing radius, over the ticks and
  over the fine samples.

    python bench/sampled_data.py [--seeds 20] [--pieces 10] [--only paper_random,...]

Campaigns are the kinematic ones of ``bench/monte_carlo.py`` (its settings, the scenario's seeds + 0..N-1),
flown with the proposed method.  Prints one Markdown table.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aircraft.kinematic import UnicyclePlant
from controller.hocbf import barrier_geometry, intersample_dip_bound_m, psi_bar_1
from sitl.builders import disturbance_model, hocbf_params
from sitl.run import run_scenario
from sitl.scenario import Scenario

ROOT = Path(__file__).resolve().parent.parent

#: Parts each control tick is cut into for the fine samples.
DEFAULT_PIECES = 10
DEFAULT_SEEDS = 20
#: Which campaigns of bench/monte_carlo.py fly the kinematic plant.
KINEMATIC_CAMPAIGNS = ("paper_random", "paper_adversarial_faults")


class SubsampledPlant(UnicyclePlant):
    """The kinematic plant, each step cut into ``pieces`` equal parts whose states are kept in ``track``
    (one array (pieces + 1, N, 4) per step: north, east, speed, course)."""

    def __init__(self, initial: np.ndarray, disturbance, pieces: int, substeps: int = 1) -> None:
        super().__init__(initial, disturbance, substeps=substeps)
        self.pieces = int(pieces)
        self.track: list[np.ndarray] = []

    def step(self, a_cmd_m_s2: np.ndarray, omega_cmd_rad_s: np.ndarray, dt_s: float) -> None:
        states = [self.state().as_array()]
        for _ in range(self.pieces):
            super().step(a_cmd_m_s2, omega_cmd_rad_s, dt_s / self.pieces)
            states.append(self.state().as_array())
        self.track.append(np.stack(states))


@dataclass(frozen=True)
class IntersampleStats:
    """Figures of one run (see the module docstring); distances [m]."""

    pair_dip_m: float
    pair_bound_m: float
    obstacle_dip_m: float
    obstacle_bound_m: float
    min_separation_ticks_m: float
    min_separation_fine_m: float
    min_clearance_ticks_m: float
    min_clearance_fine_m: float
    min_psi_bar_ticks: float
    min_psi_bar_fine: float


def _dip(h: np.ndarray) -> float:
    """Largest fall of h (T, P + 1, ...) inside a tick below the smaller of the tick's two end values."""
    ends = np.minimum(h[:, 0], h[:, -1])
    return float(np.max(ends - h.min(axis=1), initial=0.0))


def intersample_stats(s: Scenario, pieces: int = DEFAULT_PIECES) -> IntersampleStats:
    """Fly ``s`` (kinematic plant) with fine samples and measure the barriers between ticks."""
    plant = SubsampledPlant(s.initial_state(), disturbance_model(s), pieces, s.kinematic.substeps)
    run_scenario(s, plant=plant)
    track = np.stack(plant.track)  # (T, P + 1, N, 4)
    pos = track[..., :2]
    n = pos.shape[2]
    iu, ju = np.triu_indices(n, 1)
    d = pos[:, :, iu] - pos[:, :, ju]
    h_pair = np.hypot(d[..., 0], d[..., 1]) - s.safety.d_s_m  # (T, P + 1, pairs)
    obst = s.obstacles()
    dc = pos[:, :, :, None, :] - obst.centre_m[None, None, None]
    h_obst = np.hypot(dc[..., 0], dc[..., 1]) - obst.safe_radius_m  # (T, P + 1, N, M)
    hp = hocbf_params(s)
    b = s.bounds
    flat = track.reshape(-1, n, 4)
    p_o = np.repeat(flat[:, None, :, :2], n, axis=1).reshape(-1, n, 2)
    v_o = np.repeat(flat[:, None, :, 2], n, axis=1).reshape(-1, n)
    th_o = np.repeat(flat[:, None, :, 3], n, axis=1).reshape(-1, n)
    geo = barrier_geometry(flat[..., :2].reshape(-1, 2), flat[..., 2].reshape(-1), flat[..., 3].reshape(-1), p_o,
                           v_o, th_o, hp.d_s_m)
    psi = psi_bar_1(geo, flat[..., 2].reshape(-1), v_o, hp.k4).reshape(track.shape[0], pieces + 1, n, n)
    r = (geo.h + hp.d_s_m).reshape(psi.shape)
    sensed = (r < s.safety.sensing_radius_m) & ~np.eye(n, dtype=bool)
    psi = np.where(sensed, psi, np.inf)
    return IntersampleStats(
        pair_dip_m=_dip(h_pair),
        pair_bound_m=intersample_dip_bound_m(s.control_dt_s, hp, b.a_max_m_s2, b.omega_max_rad_s, hp.d_s_m, 2),
        obstacle_dip_m=_dip(h_obst) if obst.m else 0.0,
        obstacle_bound_m=(intersample_dip_bound_m(s.control_dt_s, hp, b.a_max_m_s2, b.omega_max_rad_s,
                                                  float(obst.safe_radius_m.min()), 1) if obst.m else 0.0),
        min_separation_ticks_m=float(h_pair[:, 0].min() + s.safety.d_s_m),
        min_separation_fine_m=float(h_pair.min() + s.safety.d_s_m),
        min_clearance_ticks_m=float(h_obst[:, 0].min()) if obst.m else float("inf"),
        min_clearance_fine_m=float(h_obst.min()) if obst.m else float("inf"),
        min_psi_bar_ticks=float(psi[:, 0].min()),
        min_psi_bar_fine=float(psi.min()),
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=DEFAULT_SEEDS)
    ap.add_argument("--pieces", type=int, default=DEFAULT_PIECES)
    ap.add_argument("--only", default=",".join(KINEMATIC_CAMPAIGNS))
    args = ap.parse_args(argv)
    from monte_carlo import CAMPAIGNS  # beside this script (its folder is first on the path when run)

    from sitl.generate import scenario_from_dict
    from sitl.sweep import plan

    wanted = [c for c in CAMPAIGNS if c.name in args.only.split(",") and c.name in KINEMATIC_CAMPAIGNS]
    print("| campaign | runs | worst pair dip / bound [m] | worst obstacle dip / bound [m] | "
          "min separation ticks / fine [m] | min clearance ticks / fine [m] | min psi_bar_1 ticks / fine |")
    print("|---|---|---|---|---|---|---|")
    for c in wanted:
        specs = plan(ROOT / c.scenario, args.seeds, [*c.settings, "method=robust_hocbf"])
        stats = [intersample_stats(scenario_from_dict(spec.table), args.pieces) for spec in specs]
        def low(field: str) -> float:
            return min(getattr(x, field) for x in stats)  # noqa: B023 (used within the iteration)

        pd = max(x.pair_dip_m for x in stats)
        od = max(x.obstacle_dip_m for x in stats)
        print(f"| {c.name} | {len(stats)} | {pd:.5f} / {stats[0].pair_bound_m:.5f} | "
              f"{od:.5f} / {stats[0].obstacle_bound_m:.5f} | "
              f"{low('min_separation_ticks_m'):.4f} / {low('min_separation_fine_m'):.4f} | "
              f"{low('min_clearance_ticks_m'):.4f} / {low('min_clearance_fine_m'):.4f} | "
              f"{low('min_psi_bar_ticks'):.4f} / {low('min_psi_bar_fine'):.4f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
