"""``plant = "jsbsim"`` runs over MAVLink: plan the processes, launch and watch them, merge their parts into the
same :class:`~sitl.run.RunLog` the in-process loop fills, and the ``sitl plant`` / ``sitl agent`` commands.

``sitl run`` starts one ``sitl plant`` process per ``mavlink.plants_per_process`` UAVs and one ``sitl agent``
process per ``mavlink.agents_per_process`` UAVs (both from the scenario, or ``--plants-per-process`` /
``--agents-per-process``), each loading the same scenario file with the same ``--set`` overrides, and waits.
Each child writes an ``.npz`` part in ``OUT/parts/``; the supervisor merges them (the ticks every part flew).
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import socket
import sys
import time
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bridge.commands import FAILSAFE
from bridge.wire import Address, LinkError, parse_address
from sitl.agent_proc import AgentProcessOptions, run_agent_process
from sitl.leader import LeaderTrajectory
from sitl.parts import read_part, read_progress
from sitl.plant_proc import PlantProcessOptions, run_plant_process
from sitl.run import RunLog
from sitl.scenario import Scenario, scenario_from_table
from sitl.schema import ScenarioError
from sitl.supervisor import ChildFailedError, ChildSpec, ProcessGroup, exit_on_sigterm

log = logging.getLogger(__name__)

#: Percentile of |v' - a_cmd| and |course' - omega_cmd| reported against the assumed bounds (as in the bench).
DISTURBANCE_PERCENTILE = 99.0
EXIT_LINK_FAILED = 3
EXIT_INTERRUPTED = 130


# ---- scenario with overrides --------------------------------------------------------------------------------
def parse_set(items: Sequence[str]) -> list[tuple[list[str], Any]]:
    """``KEY.PATH=VALUE`` items (VALUE in TOML syntax; a bare word is a string) -> (path, value) pairs."""
    out = []
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ScenarioError(f"--set {item!r}: expected KEY=VALUE, e.g. --set duration_s=10")
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
        out.append((key.strip().split("."), value))
    return out


def load_scenario_with(path: str | Path, sets: Sequence[str] = ()) -> Scenario:
    """Like :func:`sitl.scenario.load_scenario`, with ``--set`` overrides applied to the table first."""
    p = Path(path)
    try:
        table = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read the scenario file ({exc.strerror})") from exc
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{p}: not valid TOML (not UTF-8 text: {exc.reason} at byte {exc.start})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{p}: not valid TOML ({exc})") from exc
    for keys, value in parse_set(sets):
        node = table
        for k in keys[:-1]:
            node = node.setdefault(k, {})
            if not isinstance(node, dict):
                raise ScenarioError(f"--set {'.'.join(keys)}: {k} is not a table")
        node[keys[-1]] = value
    scenario = scenario_from_table(table)
    return scenario


# ---- planning -----------------------------------------------------------------------------------------------
def groups(n: int, per_process: int) -> list[tuple[int, ...]]:
    """UAV ids 1..n in consecutive groups of ``per_process``."""
    ids = list(range(1, n + 1))
    return [tuple(ids[k:k + per_process]) for k in range(0, n, per_process)]


def swarm_address(s: Scenario, group: Sequence[int]) -> Address:
    return s.mavlink.host, s.mavlink.swarm_base_port + group[0]


def plant_address(s: Scenario, uav_id: int) -> Address:
    return s.mavlink.host, s.mavlink.plant_base_port + uav_id


def _ids_arg(ids: Sequence[int]) -> str:
    return ",".join(str(i) for i in ids)


def _addr_arg(addrs: Sequence[Address]) -> str:
    return ",".join(f"{h}:{p}" for h, p in addrs)


def usable_cpus() -> int:
    """CPUs this process may run on (its affinity mask, where the platform has one)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return os.cpu_count() or 1


