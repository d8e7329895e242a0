"""Exact head-on geometry (D = +-pi, where sgn(D) flips): two UAVs flying straight at each other and a UAV
aimed straight at an obstacle stay safe, with and without disturbance."""

from __future__ import annotations

import numpy as np
import pytest

from aircraft.disturbance import Disturbance, NoDisturbance, SinusoidDisturbance
from aircraft.kinematic import UnicyclePlant
from controller.agent import ControllerParams, FormationController
from controller.hocbf import HocbfParams, barrier_geometry
from controller.neighbours import Obstacles, sense_uavs
from controller.nominal import NominalParams
from controller.observer import ObserverParams
from controller.qp import ExactQp, QpParams

HOCBF = HocbfParams(d_s_m=2.0, k4=1.0, k5=2.0, k6=1.0, v_min_m_s=0.5, v_max_m_s=3.0,
                    da_max_m_s2=0.5, dw_max_rad_s=0.1)
QP = QpParams(a_max_m_s2=6.0, omega_max_rad_s=3.0)
DT_S = 0.05
SENSING_M = 15.0


class WorstCase(Disturbance):
    """Constant disturbance at a corner of the bound box: speeds up and turns right."""

    a_amp, omega_amp = 0.5, 0.1

    def __call__(self, t_s, state):
        n = state.shape[0]
        return np.full(n, self.a_amp), np.full(n, self.omega_amp)


DISTURBANCES = {
    "none": NoDisturbance(),
    "sinusoid": SinusoidDisturbance(0.5, 0.1),
    "worst_corner": WorstCase(),
}


def filter_only(initial: np.ndarray, obstacles: Obstacles, dist: Disturbance, duration_s: float):
    """Fly u_nom = 0 (straight on) through the safety filter alone; returns positions (T, N, 2)."""
    ctrl = FormationController(
        ControllerParams(ObserverParams(), NominalParams(), HOCBF, QP, SENSING_M), np.zeros((len(initial), 2))
    )
    qp = ExactQp(QP)
    plant = UnicyclePlant(initial, dist)
    out, geo_log = [], []
    for _ in range(int(duration_s / DT_S)):
        st = plant.state()
        pos = st.position_m()
        out.append(pos)
        sensed = sense_uavs(pos, st.speed_m_s, st.course_rad, SENSING_M)
        rows = ctrl.rows(pos, st.speed_m_s, st.course_rad, sensed, obstacles)
        u = qp.solve(np.zeros((len(initial), 2)), rows).u
        geo_log.append(rows)
        plant.step(u[:, 0], u[:, 1], DT_S)
    return np.array(out), geo_log


NO_OBSTACLES = Obstacles(np.zeros((0, 2)), np.zeros(0))


@pytest.mark.parametrize("dist", list(DISTURBANCES))
def test_two_uavs_flying_straight_at_each_other(dist):
    # on one line: UAV 1 heading north, UAV 2 heading south, 30 m apart
    initial = np.array([[0.0, 0.0, 2.0, 0.0], [30.0, 0.0, 2.0, np.pi]])
    geo = barrier_geometry(initial[:1, :2], initial[:1, 2], initial[:1, 3], initial[None, 1:, :2],
                           initial[None, 1:, 2], initial[None, 1:, 3], 2.0)
    assert geo.d_i[0, 0] == np.pi and geo.d_o[0, 0] == np.pi  # exactly head-on, on the +pi side
    pos, _ = filter_only(initial, NO_OBSTACLES, DISTURBANCES[dist], 30.0)
    sep = np.hypot(*(pos[:, 0] - pos[:, 1]).T)
    assert sep.min() >= HOCBF.d_s_m
    # they got past each other or turned away: not stuck closing in
    assert sep[-1] > sep.min()


@pytest.mark.parametrize("dist", list(DISTURBANCES))
def test_uav_aimed_straight_at_an_obstacle(dist):
    obstacles = Obstacles(np.array([[20.0, 0.0]]), np.array([3.0]))
    initial = np.array([[0.0, 0.0, 2.5, 0.0]])
    pos, _ = filter_only(initial, obstacles, DISTURBANCES[dist], 30.0)
    clear = np.hypot(*(pos[:, 0] - obstacles.centre_m[0]).T) - 3.0
    assert clear.min() >= 0.0
