"""The subcommands of ``sitl`` (``sitl.cli`` is the entry point): ``sitl run SCENARIO [--out DIR] [--no-record]
[--plots]``, ``sitl plot DIR``, ``sitl compare SCENARIO [--out DIR] [--disturbance MODEL]`` (the paper's Table 1,
measured), ``sitl sweep``, ``sitl generate``, and the child processes' ``sitl plant`` / ``sitl agent``.

Exit codes: 0 when the run completed (whatever its metrics), 2 with one line on stderr for bad input,
130 when interrupted (the part flown is still summarised).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any

from sitl import mavlink_run
from sitl.cli import EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_LINK_FAILED
from sitl.metrics import summarize, write_json_atomic
from sitl.outputs import check_out_dir, write_text_atomic
from sitl.run import run_scenario
from sitl.scenario import load_scenario
from sitl.schema import ScenarioError
from sitl.tables import DISTURBANCES

#: How many progress updates a run prints.
PROGRESS_STEPS = 20


class _Progress:
    """A one-line progress bar on stderr (only when it is a terminal, else a few plain lines)."""

    def __init__(self, label: str, enabled: bool) -> None:
        self.label, self.enabled, self._last = label, enabled, -1
        self._tty = sys.stderr.isatty()

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        step = done * PROGRESS_STEPS // max(total, 1)
        if step == self._last:
            return
        self._last = step
        bar = "#" * step + "." * (PROGRESS_STEPS - step)
        end = "\r" if self._tty and done < total else "\n"
        if self._tty or step % 5 == 0:
            sys.stderr.write(f"{self.label} [{bar}] {100 * done // max(total, 1):3d}%{end}")
            sys.stderr.flush()


def _fmt(value: Any, spec: str, unit: str = "") -> str:
    """A number of the table, or "n/a" where the summary has none (nothing flown to compute it from)."""
    return "n/a" if value is None else f"{value:{spec}}{unit}"


def _table(summary: dict[str, Any]) -> str:
    s = summary
    status = "completed" if s["completed"] else ("no tick flown" if not s["flown_samples"] else "NOT completed")
    rows = [
        ("scenario", s["scenario"]),
        ("method / plant", f"{s['method']} / {s['plant']}"),
        ("sim time / wall time", f"{s['sim_time_s']:.1f} s / {s['wall_time_s']:.2f} s ({status})"),
        ("min separation (D_s)", f"{_fmt(s['min_separation_m'], '.3f', ' m')} ({s['d_s_m']} m)"),
        ("min obstacle clearance", _fmt(s["min_obstacle_clearance_m"], ".3f", " m")),
        ("collisions", _fmt(s["collisions"], "d")),
        ("max |a| / a_max", f"{_fmt(s['max_abs_a_cmd'], '.3f')} / {s['a_max']}" + (
            "" if s.get("max_abs_a_air_cmd") is None else f" (through the air {s['max_abs_a_air_cmd']:.3f})")),
        ("max |omega| / omega_max", f"{_fmt(s['max_abs_omega_cmd'], '.3f')} / {s['omega_max']}"),
        ("speed range", f"{_fmt(s['speed_min_m_s'], '.3f')} .. {_fmt(s['speed_max_m_s'], '.3f', ' m/s')}"),
        *([] if s.get("wind_max_m_s") is None else
          [("strongest wind flown in", f"{s['wind_max_m_s']:.2f} m/s (steady plus turbulence)")]),
        ("input / speed violations", f"{_fmt(s['input_violations'], 'd')} / {_fmt(s['speed_violations'], 'd')}"),
        ("formation error (final, last 5 s)",
         f"{_fmt(s['final_formation_error_m'], '.4f', ' m')}, "
         f"{_fmt(s['mean_formation_error_last_5s_m'], '.4f', ' m')}"),
        ("observer converged", "never" if s["observer_converged_s"] is None else f"{s['observer_converged_s']} s"),
        ("QP solve p50 / p99",
         f"{_fmt(s['qp_solve_us_p50'], '.1f')} / {_fmt(s['qp_solve_us_p99'], '.1f')} us per agent"),
        ("QP infeasible agent-ticks", f"{_fmt(s['qp_infeasible_count'], 'd')} of {s['agent_ticks']}"),
    ]
    if "process_died" in s:
        died = s["process_died"]
        rows.append(("process died", f"{died['name']} ({died['how']}) after {died['flown_until_s']:.2f} s of sim"))
    rows += residual_rows(summary)
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k.ljust(width)}  {v}" for k, v in rows)


def residual_rows(summary: dict[str, Any]) -> list[tuple[str, str]]:
    """The residual the rows assume, per UAV: p99 / p99.9 / max against the bound, then holds or EXCEEDED."""
    if "residual_per_uav" not in summary:
        return []
    rows = [("residual (rows assume)", summary["residual"])]
    for row in summary["residual_per_uav"]:
        cells = []
        for name, unit in (("a_m_s2", "m/s^2"), ("omega_rad_s", "rad/s")):
            st = row[name]
            if st.get("samples", 0):
                cells.append(f"{name.split('_')[0]} {st['p99']:.3f} / {st['p99_9']:.3f} / {st['max']:.3f} vs "
                             f"{st['bound']:.3f} {unit} ({100 * st['fraction_over']:.2f} % over)")
        rows.append((f"  uav {row['uav']} p99 / p99.9 / max", "; ".join(cells)))
    rows.append(("residual assumption", summary["residual_note"]))
    return rows


def cmd_run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario, args.set or [])
    out = check_out_dir(Path(args.out) if args.out else Path("runs") / scenario.name)
    progress = _Progress(scenario.name, not args.quiet)
    if scenario.plant == "jsbsim":  # plants and agents as separate processes over MAVLink
        flight = mavlink_run.fly(args, out, progress)
    else:
        try:
            flight = mavlink_run.Flight(run_scenario(scenario, progress=progress))
        except KeyboardInterrupt as exc:
            flight = mavlink_run.Flight(exc.run_log, interrupted=True)  # type: ignore[attr-defined]
    summary = summarize(scenario, flight.log) | flight.extra
    write_json_atomic(out / "summary.json", summary)
    for path in _write_artefacts(out, scenario, flight.log, args):
        sys.stdout.write(f"wrote {path}\n")
    sys.stdout.write(_table(summary) + "\n")
    sys.stdout.write(f"wrote {out / 'summary.json'}\n")
    if flight.failure is not None:
        sys.stderr.write(f"error: {flight.failure}; the part every process flew is summarised\n")
        return EXIT_LINK_FAILED
    if flight.interrupted:
        sys.stderr.write(f"interrupted; the part flown is summarised in {out / 'summary.json'}\n")
        return EXIT_INTERRUPTED
    return 0


def _write_artefacts(out: Path, scenario: Any, log: Any, args: argparse.Namespace) -> list[Path]:
    """recording.rrd + runlog.npz (unless --no-record) and the PNG figures (with --plots), beside summary.json;
    nothing for a log with no flown sample (there is nothing to draw)."""
    record, plots = not getattr(args, "no_record", False), getattr(args, "plots", False)
    if not (record or plots) or log.states_missing:
        return []
    from sitl.artefacts import write_run_artefacts

    return write_run_artefacts(out, scenario, log, record=record, plots=plots)


def cmd_plot(args: argparse.Namespace) -> int:
    from sitl.plots import FIGURES_DIR, plot_run_dir

    npz_dir = Path(args.dir)
    if not (npz_dir / "runlog.npz").is_file():
        raise ScenarioError(f"{npz_dir / 'runlog.npz'}: no run data (was the run made with --no-record?)")
    out = check_out_dir(Path(args.out) if args.out else npz_dir / FIGURES_DIR)
    try:
        paths = plot_run_dir(npz_dir, out)
        if args.screenshot:
            from sitl.runfile import RECORDING_NAME
            from sitl.screenshot import screenshot

            paths.append(screenshot(Path(args.dir) / RECORDING_NAME, paths[0].parent / "recording.png"))
    except (FileNotFoundError, RuntimeError) as exc:
        sys.stderr.write(f"error: {exc}\n")
        return EXIT_BAD_INPUT
    for path in paths:
        sys.stdout.write(f"wrote {path}\n")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    """Fly the methods of Table 1 on one scenario and write DIR/table1.md and DIR/table1.json."""
    from dataclasses import replace

    from sitl.compare import (
        COMPARE_METHODS,
        EXTRA_METHODS,
        compare_methods,
        default_methods,
        mavlink_runner,
        write_table,
    )
    from sitl.tables import MAVLINK_METHODS

    scenario = load_scenario(args.scenario, args.set or [])
    known = MAVLINK_METHODS if scenario.plant == "jsbsim" else COMPARE_METHODS + EXTRA_METHODS
    methods = tuple(args.methods.split(",")) if args.methods else default_methods(scenario)
    unknown = [m for m in methods if m not in known]
    if unknown:
        raise ScenarioError(f"--methods: {unknown[0]!r} is not one of {', '.join(known)}")
    sets: list[str] = list(args.set or [])
    if args.duration is not None:
        if not args.duration > 0:
            raise ScenarioError(f"--duration: must be > 0, got {args.duration}")
        scenario = replace(scenario, duration_s=args.duration)
        sets.append(f"duration_s={args.duration!r}")
    model = args.disturbance or scenario.disturbance.model
    out = check_out_dir(Path(args.out) if args.out else Path("runs") / scenario.name / f"compare-{model}")
    runner = mavlink_runner(Path(args.scenario), sets, out / "runs") if scenario.plant == "jsbsim" else None
    command = " ".join(["sitl compare", args.scenario]
                       + ([f"--disturbance {args.disturbance}"] if args.disturbance else [])
                       + ([f"--methods {args.methods}"] if args.methods else [])
                       + ([f"--duration {args.duration:g}"] if args.duration is not None else [])
                       + [f"--set {item}" for item in args.set or []])
    result = compare_methods(scenario, disturbance=args.disturbance, methods=methods,
                             progress=lambda m: _Progress(f"{scenario.name} {m}", not args.quiet), runner=runner)
    paths = write_table(result, out, command)
    sys.stdout.write((out / "table1.md").read_text(encoding="utf-8"))
    for path in paths:
        sys.stdout.write(f"wrote {path}\n")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sitl", description="Formation-flight SITL for fixed-wing UAV swarms")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="fly one scenario and write DIR/summary.json")
    run.add_argument("scenario", help="scenario TOML file")
    run.add_argument("--out", help="output folder (default runs/<scenario name>/)")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument("--no-record", action="store_true",
                     help="do not write DIR/recording.rrd (Rerun) and DIR/runlog.npz")
    run.add_argument("--plots", action="store_true", help="also write PNG figures to DIR/figures/")
    mavlink_run.add_run_options(run)
    run.set_defaults(func=cmd_run)
    plot = sub.add_parser("plot", help="write PNG figures of a run folder (from its runlog.npz)")
    plot.add_argument("dir", help="run folder written by `sitl run`")
    plot.add_argument("--out", help="figure folder (default DIR/figures/)")
    plot.add_argument("--screenshot", action="store_true",
                      help="also a headless-viewer PNG of DIR/recording.rrd (needs a Vulkan driver, e.g. lavapipe)")
    plot.set_defaults(func=cmd_plot)
    comp = sub.add_parser("compare", help="fly the methods of the paper's Table 1 (and dob_hocbf where the scenario "
                          "has its observer), write DIR/table1.{md,json}; JSBSim scenarios fly over MAVLink")
    comp.add_argument("scenario", help="scenario TOML file")
    comp.add_argument("--out", help="output folder (default runs/<scenario name>/compare-<disturbance>/)")
    comp.add_argument("--disturbance", choices=DISTURBANCES, help="override the scenario's disturbance model")
    comp.add_argument("--methods", help="comma-separated subset of robust_hocbf,hocbf_nonrobust,potential_field,dmpc,"
                      "dob_hocbf (a JSBSim scenario: robust_hocbf,hocbf_nonrobust,dob_hocbf)")
    comp.add_argument("--duration", type=float, help="fly only this many seconds (default: the scenario's)")
    comp.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario field (TOML value)")
    comp.add_argument("--quiet", action="store_true", help="no progress bars")
    comp.set_defaults(func=cmd_compare)
    sweep = sub.add_parser("sweep", help="run every combination of seeds and settings; DIR/results.csv, DIR/sweep.md")
    sweep.add_argument("scenario", help="scenario TOML file")
    sweep.add_argument("--seeds", type=int, default=1, help="seeds per setting: the scenario's seed + 0..N-1")
    sweep.add_argument("--set", dest="settings", action="append", default=[], metavar="KEY=V1,V2",
                       help="a dotted scenario key and its values, e.g. hocbf.k4=1,2 (repeatable)")
    sweep.add_argument("--backend", choices=("local", "ray"), default="local",
                       help="local process pool (default) or Ray (pip install '.[ray]')")
    sweep.add_argument("--workers", type=int, help="processes (local) or CPUs of a local Ray instance")
    sweep.add_argument("--ray-address", help="address of a running Ray cluster (default: start a local one)")
    sweep.add_argument("--out", help="output folder (default runs/<scenario name>/sweep/)")
    sweep.add_argument("--quiet", action="store_true", help="no progress bar")
    sweep.set_defaults(func=cmd_sweep)
    mavlink_run.add_commands(sub)
    gen = sub.add_parser("generate", help="write a large-formation scenario file built on a template")
    gen.add_argument("template", help="scenario TOML file whose bounds, gains, leader and disturbance are kept")
    gen.add_argument("--uavs", type=int, required=True, help="number of followers")
    gen.add_argument("--columns", type=int, help="followers per row (default: about sqrt(uavs))")
    gen.add_argument("--spacing-m", type=float, default=12.0, help="grid spacing [m]")
    gen.add_argument("--jitter-m", type=float, default=1.0, help="random start offset from the slot [m]")
    gen.add_argument("--obstacles", type=int, default=0, help="obstacles ahead, each in line with a follower")
    gen.add_argument("--duration-s", type=float, help="run length (default: the template's)")
    gen.add_argument("--seed", type=int, default=1, help="seed of the layout (and of the scenario)")
    gen.add_argument("--out", required=True, help="scenario file to write")
    gen.set_defaults(func=cmd_generate)
    return parser


def cmd_generate(args: argparse.Namespace) -> int:
    import math

    from sitl.generate import grid_formation, scenario_from_dict
    from sitl.tomlio import dumps

    if args.uavs < 1:
        raise ScenarioError(f"--uavs must be >= 1, got {args.uavs}")
    columns = args.columns or max(1, round(math.sqrt(args.uavs)))
    data = grid_formation(Path(args.template), args.uavs, columns, args.spacing_m, args.jitter_m,
                          args.obstacles, args.seed, duration_s=args.duration_s)
    data["seed"] = args.seed
    scenario_from_dict(data)  # the file must load as it is
    out = Path(args.out)
    write_text_atomic(out, f"# Written by `sitl generate` from {Path(args.template).name}\n" + dumps(data))
    sys.stdout.write(f"wrote {out} ({args.uavs} UAVs, {len(data['obstacle'])} obstacles)\n")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from sitl.sweep import SweepError, plan, run_sweep  # imported here: keeps `sitl run` start-up light

    try:
        specs = plan(Path(args.scenario), args.seeds, args.settings)
    except SweepError as exc:
        raise ScenarioError(str(exc)) from exc
    name = load_scenario(args.scenario).name
    out = check_out_dir(Path(args.out) if args.out else Path("runs") / name / "sweep")
    try:
        summaries = run_sweep(specs, out, backend=args.backend, workers=args.workers,
                              ray_address=args.ray_address, progress=_Progress(f"sweep {name}", not args.quiet))
    except SweepError as exc:
        raise ScenarioError(str(exc)) from exc
    unsafe = sum(1 for s in summaries if s.get("collisions", 0) > 0)
    sys.stdout.write(f"{len(summaries)} runs, {unsafe} with collisions; wrote {out / 'results.csv'} "
                     f"and {out / 'sweep.md'}\n")
    return 0


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except ScenarioError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return EXIT_BAD_INPUT
    except mavlink_run.ChildFailedError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return EXIT_LINK_FAILED
    except KeyboardInterrupt:  # before a flight began, or after it was summarised (files are written atomically)
        sys.stderr.write(f"interrupted: sitl {args.command} stopped before it finished\n")
        return EXIT_INTERRUPTED