def child_specs(s: Scenario, scenario_path: Path, sets: Sequence[str], parts: Path,
                concurrent_runs: int = 1) -> list[ChildSpec]:
    """Command lines of the plant processes (first) and agent processes of a run.

    When the processes of ``concurrent_runs`` such runs (a sweep's workers) outnumber the CPUs,
    ``mavlink.busy_wait_s`` is set to 0 for all of them (a process polling for its peer would take the CPU
    that peer needs)."""
    m = s.mavlink
    base = [sys.executable, "-m", "sitl.cli"]
    plant_groups = groups(s.n_uav, m.plants_per_process)
    agent_groups = groups(s.n_uav, m.agents_per_process)
    n_proc, cpus = (len(plant_groups) + len(agent_groups)) * max(1, concurrent_runs), usable_cpus()
    if m.busy_wait_s > 0 and n_proc > cpus:
        log.info("%d processes on %d CPUs: lockstep waits sleep at once (mavlink.busy_wait_s = 0)", n_proc, cpus)
        sets = [*sets, "mavlink.busy_wait_s=0"]
    set_args = [a for item in sets for a in ("--set", item)]
    specs = []
    for g in plant_groups:
        specs.append(ChildSpec(f"plant[{_ids_arg(g)}]", (
            *base, "plant", str(scenario_path), "--uav", _ids_arg(g), "--part", str(parts / f"plant_{g[0]}.npz"),
            "--progress", str(parts / f"progress_{g[0]}.txt"), *set_args)))
    for g in agent_groups:
        peers = [swarm_address(s, h) for h in agent_groups if h != g]
        specs.append(ChildSpec(f"agent[{_ids_arg(g)}]", (
            *base, "agent", str(scenario_path), "--uav", _ids_arg(g), "--part", str(parts / f"agent_{g[0]}.npz"),
            "--swarm-bind", _addr_arg([swarm_address(s, g)]), "--swarm-peers", _addr_arg(peers) or "none",
            *set_args)))
    return specs


def check_ports_free(s: Scenario) -> None:
    """Every UDP port a run would bind (plant endpoints, swarm hubs) can be bound now; ScenarioError naming
    the first one in use, before anything is started or written."""
    wanted = [(f"mavlink.plant_base_port (UAV {i})", plant_address(s, i)) for i in range(1, s.n_uav + 1)]
    wanted += [(f"mavlink.swarm_base_port (agents {_ids_arg(g)})", swarm_address(s, g))
               for g in groups(s.n_uav, s.mavlink.agents_per_process)]
    for what, (host, port) in wanted:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            try:
                sock.bind((host, port))
            except OSError as exc:
                raise ScenarioError(f"{what}: UDP port {host}:{port} is not free ({exc.strerror})") from None


# ---- supervision and merge ----------------------------------------------------------------------------------
def run_mavlink(s: Scenario, scenario_path: Path, sets: Sequence[str], out_dir: Path,
                progress: Any = None, concurrent_runs: int = 1) -> RunLog:
    """Fly scenario ``s`` with separate plant and agent processes; returns the merged log.

    ``concurrent_runs``: how many runs share the machine with this one, itself included (``child_specs``).

    Raises ChildFailedError when a child stops early, KeyboardInterrupt (with ``run_log`` attached: what every
    part flew) on Ctrl-C; every child is stopped and reaped in both cases.
    """
    parts = out_dir / "parts"
    parts.mkdir(parents=True, exist_ok=True)
    for old in parts.glob("*"):
        old.unlink()
    specs = child_specs(s, scenario_path, sets, parts, concurrent_runs)
    first_progress = parts / f"progress_{groups(s.n_uav, s.mavlink.plants_per_process)[0][0]}.txt"

    def tick() -> None:
        got = read_progress(first_progress)
        if progress is not None and got is not None:
            progress(*got)

    wall0 = time.perf_counter()
    previous = signal.signal(signal.SIGTERM, _sigterm_as_interrupt)  # `kill` of the supervisor tears down too
    try:
        with ProcessGroup() as group:
            group.start_all(specs)
            group.watch(tick)
    except KeyboardInterrupt as exc:
        exc.run_log = merge_parts(s, parts, time.perf_counter() - wall0)  # type: ignore[attr-defined]
        raise
    finally:
        signal.signal(signal.SIGTERM, previous)
    wall = time.perf_counter() - wall0
    tick()
    return merge_parts(s, parts, wall)


