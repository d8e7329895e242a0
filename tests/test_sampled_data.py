"""Between control ticks: the bound on how far h = r - D falls below its sampled values holds on simulated
ticks at the worst inputs and disturbances, and in the closed loop of paper_5uav sampled ten times per tick."""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from controller.hocbf import HocbfParams, intersample_dip_bound_m

ROOT = Path(__file__).resolve().parent.parent
PARAMS = HocbfParams(d_s_m=2.0, k4=1.0, k5=2.0, k6=1.0, v_min_m_s=0.5, v_max_m_s=3.0, da_max_m_s2=0.5,
                     dw_max_rad_s=0.1)
A_MAX, W_MAX, DT_S = 6.0, 3.0, 0.05
#: Fine steps per tick of the reference simulation.
FINE = 400


def _bench():
    spec = importlib.util.spec_from_file_location("sampled_data", ROOT / "bench" / "sampled_data.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up by name
    spec.loader.exec_module(mod)
    return mod


def _fly(x: np.ndarray, u: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Unicycles x (n, 4) over one tick under held inputs u (n, 2) plus disturbances dist (FINE, n, 2) that vary
    within the tick (RK4 per fine step): positions (FINE + 1, n, 2)."""
    h = DT_S / FINE
    out = [x[:, :2].copy()]
    for k in range(FINE):
        def f(s, k=k):
            return np.stack([s[:, 2] * np.cos(s[:, 3]), s[:, 2] * np.sin(s[:, 3]),
                             u[:, 0] + dist[k, :, 0], u[:, 1] + dist[k, :, 1]], axis=1)
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(x[:, :2].copy())
    return np.stack(out)


def test_dip_bound_holds_on_worst_case_ticks():
    """Close pairs (r in [D_s, D_s + 1]) with inputs at the box corners, disturbances at the corners of their box
    switching sign mid-tick, speeds kept inside the bounds over the tick: the dip stays within M dt^2 / 8."""
    rng = np.random.default_rng(0)
    n = 4000
    r0 = rng.uniform(PARAMS.d_s_m, PARAMS.d_s_m + 1.0, n)
    ang = rng.uniform(-np.pi, np.pi, n)
    margin = (A_MAX + PARAMS.da_max_m_s2) * DT_S
    v = rng.uniform(PARAMS.v_min_m_s + margin, PARAMS.v_max_m_s - margin, (2, n))
    v[:, rng.random(n) < 0.5] = PARAMS.v_max_m_s - margin  # fastest pairs bend h the most
    x_i = np.column_stack([np.zeros((n, 2)), v[0], rng.uniform(-np.pi, np.pi, n)])
    x_j = np.column_stack([r0 * np.cos(ang), r0 * np.sin(ang), v[1], rng.uniform(-np.pi, np.pi, n)])
    corner = np.array([A_MAX, W_MAX]) * rng.choice([-1.0, 1.0], (2, n, 2))
    flip = rng.integers(0, FINE, n)
    sign = np.where(np.arange(FINE)[:, None] < flip[None, :], 1.0, -1.0)[..., None]
    d_box = np.array([PARAMS.da_max_m_s2, PARAMS.dw_max_rad_s])
    p_i = _fly(x_i, corner[0], sign * d_box * rng.choice([-1.0, 1.0], (n, 2)))
    p_j = _fly(x_j, corner[1], sign * d_box * rng.choice([-1.0, 1.0], (n, 2)))
    r = np.hypot(*(p_i - p_j).transpose(2, 0, 1))
    dip = np.minimum(r[0], r[-1]) - r.min(axis=0)
    r_floor = r.min(axis=0)
    bound = np.array([intersample_dip_bound_m(DT_S, PARAMS, A_MAX, W_MAX, rf, 2) for rf in r_floor])
    assert np.all(dip <= bound + 1e-12)
    # the bound is within an order of magnitude of the worst dip: it says something
    assert dip.max() > 0.1 * bound[np.argmax(dip)]


def test_dip_bound_by_hand():
    """M = (2 v_max)^2 / r + 2 sqrt((a_max + da)^2 + v_max^2 (omega_max + dw)^2), dip <= M dt^2 / 8."""
    m = 36.0 / 2.0 + 2.0 * np.hypot(6.5, 3.0 * 3.1)
    assert intersample_dip_bound_m(DT_S, PARAMS, A_MAX, W_MAX, 2.0, 2) == pytest.approx(m * DT_S**2 / 8, rel=1e-12)
    assert intersample_dip_bound_m(DT_S, PARAMS, A_MAX, W_MAX, 2.0, 2) == pytest.approx(0.0127, abs=1e-4)


@pytest.mark.integration  # flies 40 s of paper_5uav, ten pieces a tick
def test_paper_run_between_ticks(paper_scenario):
    """paper_5uav, 40 s through the first obstacle, sampled ten times per tick: the barriers' dips between ticks
    stay within the bound, the fine-sampled separation and clearance stay safe, and psi_bar_1 of the pairs in
    sensing range stays positive between ticks too."""
    bench = _bench()
    s = dataclasses.replace(paper_scenario, duration_s=40.0)
    st = bench.intersample_stats(s, pieces=10)
    assert st.pair_dip_m <= st.pair_bound_m and st.obstacle_dip_m <= st.obstacle_bound_m
    assert st.min_separation_fine_m >= s.safety.d_s_m and st.min_clearance_fine_m >= 0.0
    assert st.min_psi_bar_fine > 0.0
    # the fine samples really lie between the ticks: they find the dips the ticks miss
    assert st.pair_dip_m > 0.0 and st.obstacle_dip_m > 0.0
    assert st.min_separation_fine_m <= st.min_separation_ticks_m
