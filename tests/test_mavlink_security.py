"""Plant endpoints under hostile input, and signed command links (issue 7).

A two-UAV JSBSim run in lockstep (one plant and one agent process) is flown clean, then again while a hostile
sender floods UAV 1's plant endpoint with over 10^5 datagrams, then with signing on while forged commands
(unsigned, wrong key, replayed) are sent.  The plant must refuse and count every hostile datagram, apply only
finite in-bound commands, and fly exactly the clean trajectory, bit for bit, in both cases.
"""

from __future__ import annotations

import json
import os
import subprocess
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from _hostile import PORT_BASES, HostileSender, socket_drops, two_uav_scenario
from _mavlink_util import ROOT, flown_ticks, load_parts, port_free, processes_with, reaped, sitl_argv, wait_for

pytestmark = [pytest.mark.jsbsim, pytest.mark.slow]

#: Sim time of each run [s]: the flood must end while the run still flies (about 10x real time when clean).
DURATION_S = 40.0
#: The flood starts once the plant has flown this many ticks (the agent is flying it).
START_TICKS = 50
START_TIMEOUT_S = 60.0
RUN_TIMEOUT_S = 180.0
#: Hostile datagrams per kind (total 100 000).
FLOOD = {"random_bytes": 20_000, "truncated": 15_000, "corrupted": 15_000, "foreign": 15_000,
         "wrong_source": 5_000, "bad_values": 15_000, "unknown_msgid": 15_000}
#: Forged commands per kind with signing on (total 3000).
FORGED = {"unsigned": 1000, "wrong_key": 1000, "replayed": 1000}
REPLAY_AGE_S = 3600.0
A_MAX_M_S2, OMEGA_MAX_RAD_S = 1.0, 0.35
BOUND_TOL = 1e-6


def _base(offset: int) -> int:
    for base in PORT_BASES[offset::4]:
        if all(port_free(base + k) for k in range(1, 15)):
            return base
    raise RuntimeError("no free port range in 19000-19999")