def _sigterm_as_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def merge_parts(s: Scenario, parts: Path, wall_time_s: float) -> RunLog:
    """One RunLog from the plant and agent parts in ``parts`` (up to the last tick all of them flew)."""
    n, n_ticks = s.n_uav, s.n_ticks
    log_ = RunLog.allocate(n_ticks, n)
    done = n_ticks
    seen: set[str] = set()
    for path in sorted(parts.glob("*.npz")):
        part = read_part(path)
        col = part["uav_ids"].astype(int) - 1
        done = min(done, int(part["ticks_done"]))
        for name, value in part.items():
            target = getattr(log_, name, None)
            if not isinstance(target, np.ndarray) or value.ndim == 0:
                continue
            if name in ("qp_time_s", "step_time_s"):
                target += value  # the batch times of all agent processes add up
            elif name == "time_s":
                target[:] = value
            else:
                target[:, col] = value
            seen.add(name)
    expected = {f"plant_{g[0]}.npz" for g in groups(n, s.mavlink.plants_per_process)}
    expected |= {f"agent_{g[0]}.npz" for g in groups(n, s.mavlink.agents_per_process)}
    missing = expected - {p.name for p in parts.glob("*.npz")}
    if missing:
        done = 0
        log.error("parts missing (a process died before writing): %s", sorted(missing))
    leader = LeaderTrajectory(s.leader, s.duration_s, s.control_dt_s)
    slot = -s.offsets_d_m()
    for k in range(n_ticks + 1):
        log_.leader[k] = leader.state_at_index(k)
        log_.slot_m[k] = log_.leader[k, None, :2] + slot
    log_.time_s[:] = np.arange(n_ticks + 1) * s.control_dt_s
    log_.ticks_done = done
    log_.wall_time_s = wall_time_s
    out = log_.truncated() if done < n_ticks else log_
    out.events = [(t, "WARN" if kind == FAILSAFE else "INFO", f"uav {uid}: {text}")  # type: ignore[attr-defined]
                  for t, uid, kind, text in link_events(parts)]
    return out


def link_events(parts: Path) -> list[tuple[float, int, str, str]]:
    """(sim time [s], UAV id, kind, text) of every plant's link events (failsafe, link regained), by time."""
    rows = []
    for path in sorted(parts.glob("plant_*.npz")):
        part = read_part(path)
        if "event_t_s" in part:
            rows += [(float(t), int(u), str(k), str(x)) for t, u, k, x in zip(
                part["event_t_s"], part["event_uav"], part["event_kind"], part["event_text"], strict=True)]
    return sorted(rows)


def mavlink_report(s: Scenario, parts: Path) -> dict[str, Any]:
    """Link counters of a MAVLink run, for summary.json."""
    out: dict[str, Any] = {
        "transport": "mavlink", "clock": s.mavlink.clock, "command_profile": s.mavlink.command_profile,
        "plant_processes": len(groups(s.n_uav, s.mavlink.plants_per_process)),
        "agent_processes": len(groups(s.n_uav, s.mavlink.agents_per_process)),
        "swarm_delay_ticks": s.swarm_link.delay_ticks, "swarm_loss_prob": s.swarm_link.loss_prob,
    }
    totals: dict[str, Any] = {"refused_commands": 0, "stale_setpoints": 0, "future_setpoints": 0,
                              "swarm_lost_by_model": 0, "acks_refused": 0, "acks_accepted": 0}
    rejected: dict[str, int] = {}
    for path in sorted(parts.glob("*.npz")):
        part = read_part(path)
        if "rejected_reasons" in part:
            for r, n in zip(part["rejected_reasons"], part["rejected_counts"].sum(axis=0), strict=True):
                rejected[str(r)] = rejected.get(str(r), 0) + int(n)
        if "loop_wall_s" in part:
            totals["loop_wall_s"] = max(totals.get("loop_wall_s", 0.0), float(part["loop_wall_s"]))
        if "rejected_commands" in part:
            totals["refused_commands"] += int(part["rejected_commands"].sum())
            totals["stale_setpoints"] += int(part["stale_setpoints"].sum())
            totals["future_setpoints"] += int(part["future_setpoints"].sum())
        if "swarm_lost_by_model" in part:
            totals["swarm_lost_by_model"] += int(part["swarm_lost_by_model"])
            totals["acks_accepted"] += int(part["acks_accepted"].sum())
            totals["acks_refused"] += int(part["acks_refused"].sum())
    loop = totals.get("loop_wall_s", 0.0)
    totals["loop_real_time_factor"] = s.duration_s / loop if loop > 0 else None
    totals["signing"] = bool(s.mavlink.signing_key_file)
    totals["rejected_packets"] = dict(sorted(rejected.items()))
    totals["rejected_packets_total"] = sum(rejected.values())
    events = link_events(parts)
    totals["failsafe_events"] = sum(1 for e in events if e[2] == FAILSAFE)
    totals["link_events"] = [{"t_s": t, "uav": u, "kind": k, "text": x} for t, u, k, x in events]
    return out | totals


