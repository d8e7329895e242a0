"""The Rerun recording a run writes (issue 6): sound file, exact positions, DESIGN section 5 paths, interrupted runs,
figures.  Runs use shortened copies of the paper scenario, written to a temporary folder."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import ChunkStore, RrdReader

from sitl.recorder import record_run
from sitl.run import run_scenario
from sitl.runfile import RECORDING_NAME, RUNLOG_NAME, load_run_npz
from sitl.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper_5uav.toml"
#: Long enough to pass the first obstacle (clearance is then a real minimum, not the start).
SHORT_DURATION_S = 40.0
#: Tolerance of the recomputed metrics [m] (the acceptance figure of issue 6).
METRIC_TOL_M = 1e-6
#: Float32 Points3D against the float64 positions [m].
FLOAT32_TOL_M = 1e-4
#: Subprocess time limits [s].
RUN_TIMEOUT_S = 120
RERUN_CLI = Path(sys.executable).with_name("rerun")
#: Ticks into a run before the interrupt (the progress line that triggers it).
INTERRUPT_AT = "25%"
EXIT_INTERRUPTED = 130


def _scenario_copy(folder: Path, duration_s: float | None) -> Path:
    """The paper scenario, its duration replaced (None keeps it)."""
    text = PAPER.read_text(encoding="utf-8")
    if duration_s is not None:
        text, n = re.subn(r"(?m)^duration_s\s*=.*$", f"duration_s = {duration_s}", text)
        assert n == 1
    path = folder / "scenario.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _sitl(*args: str) -> list[str]:
    return [sys.executable, "-m", "sitl.cli", *args]


def _verify(rrd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(RERUN_CLI), "rrd", "verify", str(rrd)], capture_output=True, text=True,
                          timeout=RUN_TIMEOUT_S, check=False)


def _store(rrd: Path) -> ChunkStore:
    return RrdReader(str(rrd)).stream().collect()


def _uav_positions(rrd: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """From the file: sim_time (T+1,), exact positions (T+1, N, 2) float64, Points3D positions (T+1, N, 3)."""
    store = _store(rrd)
    paths = sorted((p for p in store.schema().entity_paths() if re.fullmatch(r"/world/uav/\d+", p)),
                   key=lambda p: int(p.rsplit("/", 1)[1]))
    times, exact, points = [], [], []
    for path in paths:
        t, ne, xyz = [], [], []
        for chunk in store.stream().filter(content=path):
            if chunk.is_static or chunk.entity_path != path:
                continue
            rb = chunk.to_record_batch()
            t.append(rb.column("sim_time").cast("int64").to_numpy())
            ne.append(np.stack([np.asarray(v, dtype=float) for v in rb.column("position_ned_m").to_pylist()]))
            xyz.append(np.stack([np.asarray(v[0], dtype=float) for v in rb.column("Points3D:positions").to_pylist()]))
        order = np.argsort(np.concatenate(t), kind="stable")
        times.append(np.concatenate(t)[order] * 1e-9)
        exact.append(np.concatenate(ne)[order])
        points.append(np.concatenate(xyz)[order])
    for t in times:
        assert np.all(np.diff(t) > 0)  # one row per tick, no stray (unwritten) rows
        np.testing.assert_array_equal(t, times[0])
    return times[0], np.stack(exact, axis=1), np.stack(points, axis=1)


def _event_texts(rrd: Path) -> list[str]:
    """Every TextLog body on /events (each row holds a list of one text)."""
    chunks = [c for c in _store(rrd).stream().filter(content="/events") if not c.is_static]
    return [text for c in chunks for row in c.to_record_batch().column("TextLog:text").to_pylist() for text in row]


def _min_separation(pos: np.ndarray) -> float:
    n = pos.shape[1]
    return min(float(np.min(np.linalg.norm(pos[:, i] - pos[:, j], axis=1)))
               for i in range(n) for j in range(i + 1, n))


def _min_clearance(pos: np.ndarray, centres: np.ndarray, safe_radius: np.ndarray) -> float:
    return min(float(np.min(np.linalg.norm(pos - c[None, None, :], axis=2) - r))
               for c, r in zip(centres, safe_radius, strict=True))


@pytest.fixture(scope="module")
def short_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``sitl run`` of the shortened paper scenario with --plots; returns the run folder."""
    folder = tmp_path_factory.mktemp("rec")
    scenario = _scenario_copy(folder, SHORT_DURATION_S)
    out = folder / "run"
    proc = subprocess.run(_sitl("run", str(scenario), "--out", str(out), "--quiet", "--plots"),
                          cwd=ROOT, capture_output=True, text=True, timeout=RUN_TIMEOUT_S, check=False)
    assert proc.returncode == 0, proc.stderr
    return out


def test_rerun_verify_accepts_the_recording(short_run: Path) -> None:
    res = _verify(short_run / RECORDING_NAME)
    assert res.returncode == 0, res.stdout + res.stderr


def test_recorded_positions_reproduce_summary_metrics(short_run: Path) -> None:
    summary = json.loads((short_run / "summary.json").read_text(encoding="utf-8"))
    t, pos, points = _uav_positions(short_run / RECORDING_NAME)
    s = load_scenario(short_run.parent / "scenario.toml")
    assert pos.shape == (s.n_ticks + 1, s.n_uav, 2)  # one point per tick, the end state included
    np.testing.assert_allclose(t, np.arange(s.n_ticks + 1) * s.control_dt_s, atol=1e-9)
    obst = s.obstacles()
    assert abs(_min_separation(pos) - summary["min_separation_m"]) <= METRIC_TOL_M
    assert abs(_min_clearance(pos, obst.centre_m, obst.safe_radius_m)
               - summary["min_obstacle_clearance_m"]) <= METRIC_TOL_M
    np.testing.assert_allclose(points[..., :2], pos, atol=FLOAT32_TOL_M)  # what the viewer draws
    np.testing.assert_array_equal(points[..., 2], 0.0)  # planar plant: z (down) = 0


