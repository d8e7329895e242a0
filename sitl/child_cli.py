"""The ``sitl plant`` and ``sitl agent`` commands: one process of a MAVLink run, started by ``sitl run`` or by hand.

By hand, each prints where it listens and, at the end, what it flew.  Started by ``sitl run`` (``--quiet``), it
adopts the sockets the supervisor bound for it (``--inherit-sockets``) and signs with the run's key, which the
supervisor passes in the environment variable :data:`RUN_KEY_ENV` (never on the command line, where any user of
the machine could read it).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bridge import wire
from bridge.wire import Address, LinkError, parse_address
from sitl.agent_proc import AgentProcessOptions, run_agent_process
from sitl.cli import EXIT_INTERRUPTED, EXIT_LINK_FAILED
from sitl.plant_proc import PlantProcessOptions, run_plant_process
from sitl.ports import plant_address, swarm_address
from sitl.scenario import Scenario, load_scenario
from sitl.schema import ScenarioError
from sitl.supervisor import exit_on_sigterm

#: Environment variable that carries the run's signing key (64 hex digits) from the supervisor to its children.
RUN_KEY_ENV = "SITL_RUN_KEY"


def _uav_ids(text: str, s: Scenario) -> tuple[int, ...]:
    try:
        ids = tuple(int(x) for x in text.split(","))
    except ValueError:
        raise ScenarioError(f"--uav: expected ids like 1 or 1,2,3, got {text!r}") from None
    for i in ids:
        if not 1 <= i <= s.n_uav:
            raise ScenarioError(f"--uav: UAV {i} is not in the scenario (ids 1..{s.n_uav})")
    if len(set(ids)) != len(ids):
        raise ScenarioError(f"--uav: each UAV once, got {text!r}")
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
    if args.speedup:
        sets.append(f"mavlink.speedup={args.speedup}")
    s = load_scenario(args.scenario, sets)
    if s.plant != "jsbsim":
        raise ScenarioError(f"plant: {s.plant!r}; sitl plant / sitl agent need plant = \"jsbsim\"")
    if args.inherit_sockets:
        try:
            wire.INHERITED = wire.InheritedSockets.parse(args.inherit_sockets)
        except ValueError as exc:
            raise ScenarioError(f"--inherit-sockets: {exc}") from None
    return s


def _run_key() -> bytes | None:
    text = os.environ.get(RUN_KEY_ENV, "")
    try:
        return bytes.fromhex(text) if text else None
    except ValueError:
        raise ScenarioError(f"{RUN_KEY_ENV}: not a hex key") from None


def _reporter(args: argparse.Namespace) -> Callable[[str], None] | None:
    if args.quiet:
        return None

    def report(line: str) -> None:
        sys.stdout.write(line + "\n")
        sys.stdout.flush()

    return report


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
        part_path=args.part,
        progress_path=args.progress,
        signing_key=_run_key(),
        report=_reporter(args),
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
    opts = AgentProcessOptions(ids, plants, bind[0], peers, args.part, _run_key(), _reporter(args))
    return _run_child(run_agent_process, s, opts)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario TOML file (plant = \"jsbsim\")")
    p.add_argument("--uav", required=True, help="UAV id(s), e.g. 1 or 1,2,3")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario field (TOML value)")
    p.add_argument("--clock", choices=("lockstep", "wall"), help="override mavlink.clock")
    p.add_argument("--duration", type=float, help="override duration_s [s]")
    p.add_argument("--part", type=Path, help="write what was flown to this .npz file")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.add_argument("--inherit-sockets", help=argparse.SUPPRESS)


def add_commands(sub: Any) -> None:
    """Register ``sitl plant`` and ``sitl agent`` on the CLI's subparsers."""
    plant = sub.add_parser("plant", help="run JSBSim UAV(s) behind MAVLink endpoint(s) (one port per UAV)")
    _common(plant)
    plant.add_argument("--gcs", action="append", metavar="HOST:PORT",
                       help="also send telemetry to this address (a ground station on udpin:)")
    plant.add_argument("--speedup", type=float, metavar="X",
                       help="with --clock wall: fly X sim seconds per wall second (override mavlink.speedup)")
    plant.add_argument("--progress", type=Path, help=argparse.SUPPRESS)
    plant.set_defaults(func=cmd_plant)
    agent = sub.add_parser("agent", help="run the controller of UAV(s) against their plant endpoint(s)")
    _common(agent)
    agent.set_defaults(speedup=None)  # an agent follows its plant's clock
    agent.add_argument("--plant", metavar="HOST:PORT[,...]",
                       help="plant endpoint(s), one per UAV (default: mavlink.host:plant_base_port + id)")
    agent.add_argument("--swarm-bind", metavar="HOST:PORT", help="this process's swarm-link address")
    agent.add_argument("--swarm-peers", metavar="HOST:PORT[,...]",
                       help="the other agent processes' swarm addresses ('none' for no other process)")
    agent.set_defaults(func=cmd_agent)