def disturbance_report(s: Scenario, log_: RunLog) -> dict[str, Any]:
    """p99 of the measured disturbance against the bounds the controller assumed, said plainly."""
    k = log_.ticks_done
    da = np.abs(log_.disturbance_a[:k])
    dw = np.abs(log_.disturbance_omega[:k])
    da, dw = da[np.isfinite(da)], dw[np.isfinite(dw)]
    db = s.disturbance_bounds
    if da.size == 0:
        return {"disturbance_a_p99": None, "disturbance_omega_p99": None}
    pa = float(np.percentile(da, DISTURBANCE_PERCENTILE))
    pw = float(np.percentile(dw, DISTURBANCE_PERCENTILE))
    over = [f"{name} p99 {p:.3f} exceeds the assumed {bound}" for name, p, bound in (
        ("da", pa, db.da_max_m_s2), ("dw", pw, db.dw_max_rad_s)) if p > bound]
    note = ("measured disturbance p99 within the bounds the controller assumed" if not over
            else "EXCEEDED: " + "; ".join(over) + " (the robust rows' guarantee does not cover these samples)")
    return {
        "disturbance_a_p99": pa, "disturbance_omega_p99": pw,
        "disturbance_a_max": float(da.max()), "disturbance_omega_max": float(dw.max()),
        "disturbance_a_frac_over_bound": float(np.mean(da > db.da_max_m_s2)),
        "disturbance_omega_frac_over_bound": float(np.mean(dw > db.dw_max_rad_s)),
        "disturbance_within_bounds": not over,
        "disturbance_note": note,
    }


def fly(s: Scenario, args: argparse.Namespace, out_dir: Path, progress: Any) -> tuple[RunLog, dict[str, Any]]:
    """The ``plant = "jsbsim"`` branch of ``sitl run``: the log and the summary fields it adds."""
    sets = list(getattr(args, "set", None) or [])
    if getattr(args, "plants_per_process", None):
        sets.append(f"mavlink.plants_per_process={args.plants_per_process}")
    if getattr(args, "agents_per_process", None):
        sets.append(f"mavlink.agents_per_process={args.agents_per_process}")
    s = load_scenario_with(args.scenario, sets)
    check_ports_free(s)
    log_ = run_mavlink(s, Path(args.scenario), sets, out_dir, progress)
    return log_, mavlink_report(s, out_dir / "parts") | disturbance_report(s, log_)


# ---- sitl plant / sitl agent --------------------------------------------------------------------------------
def _uav_ids(text: str, s: Scenario) -> tuple[int, ...]:
    try:
        ids = tuple(int(x) for x in text.split(","))
    except ValueError:
        raise ScenarioError(f"--uav: expected ids like 1 or 1,2,3, got {text!r}") from None
    for i in ids:
        if not 1 <= i <= s.n_uav:
            raise ScenarioError(f"--uav: UAV {i} is not in the scenario (ids 1..{s.n_uav})")
    return ids


def _addresses(text: str | None, what: str) -> tuple[Address, ...]:
    if not text or text == "none":
        return ()
    try:
        return tuple(parse_address(x) for x in text.split(","))
    except ValueError as exc:
        raise ScenarioError(f"{what}: {exc}") from None


