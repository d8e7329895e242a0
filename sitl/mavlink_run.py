"""``plant = "jsbsim"`` runs over MAVLink: plan the processes of a run, reserve its ports, start and watch them,
and keep what they flew whatever happens (completed, interrupted, a process that died).

``sitl run`` starts one ``sitl plant`` process per ``mavlink.plants_per_process`` UAVs and one ``sitl agent``
process per ``mavlink.agents_per_process`` UAVs, each loading the same scenario file with the same ``--set``
overrides.  Before that it binds every port of the run (:mod:`sitl.ports`) and makes the run's signing key
(unless ``mavlink.signing_key_file`` names an operator key), so that no other run or process can talk to its
links.  Each child keeps an ``.npz`` part in ``OUT/parts/`` up to date as it flies; the supervisor merges the
parts into one :class:`~sitl.runlog.RunLog` (:mod:`sitl.merge`: the ticks every part flew).

* Ctrl-C (SIGINT) or SIGTERM to ``sitl run``: the children are stopped in order, write their parts, and the part
  flown is summarised (:attr:`Flight.interrupted`).
* A child that dies (any signal, any exit code): a dead agent's plants are given ``failsafe_wait_s`` and a
  little more to show their link-loss failsafe, then every child is stopped; the summary names the process and
  says when (:attr:`Flight.failure`).
"""

from __future__ import annotations

import argparse
import logging
import os
import secrets
import signal
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bridge.guard import KEY_BYTES
from sitl.child_cli import RUN_KEY_ENV, add_commands
from sitl.merge import death_event, disturbance_report, mavlink_report, merge_parts
from sitl.parts import read_progress
from sitl.ports import PortReservation, groups, swarm_address
from sitl.runlog import RunLog
from sitl.scenario import Scenario, load_scenario
from sitl.supervisor import ChildFailedError, ChildSpec, ProcessGroup

log = logging.getLogger(__name__)

#: After an agent process died: wall time its plants get beyond ``failsafe_wait_s`` to fly their failsafe [s].
FAILSAFE_SHOW_S = 1.0


@dataclass
class Flight:
    """What a MAVLink run flew: the merged log, the summary fields only such a run has, and how it ended."""

    log: RunLog
    extra: dict[str, Any] = field(default_factory=dict)
    interrupted: bool = False
    failure: ChildFailedError | None = None


