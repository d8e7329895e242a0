"""Wall-time accounting for benchmarks: around a controller (which has no clock) and around whole JSBSim runs."""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from controller.agent import AgentController, AgentState, FormationController, StepOutput
from controller.qp import ExactQp, QpRows, QpSolution, QpSolver
from sitl.builders import build_controller
from sitl.metrics import summarize
from sitl.run import RunLog, run_scenario
from sitl.scenario import load_scenario


class TimedController:
    """Wraps any AgentController and adds up the wall time [s] of its ``step`` calls."""

    def __init__(self, inner: AgentController) -> None:
        self.inner = inner
        self.step_s = 0.0
        self.calls = 0

    def initial_state(self, *args: Any, **kwargs: Any) -> AgentState:
        return self.inner.initial_state(*args, **kwargs)

    def step(self, *args: Any, **kwargs: Any) -> tuple[AgentState, StepOutput]:
        t0 = time.perf_counter()
        out = self.inner.step(*args, **kwargs)
        self.step_s += time.perf_counter() - t0
        self.calls += 1
        return out


@dataclass(frozen=True)
class RecordedQp:
    """One call of a controller's QP: the nominal commands u_nom (N, 2), the rows, and which agents had to be
    relaxed (N,)."""

    u_nom: np.ndarray
    rows: QpRows
    relaxed: np.ndarray


class QpRecorder:
    """A QP solver that passes each call on to ``inner`` and keeps what it was asked (:class:`RecordedQp`)."""

    def __init__(self, inner: QpSolver) -> None:
        self.inner = inner
        self.calls: list[RecordedQp] = []

    def solve(self, u_nom: np.ndarray, rows: QpRows) -> QpSolution:
        sol = self.inner.solve(u_nom, rows)
        self.calls.append(RecordedQp(u_nom.copy(), rows, sol.infeasible.copy()))
        return sol


def record_qp_calls(scenario: Path, sets: list[str]) -> list[RecordedQp]:
    """Fly a scenario (``sets``: ``--set`` overrides) in one process with the exact QP and keep every QP call; a
    JSBSim scenario flies its fleet in the loop (no MAVLink).  The scenario's method must be one of the HOCBF-QP
    controllers."""
    s = load_scenario(scenario, sets)
    ctrl = build_controller(s)
    if not isinstance(ctrl, FormationController):
        raise ValueError(f"method {s.method!r} has no HOCBF QP to record")
    recorder = QpRecorder(ExactQp(ctrl.params.qp))
    ctrl = FormationController(ctrl.params, ctrl.offset_d_m, solver=recorder)
    if s.plant == "jsbsim":
        from sitl.fleet import FleetPlant, build_plants  # JSBSim only where asked for

        with FleetPlant(build_plants(s, range(1, s.n_uav + 1))) as plant:
            run_scenario(s, plant=plant, controller=ctrl)
    else:
        run_scenario(s, controller=ctrl)
    return recorder.calls


@dataclass(frozen=True)
class TimedRun:
    """A timed JSBSim run: real-time factors (whole run and, over MAVLink, the plants' loop), log, summary."""

    rtf_total: float
    rtf_loop: float
    log: RunLog
    summary: dict[str, Any]


def median_rtf(runs: list[tuple[float, float]]) -> tuple[float, float]:
    """Medians of repeated (total, loop) real-time factors."""
    return float(np.median([t for t, _ in runs])), float(np.median([lo for _, lo in runs]))


def time_jsbsim_only(scenario: Path, sets: list[str]) -> float:
    """Real-time factor of JSBSim alone: every UAV's flight model stepped at the physics rate for the scenario's
    duration, no autopilot, no controller (the limit of the JSBSim path)."""
    from sitl.fleet import build_plants

    s = load_scenario(scenario, sets)
    plants = build_plants(s, range(1, s.n_uav + 1))
    try:
        t0 = time.perf_counter()
        for p in plants:
            p.run_physics_only(round(s.duration_s / s.jsbsim.physics_dt_s))
        return s.duration_s / (time.perf_counter() - t0)
    finally:
        for p in plants:
            p.close()


def time_plant_only(scenario: Path, sets: list[str]) -> float:
    """Real-time factor of the plants alone: JSBSim and the Python autopilot under a constant (a, omega) = 0, no
    controller and no MAVLink."""
    from sitl.fleet import FleetPlant, build_plants

    s = load_scenario(scenario, sets)
    with FleetPlant(build_plants(s, range(1, s.n_uav + 1))) as plant:
        zero = np.zeros(s.n_uav)
        t0 = time.perf_counter()
        for _ in range(s.n_ticks):
            plant.step(zero, zero, s.control_dt_s)
        return s.duration_s / (time.perf_counter() - t0)


def time_bare_fleet(scenario: Path, sets: list[str]) -> TimedRun:
    """The JSBSim fleet, autopilots and controller in one loop (no MAVLink), timed."""
    from sitl.fleet import FleetPlant, build_plants  # JSBSim only where asked for

    s = load_scenario(scenario, sets)
    with FleetPlant(build_plants(s, range(1, s.n_uav + 1))) as plant:
        log = run_scenario(s, plant=plant)
    rtf = s.duration_s / log.wall_time_s
    return TimedRun(rtf, rtf, log, summarize(s, log, plant="jsbsim"))


def time_mavlink(scenario: Path, sets: list[str], grouping: tuple[int, int], ports: tuple[int, int]) -> TimedRun:
    """A MAVLink lockstep run with (plants, agents) per process and (plant, swarm) port bases, timed."""
    from sitl.mavlink_run import run_mavlink

    sets = [*sets, f"mavlink.plants_per_process={grouping[0]}", f"mavlink.agents_per_process={grouping[1]}",
            f"mavlink.plant_base_port={ports[0]}", f"mavlink.swarm_base_port={ports[1]}"]
    s = load_scenario(scenario, sets)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        flight = run_mavlink(s, scenario, sets, Path(tmp))
        total = time.perf_counter() - t0
    return TimedRun(s.duration_s / total, flight.extra["loop_real_time_factor"], flight.log,
                    summarize(s, flight.log, plant="jsbsim"))
