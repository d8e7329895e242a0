"""The malformed-scenario corpus: every bad scenario makes ``sitl run FILE --out DIR`` exit with code 2 and exactly
one stderr line naming the problem, starts no child process and creates no DIR.

Most bad scenarios are a committed scenario plus overrides (``GENERATED``: name, base, overrides, the fragment the
error line must contain), written to a temporary folder by the test.  Faults that only a file can hold (bad TOML
syntax, a duplicate key, an empty file, bytes that are not UTF-8, NaN and inf literals) are files in
tests/bad_scenarios/, each with ``# expect: <fragment of the error line>`` on its first line.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from tomlgen import DELETE, toml_dumps, variant

ROOT = Path(__file__).resolve().parent.parent
CORPUS = Path(__file__).resolve().parent / "bad_scenarios"
FILES = sorted(CORPUS.glob("*.toml"))
EXPECT_PREFIX = b"# expect: "
HOST = "127.0.0.1"
#: Generous: a bad file fails in well under a second; a file that wrongly starts a run is stopped here.
RUN_TIMEOUT_S = 60.0
WORKERS = 4
MIN_CORPUS = 30
#: A JSBSim variant flies one second if it wrongly starts at all.
SHORT = {"duration_s": 1.0}
#: The disturbance-observer method on the paper scenario, with an observer table that loads (each case breaks one part).
DOB = {"method": "dob_hocbf", "disturbance_observer.rate_a_m_s3": 2.0, "disturbance_observer.rate_w_rad_s2": 1.0}
#: Name of the generated case whose first plant port the test binds before running it.
PORT_IN_USE = "port_in_use"

# (name, base scenario, overrides, fragment of the one error line)
GENERATED: list[tuple[str, str, dict[str, Any], str]] = [
    ("a_min_above_zero", "paper_5uav", {**DOB, "input_model.a_min_speed_m_s": [0.5, 3.0],
                                          "input_model.a_min_m_s2": [-1.0, 0.2]},
     "input_model.a_min_m_s2[1] must be in [-a_max_m_s2, 0)"),
    ("disturbance_bound_above_omega_max", "paper_5uav", {"disturbance_bounds.dw_max_rad_s": 3.5},
     "disturbance_bounds.dw_max_rad_s: must be below bounds.omega_max_rad_s"),
    ("dob_error_bound_above_authority", "paper_5uav", {**DOB, "disturbance_observer.rate_a_m_s3": 200.0},
     "disturbance_observer.rate_a_m_s3: gives an error bound of 10.000 m/s^2"),
    ("dob_error_bound_above_braking", "paper_5uav", {**DOB, "input_model.a_min_speed_m_s": [0.5, 3.0],
                                                     "input_model.a_min_m_s2": [-0.8, -0.8],
                                                     "disturbance_observer.rate_a_m_s3": 20.0},
     "disturbance_observer.rate_a_m_s3: gives an error bound of 1.000 m/s^2, not below the input authority 0.800"),
    ("dob_omega_error_bound_above_authority", "paper_5uav", {**DOB, "disturbance_observer.rate_w_rad_s2": 100.0},
     "disturbance_observer.rate_w_rad_s2: gives an error bound"),
    ("dob_without_observer_table", "paper_5uav", {"method": "dob_hocbf"},
     "disturbance_observer: method dob_hocbf needs this table"),
    ("input_model_does_not_cover_speeds", "paper_5uav", {**DOB, "input_model.a_min_speed_m_s": [1.0, 2.0],
                                                         "input_model.a_min_m_s2": [-1.0, -1.0]},
     "input_model.a_min_speed_m_s: the identified model covers 1.0 .. 2.0 m/s"),
    ("input_model_length_mismatch", "paper_5uav", {**DOB, "input_model.a_min_speed_m_s": [0.5, 2.0, 3.0],
                                                   "input_model.a_min_m_s2": [-1.0, -1.0]},
     "input_model.a_min_m_s2 needs one value per"),
    ("sensing_radius_too_small", "paper_5uav", {"safety.sensing_radius_m": 10.0},
     "safety.sensing_radius_m: 10.0 m is too small for the guarantee"),
    ("aircraft_path_traversal", "jsbsim_5uav", {**SHORT, "jsbsim.aircraft": "../fw110"},
     "jsbsim.aircraft: '../fw110' is not a model name"),
    ("busy_wait_longer_than_resend", "jsbsim_5uav", {**SHORT, "mavlink.busy_wait_s": 0.5, "mavlink.resend_s": 0.5},
     "mavlink.busy_wait_s: must be >= 0 and below mavlink.resend_s"),
    ("disturbance_bound_above_a_max", "paper_5uav", {"disturbance_bounds.da_max_m_s2": 7.0},
     "disturbance_bounds.da_max_m_s2: must be below bounds.a_max_m_s2"),
    ("duplicate_uav_ids", "paper_5uav", {"uav.1.id": 1}, "uav.id: ids must be 1..5 in order"),
    ("edge_to_unknown_uav", "paper_5uav", {"graph.edges": [[0, 1], [1, 9]]}, "graph.edges"),
    ("empty_name", "paper_5uav", {"name": ""}, "name: must not be empty"),
    ("leader_heard_by_nobody", "paper_5uav", {"graph.edges": [[1, 2], [2, 3], [3, 4], [4, 5]]}, "graph.edges"),
    ("leader_too_fast", "paper_5uav", {"leader.speed_m_s": 2.9}, "leader.speed_m_s: 2.9 is outside"),
    ("leader_turn_too_fast", "paper_5uav", {"leader.segments.1.omega_rad_s": 9.0}, "leader.segments[1].omega_rad_s"),
    ("loss_prob_one", "paper_5uav", {"swarm_link.loss_prob": 1.0}, "swarm_link.loss_prob: must be in [0, 1)"),
    ("missing_key", "paper_5uav", {"bounds.a_max_m_s2": DELETE}, "bounds.a_max_m_s2: missing required key"),
    ("missing_table", "paper_5uav", {"safety": DELETE}, "safety: missing required key"),
    ("low_airspeed_floor", "jsbsim_5uav", {**SHORT, "jsbsim.autopilot_airspeed_min_m_s": 11.0},
     "jsbsim.autopilot_airspeed_min_m_s: must be above the envelope's minimum airspeed 12.0 m/s"),
    ("measured_wind_on_the_plain_box", "jsbsim_5uav_tight_weather",
     {**SHORT, "input_model.measured_wind": True, "input_model.wind_max_m_s": 14.0,
      "input_model.air_relative": False}, "input_model.measured_wind needs air_relative = true"),
    ("measured_wind_cap_below_the_steady_wind", "jsbsim_5uav_tight_weather",
     {**SHORT, "input_model.measured_wind": True, "input_model.wind_max_m_s": 4.0},
     "input_model.wind_max_m_s must be a finite number > 0 and at least the steady wind 6.00"),
    ("measured_wind_on_a_kinematic_plant", "paper_5uav",
     {**DOB, "input_model.a_min_speed_m_s": [0.5, 3.0], "input_model.a_min_m_s2": [-1.0, -1.0],
      "input_model.air_relative": True, "input_model.measured_wind": True, "input_model.wind_max_m_s": 5.0},
     "input_model.measured_wind: needs plant = \"jsbsim\""),
    ("measured_wind_without_a_cap", "jsbsim_5uav",
     {**SHORT, "input_model.air_relative": True, "input_model.measured_wind": True},
     "input_model.wind_max_m_s must be a finite number > 0 and at least the steady wind 0.00"),
    ("negative_delay", "paper_5uav", {"swarm_link.delay_ticks": -1}, "swarm_link.delay_ticks: must be >= 0"),
    ("negative_obstacle_margin", "paper_5uav", {"obstacle.1.margin_m": -1.0}, "obstacle[1].margin_m: must be >= 0"),
    ("negative_obstacle_radius", "paper_5uav", {"obstacle.0.radius_m": -3.0}, "obstacle[0].radius_m: must be > 0"),
    ("negative_safety_distance", "paper_5uav", {"safety.d_s_m": -2.0}, "safety.d_s_m: must be > 0"),
    ("no_spanning_tree", "paper_5uav", {"graph.edges": [[0, 1], [1, 2], [1, 3], [2, 4]]},
     "graph.edges: the graph has no directed spanning tree"),
    ("no_uavs", "paper_5uav", {"uav": []}, "uav: at least one"),
    ("overlapping_ports", "jsbsim_5uav",
     {**SHORT, "mavlink.plant_base_port": 18800, "mavlink.swarm_base_port": 18802},
     "mavlink.swarm_base_port: its port range overlaps"),
    ("physics_dt_not_dividing", "jsbsim_5uav", {**SHORT, "jsbsim.physics_dt_s": 0.003},
     "jsbsim.physics_dt_s: control_dt_s 0.02 is not a whole number"),
    # port_in_use: the plant base port is set by the test, one below a port it holds (see _port_in_use_case)
    ("port_out_of_range", "jsbsim_5uav", {**SHORT, "mavlink.plant_base_port": 80},
     "mavlink.plant_base_port: must be 0 (a free block) or in 1024.."),
    ("uav_inside_obstacle", "paper_5uav", {"uav.0.start_ned_m": [33.4, 21.2]},
     "uav[0].start_ned_m: starts inside obstacle[0]"),
    ("uav_inside_safety_distance", "paper_5uav", {"uav.1.start_ned_m": [-7.5, -5.0]}, "inside safety.d_s_m"),
    ("uav_speed_outside_bounds", "paper_5uav", {"uav.0.speed_m_s": 9.0}, "uav[0].speed_m_s: 9.0 is outside"),
    ("unknown_aircraft", "jsbsim_5uav", {**SHORT, "jsbsim.aircraft": "cessna9000"},
     "jsbsim.aircraft: unknown or broken aircraft 'cessna9000'"),
    ("unknown_disturbance", "paper_5uav", {"disturbance.model": "gale"}, "disturbance.model: must be one of"),
    ("unknown_key", "paper_5uav", {"bogus_key": 1}, "bogus_key: unknown key"),
    ("unknown_key_in_table", "paper_5uav", {"hocbf.k_typo": 1.0}, "hocbf.k_typo: unknown key"),
    ("unknown_key_in_uav", "paper_5uav", {"uav.0.colour": "red"}, "uav[0].colour: unknown key"),
    ("unknown_method", "paper_5uav", {"method": "magic"}, "method: must be one of"),
    ("unknown_plant", "paper_5uav", {"plant": "blimp"}, "plant: must be one of"),
    ("unknown_turbulence", "jsbsim_5uav", {**SHORT, "jsbsim.turbulence": "storm"}, "jsbsim.turbulence: must be one of"),
    ("v_min_above_v_max", "paper_5uav", {"bounds.v_min_m_s": 5.0}, "bounds.v_min_m_s: 5.0 must be below"),
    ("v_min_equals_v_max", "paper_5uav", {"bounds.v_min_m_s": 3.0},
     "bounds.v_min_m_s: 3.0 must be below bounds.v_max_m_s"),
    ("wrong_array_length", "paper_5uav", {"obstacle.0.centre_ned_m": [1.0]},
     "obstacle[0].centre_ned_m: expected an array of 2"),
    ("wrong_type_bool_for_int", "paper_5uav", {"seed": True}, "seed: expected an integer"),
    ("wrong_type_float_for_int", "paper_5uav", {"seed": 1.5}, "seed: expected an integer"),
    ("wrong_type_scalar_for_table", "paper_5uav", {"safety": 3}, "safety: expected a table"),
    ("wrong_type_string_for_array", "paper_5uav", {"uav.0.start_ned_m": "north"},
     "uav[0].start_ned_m: expected an array"),
    ("wrong_type_string_for_number", "paper_5uav", {"hocbf.k4": "one"}, "hocbf.k4: expected a number"),
    ("zero_control_dt", "paper_5uav", {"control_dt_s": 0.0}, "control_dt_s: must be > 0"),
]
NAMES = [p.stem for p in FILES] + [g[0] for g in GENERATED] + [PORT_IN_USE]


@dataclass(frozen=True)
class Outcome:
    expected: str
    returncode: int
    stderr: str
    out_exists: bool
    children: tuple[str, ...]


def _expected(path: Path) -> str:
    first = path.read_bytes().splitlines()[0]
    assert first.startswith(EXPECT_PREFIX), f"{path.name}: first line must be '# expect: ...'"
    return first[len(EXPECT_PREFIX):].decode("utf-8")


def _processes_mentioning(marker: str) -> tuple[str, ...]:
    """Command lines of live processes that contain ``marker`` (the run's out dir is in every child's)."""
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if marker in cmd and "pytest" not in cmd:
            found.append(cmd)
    return tuple(found)


def _run(name: str, path: Path, expected: str, tmp: Path) -> Outcome:
    out = tmp / name / "out"
    cmd = [sys.executable, "-m", "sitl.cli", "run", str(path), "--out", str(out), "--quiet", "--no-record"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=RUN_TIMEOUT_S,
                          cwd=tmp, env={**os.environ, "PYTHONPATH": str(ROOT)})
    return Outcome(expected, proc.returncode, proc.stderr, out.exists(), _processes_mentioning(str(out)))


def _write(tmp: Path, name: str, base: str, overrides: dict[str, Any]) -> Path:
    path = tmp / f"{name}.toml"
    path.write_text(toml_dumps(variant(base, overrides)))
    return path


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Outcome]:
    tmp = tmp_path_factory.mktemp("bad_scenarios")
    jobs = [(p.stem, p, _expected(p)) for p in FILES]
    jobs += [(name, _write(tmp, name, base, over), text) for name, base, over, text in GENERATED]
    with ThreadPoolExecutor(WORKERS) as pool:
        done = dict(zip((j[0] for j in jobs), pool.map(lambda j: _run(*j, tmp), jobs), strict=True))
    # A valid JSBSim scenario whose first plant port (base port + UAV 1) another socket holds.
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind((HOST, 0))
        port = busy.getsockname()[1]
        path = _write(tmp, PORT_IN_USE, "jsbsim_5uav", {**SHORT, "mavlink.host": HOST,
                                                         "mavlink.plant_base_port": port - 1})
        done[PORT_IN_USE] = _run(PORT_IN_USE, path, f"mavlink.plant_base_port (UAV 1): UDP port {HOST}:{port} "
                                 "is already in use", tmp)
    return done


def test_corpus_is_large_enough() -> None:
    assert len(NAMES) >= MIN_CORPUS and len(set(NAMES)) == len(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_bad_scenario_exits_2_with_one_line(name: str, outcomes: dict[str, Outcome]) -> None:
    got = outcomes[name]
    lines = got.stderr.splitlines()
    assert got.returncode == 2, got.stderr
    assert len(lines) == 1, got.stderr
    assert lines[0].startswith("error: ")
    assert got.expected in lines[0]
    assert "Traceback" not in got.stderr
    assert not got.out_exists
    assert got.children == ()