def _child_scenario(args: argparse.Namespace) -> Scenario:
    sets = list(args.set or [])
    if args.clock:
        sets.append(f'mavlink.clock="{args.clock}"')
    if args.duration:
        sets.append(f"duration_s={args.duration}")
    s = load_scenario_with(args.scenario, sets)
    if s.plant != "jsbsim":
        raise ScenarioError(f"plant: {s.plant!r}; sitl plant / sitl agent need plant = \"jsbsim\"")
    return s


def _run_child(fn: Any, s: Scenario, opts: Any) -> int:
    exit_on_sigterm()
    try:
        return int(fn(s, opts))
    except LinkError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return EXIT_LINK_FAILED
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED


def cmd_plant(args: argparse.Namespace) -> int:
    s = _child_scenario(args)
    opts = PlantProcessOptions(
        uav_ids=_uav_ids(args.uav, s),
        gcs_peers=_addresses(",".join(args.gcs) if args.gcs else None, "--gcs"),
        part_path=Path(args.part) if args.part else None,
        progress_path=Path(args.progress) if args.progress else None,
    )
    return _run_child(run_plant_process, s, opts)


def cmd_agent(args: argparse.Namespace) -> int:
    s = _child_scenario(args)
    ids = _uav_ids(args.uav, s)
    plants = _addresses(args.plant, "--plant") or tuple(plant_address(s, i) for i in ids)
    if len(plants) != len(ids):
        raise ScenarioError(f"--plant: {len(plants)} addresses for {len(ids)} UAVs")
    bind = _addresses(args.swarm_bind, "--swarm-bind") or (swarm_address(s, ids),)
    if args.swarm_peers is None:  # by hand, one agent per process: every other UAV's default swarm port
        peers = tuple(swarm_address(s, (j,)) for j in range(1, s.n_uav + 1) if j not in ids)
    else:
        peers = _addresses(args.swarm_peers, "--swarm-peers")
    opts = AgentProcessOptions(ids, plants, bind[0], peers, Path(args.part) if args.part else None)
    return _run_child(run_agent_process, s, opts)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario TOML file (plant = \"jsbsim\")")
    p.add_argument("--uav", required=True, help="UAV id(s), e.g. 1 or 1,2,3")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario field (TOML value)")
    p.add_argument("--clock", choices=("lockstep", "wall"), help="override mavlink.clock")
    p.add_argument("--duration", type=float, help="override duration_s [s]")
    p.add_argument("--part", help="write what was flown to this .npz file")


def add_commands(sub: Any) -> None:
    """Register ``sitl plant`` and ``sitl agent`` on the CLI's subparsers."""
    plant = sub.add_parser("plant", help="run JSBSim UAV(s) behind MAVLink endpoint(s) (one port per UAV)")
    _common(plant)
    plant.add_argument("--gcs", action="append", metavar="HOST:PORT",
                       help="also send telemetry to this address (a ground station on udpin:)")
    plant.add_argument("--progress", help=argparse.SUPPRESS)
    plant.set_defaults(func=cmd_plant)
    agent = sub.add_parser("agent", help="run the controller of UAV(s) against their plant endpoint(s)")
    _common(agent)
    agent.add_argument("--plant", metavar="HOST:PORT[,...]",
                       help="plant endpoint(s), one per UAV (default: mavlink.host:plant_base_port + id)")
    agent.add_argument("--swarm-bind", metavar="HOST:PORT", help="this process's swarm-link address")
    agent.add_argument("--swarm-peers", metavar="HOST:PORT[,...]",
                       help="the other agent processes' swarm addresses ('none' for no other process)")
    agent.set_defaults(func=cmd_agent)


def add_run_options(run: argparse.ArgumentParser) -> None:
    """Options of ``sitl run`` used by the jsbsim branch."""
    run.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario field (TOML value)")
    run.add_argument("--plants-per-process", type=int, help="override mavlink.plants_per_process")
    run.add_argument("--agents-per-process", type=int, help="override mavlink.agents_per_process")


__all__ = ["ChildFailedError", "add_commands", "add_run_options", "fly", "load_scenario_with"]