def usable_cpus() -> int:
    """CPUs this process may run on (its affinity mask, where the platform has one)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return os.cpu_count() or 1


def _ids_arg(ids: Sequence[int]) -> str:
    return ",".join(str(i) for i in ids)


def child_specs(s: Scenario, scenario_path: Path, sets: Sequence[str], parts: Path, ports: PortReservation,
                run_key: bytes | None, concurrent_runs: int = 1) -> list[ChildSpec]:
    """Command lines of the plant processes (first) and agent processes of a run, each with its sockets.

    When the processes of ``concurrent_runs`` such runs (a sweep's workers) outnumber the CPUs,
    ``mavlink.busy_wait_s`` is set to 0 for all of them (a process polling for its peer would take the CPU
    that peer needs)."""
    m = s.mavlink
    base = [sys.executable, "-m", "sitl.cli"]
    plant_groups = groups(s.n_uav, m.plants_per_process)
    agent_groups = groups(s.n_uav, m.agents_per_process)
    n_proc, cpus = (len(plant_groups) + len(agent_groups)) * max(1, concurrent_runs), usable_cpus()
    sets = [*sets, *ports.sets]
    if m.busy_wait_s > 0 and n_proc > cpus:
        log.info("%d processes on %d CPUs: lockstep waits sleep at once (mavlink.busy_wait_s = 0)", n_proc, cpus)
        sets.append("mavlink.busy_wait_s=0")
    common = (str(scenario_path), "--quiet", *[a for item in sets for a in ("--set", item)])
    env = ((RUN_KEY_ENV, run_key.hex()),) if run_key is not None else ()

    def spec(name: str, args: tuple[str, ...], addresses: list[tuple[str, int]]) -> ChildSpec:
        inherited, fds = ports.handed_down(addresses)
        return ChildSpec(name, (*base, *args, "--inherit-sockets", inherited.format()), tuple(fds), env)

    specs = [spec(f"plant[{_ids_arg(g)}]", (
        "plant", *common, "--uav", _ids_arg(g), "--part", str(parts / f"plant_{g[0]}.npz"),
        "--progress", str(parts / f"progress_{g[0]}.txt")), [(m.host, m.plant_base_port + i) for i in g])
        for g in plant_groups]
    for g in agent_groups:
        peers = [swarm_address(s, h) for h in agent_groups if h != g]
        specs.append(spec(f"agent[{_ids_arg(g)}]", (
            "agent", *common, "--uav", _ids_arg(g), "--part", str(parts / f"agent_{g[0]}.npz"),
            "--swarm-bind", f"{m.host}:{swarm_address(s, g)[1]}",
            "--swarm-peers", ",".join(f"{h}:{p}" for h, p in peers) or "none"), [swarm_address(s, g)]))
    return specs


def run_mavlink(s: Scenario, scenario_path: Path, sets: Sequence[str], out_dir: Path,
                progress: Any = None, concurrent_runs: int = 1) -> Flight:
    """Fly scenario ``s`` with separate plant and agent processes; returns what they flew and how it ended.

    ``concurrent_runs``: how many runs share the machine with this one, itself included (``child_specs``).
    Raises ScenarioError (before anything starts) when a port of the run is taken.  Every child is stopped and
    reaped whatever happens.
    """
    parts = out_dir / "parts"
    m = s.mavlink
    run_key = secrets.token_bytes(KEY_BYTES) if m.signing == "on" and not m.signing_key_file else None
    interrupted, failure = False, None
    wall0 = time.perf_counter()
    with PortReservation(s) as ports:
        s = ports.scenario
        parts.mkdir(parents=True, exist_ok=True)
        for old in parts.glob("*"):
            old.unlink()
        specs = child_specs(s, scenario_path, sets, parts, ports, run_key, concurrent_runs)
        first_progress = parts / f"progress_{groups(s.n_uav, s.mavlink.plants_per_process)[0][0]}.txt"

        def tick() -> None:
            got = read_progress(first_progress)
            if progress is not None and got is not None:
                progress(*got)

        previous = signal.signal(signal.SIGTERM, _sigterm_as_interrupt)  # `kill` of the supervisor: as Ctrl-C
        try:
            with ProcessGroup() as group:
                group.start_all(specs)
                ports.close()  # the children hold the sockets now
                try:
                    group.watch(tick)
                except ChildFailedError as exc:
                    failure = exc
                    log.info("%s; stopping the run", exc)
                    if exc.name.startswith("agent"):  # its plants fly on alone: let their failsafe show
                        group.wait_any_exit(lambda name: name.startswith("plant"),
                                            s.mavlink.failsafe_wait_s + FAILSAFE_SHOW_S)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            signal.signal(signal.SIGTERM, previous)
    wall = time.perf_counter() - wall0
    tick()
    merged = merge_parts(s, parts, wall)
    extra = mavlink_report(s, parts) | disturbance_report(s, merged)
    if failure is not None:
        t_s = merged.ticks_done * s.control_dt_s
        merged.events.append(death_event(t_s, failure.name, failure.how))
        extra["process_died"] = {"name": failure.name, "pid": failure.pid, "how": failure.how,
                                 "wall_s": failure.wall_s, "flown_until_s": t_s}
    return Flight(merged, extra, interrupted, failure)


def _sigterm_as_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def fly(args: argparse.Namespace, out_dir: Path, progress: Any) -> Flight:
    """The ``plant = "jsbsim"`` branch of ``sitl run``: the scenario with the run's ``--set`` items and the
    per-process grouping options."""
    sets = list(getattr(args, "set", None) or [])
    if getattr(args, "plants_per_process", None):
        sets.append(f"mavlink.plants_per_process={args.plants_per_process}")
    if getattr(args, "agents_per_process", None):
        sets.append(f"mavlink.agents_per_process={args.agents_per_process}")
    s = load_scenario(args.scenario, sets)
    return run_mavlink(s, Path(args.scenario), sets, out_dir, progress)


def add_run_options(run: argparse.ArgumentParser) -> None:
    """Options of ``sitl run`` used by the jsbsim branch."""
    run.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario field (TOML value)")
    run.add_argument("--plants-per-process", type=int, help="override mavlink.plants_per_process")
    run.add_argument("--agents-per-process", type=int, help="override mavlink.agents_per_process")


__all__ = ["ChildFailedError", "Flight", "add_commands", "add_run_options", "fly", "run_mavlink"]
