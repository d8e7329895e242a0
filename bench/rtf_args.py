"""The command line of the real-time-factor benches (``bench/sitl_rtf.py``, ``bench/jsbsim_scale.py``): the
scenario, its length, the repeats, and the groupings ``PxA`` (plants x agents per process) of the MAVLink runs."""

from __future__ import annotations

import argparse

from sitl.scenario import Scenario


def rtf_parser(description: str, scenario: str, example_groupings: str) -> argparse.ArgumentParser:
    """The parser of the options both benches take (``scenario``: the default file; ``example_groupings``: the
    example in the help of ``--groupings``); a bench adds its own."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--scenario", default=scenario)
    parser.add_argument("--duration", type=float, help="override duration_s [s] (default: the scenario's)")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--groupings", default="", help=f"plants x agents per process, e.g. {example_groupings} "
                        "(default: the scenario's)")
    return parser


def parse_groupings(text: str, s: Scenario) -> list[tuple[int, int]]:
    """(plants, agents) per process of each ``PxA`` in the comma-separated ``text``; empty: the scenario's."""
    return [tuple(int(x) for x in g.split("x")) for g in text.split(",") if g] or [
        (s.mavlink.plants_per_process, s.mavlink.agents_per_process)]