def test_design_section5_entity_paths_and_blueprint(short_run: Path) -> None:
    rrd = short_run / RECORDING_NAME
    reader = RrdReader(str(rrd))
    assert [b.kind for b in reader.blueprints()] == ["blueprint"]
    store = reader.stream().collect()
    paths = set(store.schema().entity_paths())
    s = load_scenario(short_run.parent / "scenario.toml")
    required = {"/world", "/world/leader", "/world/obstacles", "/events"}
    for u in s.uav:
        required |= {f"/world/uav/{u.id}", f"/world/uav/{u.id}/heading", f"/world/uav/{u.id}/trail",
                     f"/world/uav/{u.id}/safety_circle", f"/world/uav/{u.id}/slot"}
    required |= {
        "/plots/separation/min_m", "/plots/separation/d_s_m",
        "/plots/obstacle_clearance/min_m",
        "/plots/speed/uav_m_s", "/plots/speed/bounds_m_s",
        "/plots/a/commanded_m_s2", "/plots/a/nominal_m_s2", "/plots/a/achieved_m_s2", "/plots/a/bounds_m_s2",
        "/plots/omega/commanded_rad_s", "/plots/omega/nominal_rad_s", "/plots/omega/achieved_rad_s",
        "/plots/omega/bounds_rad_s",
        "/plots/formation_error/uav_m",
        "/plots/observer_error/position_m", "/plots/observer_error/speed_m_s", "/plots/observer_error/course_rad",
        "/plots/qp/slack", "/plots/qp/active_rows", "/plots/qp/solve_us_per_agent",
    }
    assert required <= paths, sorted(required - paths)
    summary = store.summary()
    assert "/world/obstacles rows=1 static=True" in summary
    assert "ViewCoordinates" in summary
    arrows = [c for c in store.stream().filter(content=f"/world/uav/{s.uav[0].id}/heading") if not c.is_static]
    assert sum(c.num_rows for c in arrows) == s.n_ticks + 1
    assert all(c.timeline_names == ["sim_time"] for c in arrows)


def test_plots_and_npz(short_run: Path, tmp_path: Path) -> None:
    figures = sorted(p.name for p in (short_run / "figures").glob("*.png"))
    assert "trajectories.png" in figures and "min_distance.png" in figures
    ctx, log = load_run_npz(short_run / RUNLOG_NAME)
    _, pos, _ = _uav_positions(short_run / RECORDING_NAME)
    np.testing.assert_array_equal(log.position_m[: log.ticks_done + 1], pos)
    proc = subprocess.run(_sitl("plot", str(short_run), "--out", str(tmp_path)), cwd=ROOT, capture_output=True,
                          text=True, timeout=RUN_TIMEOUT_S, check=False)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in tmp_path.glob("*.png")) == figures
    assert ctx.scenario and len(ctx.uav_ids) == pos.shape[1]


def test_no_record_flag_writes_only_the_summary(tmp_path: Path) -> None:
    scenario = _scenario_copy(tmp_path, 1.0)
    out = tmp_path / "run"
    proc = subprocess.run(_sitl("run", str(scenario), "--out", str(out), "--quiet", "--no-record"), cwd=ROOT,
                          capture_output=True, text=True, timeout=RUN_TIMEOUT_S, check=False)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]


def test_interrupted_run_leaves_a_readable_recording(tmp_path: Path) -> None:
    scenario = _scenario_copy(tmp_path, None)
    out = tmp_path / "run"
    with subprocess.Popen(_sitl("run", str(scenario), "--out", str(out)), cwd=ROOT, stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE, text=True) as proc:
        assert proc.stderr is not None
        for line in proc.stderr:
            if INTERRUPT_AT in line:
                proc.send_signal(signal.SIGINT)
                break
        _, err = proc.communicate(timeout=RUN_TIMEOUT_S)
    assert proc.returncode == EXIT_INTERRUPTED, err
    rrd = out / RECORDING_NAME
    assert _verify(rrd).returncode == 0
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    s = load_scenario(scenario)
    t, pos, _ = _uav_positions(rrd)
    assert summary["completed"] is False
    assert 0 < t[-1] < s.duration_s
    assert t[-1] == pytest.approx(summary["sim_time_s"], abs=1e-9)
    assert abs(_min_separation(pos) - summary["min_separation_m"]) <= METRIC_TOL_M
    full = run_scenario(s)  # deterministic: what was flown is the start of the full run
    np.testing.assert_array_equal(pos, full.position_m[: pos.shape[0]])
    assert any(x.startswith("run interrupted after") for x in _event_texts(rrd))


def test_extras_and_plant_events_are_recorded(tmp_path: Path) -> None:
    s = load_scenario(_scenario_copy(tmp_path, 1.0))
    log = run_scenario(s)
    altitude = np.full(log.speed_m_s.shape, 100.0)
    log.extras["altitude_m"] = altitude  # what a JSBSim log carries
    log.events = [(0.5, "WARN", "uav 1: envelope: bank limit")]
    rrd = record_run(s, log, tmp_path / RECORDING_NAME, events=[(0.25, "ERROR", "uav 2: link lost")])
    assert rrd is not None and _verify(rrd).returncode == 0
    store = _store(rrd)
    assert "/plots/extra/altitude_m" in store.schema().entity_paths()
    _, _, points = _uav_positions(rrd)
    np.testing.assert_allclose(points[..., 2], -altitude)  # NED: z is down
    texts = _event_texts(rrd)
    assert "uav 1: envelope: bank limit" in texts and "uav 2: link lost" in texts