def _fly(out: Path, scenario: Path, base: int, attack: Callable[[subprocess.Popen[str]], None] | None = None) -> dict:
    proc = subprocess.Popen(
        sitl_argv("run", str(scenario), "--out", str(out), "--quiet", "--no-record", "--set",
                  f"duration_s={DURATION_S}"),
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    with reaped(proc):
        if attack is not None:
            progress = out / "parts" / "progress_1.txt"

            def flying() -> bool:
                return flown_ticks(progress) >= START_TICKS

            assert wait_for(flying, START_TIMEOUT_S), "the run did not start flying"
            attack(proc)
        _, err = proc.communicate(timeout=RUN_TIMEOUT_S)
    assert proc.returncode == 0, err
    assert wait_for(lambda: not processes_with(str(out)), 10.0)
    assert all(port_free(base + k) for k in (1, 2, 11)), "a port of the run is still bound"
    return json.loads((out / "summary.json").read_text())


def _flight(out: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    parts = load_parts(out)
    plant, agent = parts["plant_1"], parts["agent_1"]
    applied = np.stack([plant["extra__a_applied"], plant["extra__omega_applied"]], -1)
    return plant["position_m"], np.stack([agent["a_cmd"], agent["omega_cmd"]], -1), applied


def _still_flying(out: Path) -> bool:
    got = (out / "parts" / "progress_1.txt").read_text().split()
    return int(got[0]) < int(got[1])


def _fly_attacked(out: Path, scenario: Path, base: int, seed: int,
                  datagrams: Callable[[HostileSender], list[Callable[[], bytes]]]) -> tuple[dict, dict]:
    """:func:`_fly` while a :class:`HostileSender` (``seed``) sends ``datagrams(sender)`` to UAV 1's plant endpoint
    once the run flies; the summary, and a report: datagrams ``sent``, the socket's ``drops``, whether the run was
    still ``flying`` when the last was sent."""
    report: dict[str, int] = {}

    def attack(proc: subprocess.Popen[str]) -> None:
        with HostileSender(base + 1, uav_id=1, seed=seed) as sender:
            sender.hello()
            report["sent"] = sender.send_all(datagrams(sender), stop=lambda: proc.poll() is not None)
            report["drops"] = socket_drops(base + 1)
            report["flying"] = _still_flying(out)

    return _fly(out, scenario, base, attack), report


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    tmp = tmp_path_factory.mktemp("clean")
    base = _base(0)
    summary = _fly(tmp / "out", two_uav_scenario(tmp / "s.toml", base), base)
    assert summary["completed"] and summary["rejected_packets_total"] == 0, summary["rejected_packets"]
    return tmp / "out", summary


def _assert_same_flight(out: Path, reference: Path) -> None:
    pos, u, applied = _flight(out)
    pos_ref, u_ref, _ = _flight(reference)
    assert np.array_equal(pos, pos_ref) and np.array_equal(u, u_ref), "the flight differs from the clean run"
    assert np.isfinite(applied).all()
    assert np.abs(applied[..., 0]).max() <= A_MAX_M_S2 * (1 + BOUND_TOL)
    assert np.abs(applied[..., 1]).max() <= OMEGA_MAX_RAD_S * (1 + BOUND_TOL)
    np.testing.assert_allclose(applied, u, atol=2e-5)  # what the plant applied is what the agent sent
    assert np.ptp(pos[:, :, 0]) > 500.0  # it did fly


def test_a_flood_of_hostile_datagrams_is_refused_counted_and_changes_nothing(
        tmp_path: Path, clean: tuple[Path, dict]) -> None:
    base = _base(1)
    out = tmp_path / "out"
    # unsigned links: the flood must reach the checks behind the signature (a run signs with its own key by default)
    scenario = two_uav_scenario(tmp_path / "s.toml", base, signing="off")
    summary, report = _fly_attacked(out, scenario, base, 7, lambda sender: sender.flood(FLOOD))
    assert summary["signing"] == "off"
    assert report["sent"] == sum(FLOOD.values()) and report["flying"], report
    assert report["drops"] == 0, report  # the sender paced itself on the plant's queue: nothing was lost unseen
    rejected = summary["rejected_packets"]
    assert summary["rejected_packets_total"] == report["sent"], rejected
    for reason in ("not_mavlink2", "truncated", "bad_crc", "foreign_target", "wrong_source", "unused_msgid",
                   "native.a_m_s2", "native.omega_rad_s", "speed.speed_m_s", "roll.message"):
        assert rejected.get(reason, 0) > 0, (reason, rejected)
    assert summary["failsafe_events"] == 0 and summary["completed"]
    _assert_same_flight(out, clean[0])


def _key_file(path: Path) -> tuple[Path, bytes]:
    key = os.urandom(32)
    path.write_text(key.hex() + "\n", encoding="ascii")
    return path, key


def test_signed_links_refuse_forged_commands_and_fly_the_same(tmp_path: Path, clean: tuple[Path, dict]) -> None:
    base = _base(2)
    key_path, key = _key_file(tmp_path / "key.hex")
    out = tmp_path / "out"

    def forged(sender: HostileSender) -> list[Callable[[], bytes]]:
        makers = {"unsigned": sender.valid, "wrong_key": sender.wrong_key(key),
                  "replayed": sender.replayed(key, REPLAY_AGE_S)}
        datagrams = [makers[kind] for kind, n in FORGED.items() for _ in range(n)]
        sender.rng.shuffle(datagrams)
        return datagrams

    scenario = two_uav_scenario(tmp_path / "s.toml", base, signing_key_file=str(key_path))
    summary, report = _fly_attacked(out, scenario, base, 11, forged)
    assert summary["signing"] == "operator key"
    assert report["sent"] == sum(FORGED.values()) and report["flying"], report
    rejected = summary["rejected_packets"]
    assert rejected == {"unsigned": FORGED["unsigned"], "bad_signature": FORGED["wrong_key"],
                        "replayed": FORGED["replayed"]}, rejected
    assert summary["refused_commands"] == 0 and summary["completed"]
    _assert_same_flight(out, clean[0])


def test_a_foreign_process_cannot_command_a_run_it_has_no_key_of(tmp_path: Path, clean: tuple[Path, dict]) -> None:
    """By default a run signs its links with a key only its own processes know: well-formed, correctly addressed
    commands from anyone else (unsigned, or signed with another key) are refused, counted, and change nothing."""
    base = _base(3)
    out = tmp_path / "out"

    def forged(sender: HostileSender) -> list[Callable[[], bytes]]:
        datagrams = [sender.valid] * FORGED["unsigned"] + [sender.wrong_key(os.urandom(32))] * FORGED["wrong_key"]
        sender.rng.shuffle(datagrams)
        return datagrams

    summary, report = _fly_attacked(out, two_uav_scenario(tmp_path / "s.toml", base), base, 13, forged)
    assert summary["signing"] == "run key"
    assert report["sent"] == FORGED["unsigned"] + FORGED["wrong_key"] and report["flying"], report
    assert summary["rejected_packets"] == {"unsigned": FORGED["unsigned"], "bad_signature": FORGED["wrong_key"]}
    assert summary["refused_commands"] == 0 and summary["completed"]
    _assert_same_flight(out, clean[0])
