"""Parameter and seed sweeps: every combination a run, on a local process pool or on Ray.

A sweep is a scenario file, a number of seeds (seed = the scenario's seed + k, k = 0..N-1) and any number of
``key=v1,v2,...`` settings, where ``key`` is a dotted path into the scenario's tables (``hocbf.k4``,
``disturbance.model``, ``uav.0.speed_m_s``) and each value is read as a TOML value (``2``, ``0.5``, ``true``,
or a bare word as a string).  Each combination is checked like a scenario file before anything runs.

Output in DIR: ``runs/<run id>/summary.json`` for every run (kept; a run whose summary exists is skipped, so an
interrupted sweep resumes), ``results.csv`` (one row per run: the settings and the summary's fields) and
``sweep.md`` (aggregates per combination of settings, over the seeds).
"""

from __future__ import annotations

import copy
import csv
import io
import itertools
import json
import logging
import math
import os
import re
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sitl.generate import scenario_from_dict
from sitl.metrics import summarize, write_json_atomic
from sitl.outputs import check_out_dir, write_text_atomic
from sitl.overrides import KEY_PATTERN, assign, parse_value, read_table
from sitl.run import run_scenario
from sitl.schema import ScenarioError
from sitl.tables import AUTO_PORT

log = logging.getLogger(__name__)

BACKENDS = ("local", "ray")
#: Summary fields that depend on the machine, not on the run; left out when results are compared.
TIMING_FIELDS = ("wall_time_s", "real_time_factor", "qp_solve_us_p50", "qp_solve_us_p99")
#: Summary fields aggregated in sweep.md: (field, how).
AGGREGATES = (
    ("collisions", "sum"),
    ("min_separation_m", "min"),
    ("min_obstacle_clearance_m", "min"),
    ("input_violations", "sum"),
    ("speed_violations", "sum"),
    ("qp_infeasible_count", "sum"),
    ("mean_formation_error_last_5s_m", "mean"),
    ("observer_converged_s", "max"),
    ("real_time_factor", "mean"),
)

ProgressFn = Callable[[int, int], None]


class SweepError(ValueError):
    """A sweep was asked for something impossible; the message names the setting."""


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: its id (also its folder name), settings and the full scenario table."""

    run_id: str
    settings: tuple[tuple[str, Any], ...]
    table: dict[str, Any]


def parse_setting(text: str) -> tuple[str, list[Any]]:
    """``key=v1,v2`` -> (key, [v1, v2]) with each value read as TOML (a bare word is a string)."""
    if "=" not in text:
        raise SweepError(f"--set {text!r}: expected key=v1,v2,...")
    key, _, values = text.partition("=")
    key = key.strip()
    if not KEY_PATTERN.fullmatch(key):
        raise SweepError(f"--set {text!r}: {key!r} is not a dotted key")
    out = []
    for raw in values.split(","):
        raw = raw.strip()
        if not raw:
            raise SweepError(f"--set {text!r}: empty value")
        out.append(parse_value(raw))
    return key, out


def plan(scenario_path: Path, seeds: int, settings: Iterable[str]) -> list[RunSpec]:
    """Every combination of the settings and seeds, each checked as a scenario (raises ScenarioError)."""
    if seeds < 1:
        raise SweepError(f"--seeds must be >= 1, got {seeds}")
    base = read_table(scenario_path)
    parsed = [parse_setting(t) for t in settings]
    keys = [k for k, _ in parsed]
    if len(set(keys)) != len(keys) or "seed" in keys:
        raise SweepError("--set: each key once, and not 'seed' (use --seeds)")
    specs = []
    for combo in itertools.product(*[v for _, v in parsed]):
        for k in range(seeds):
            table = copy.deepcopy(base)
            for key, value in zip(keys, combo, strict=True):
                assign(table, key, value)
            table["seed"] = int(base.get("seed", 0)) + k
            pairs = (*zip(keys, combo, strict=True), ("seed", table["seed"]))
            run_id = ",".join(f"{key}={_plain(value)}" for key, value in pairs)
            try:
                scenario_from_dict(table)
            except ScenarioError as exc:
                raise ScenarioError(f"sweep run {run_id}: {exc}") from exc
            specs.append(RunSpec(run_id=run_id, settings=tuple(pairs), table=table))
    return specs


def _plain(value: Any) -> str:
    return re.sub(r"[^A-Za-z0-9_.+-]", "_", str(value))


def _fly_mavlink(spec: RunSpec, run_dir: Path, concurrent_runs: int) -> dict[str, Any]:
    """A ``plant = "jsbsim"`` run of a sweep: plant and agent processes over MAVLink, on a free block of ports
    (:mod:`sitl.ports`), one of ``concurrent_runs`` at a time on the machine."""
    from sitl import mavlink_run  # imported here: the kinematic sweep does not need the MAVLink stack
    from sitl.tomlio import dumps

    table = copy.deepcopy(spec.table)
    table.setdefault("mavlink", {}).update(plant_base_port=AUTO_PORT, swarm_base_port=AUTO_PORT)
    s = scenario_from_dict(table)
    path = write_text_atomic(run_dir / "scenario.toml", dumps(table))
    flight = mavlink_run.run_mavlink(s, path, [], run_dir, concurrent_runs=concurrent_runs)
    if flight.interrupted:
        raise KeyboardInterrupt
    return summarize(s, flight.log) | flight.extra


def run_one(spec: RunSpec, out_dir: str, concurrent_runs: int = 1) -> dict[str, Any]:
    """Fly one run and write its summary; returns the summary (with the sweep's settings added).

    A ``plant = "jsbsim"`` scenario flies over MAVLink (``sitl.mavlink_run``) with its parts in the run's folder;
    ``concurrent_runs`` is how many runs the sweep flies at once (its processes' lockstep waits poll only when
    all of theirs fit on the CPUs).
    """
    s = scenario_from_dict(spec.table)
    if s.plant == "jsbsim":
        summary = _fly_mavlink(spec, Path(out_dir) / "runs" / spec.run_id, concurrent_runs)
    else:
        summary = summarize(s, run_scenario(s))
    summary["sweep"] = {"run_id": spec.run_id, **{k: v for k, v in spec.settings}}
    write_json_atomic(Path(out_dir) / "runs" / spec.run_id / "summary.json", summary)
    return summary


def _done(spec: RunSpec, out: Path) -> dict[str, Any] | None:
    path = out / "runs" / spec.run_id / "summary.json"
    if not path.exists():
        return None
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
    return summary if summary.get("completed") else None


def run_sweep(
    specs: list[RunSpec],
    out: Path,
    backend: str = "local",
    workers: int | None = None,
    ray_address: str | None = None,
    progress: ProgressFn | None = None,
) -> list[dict[str, Any]]:
    """Run the specs not done yet; write results.csv and sweep.md; returns every run's summary, in plan order."""
    if backend not in BACKENDS:
        raise SweepError(f"--backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    check_out_dir(out)
    results: dict[str, dict[str, Any]] = {}
    todo = []
    for spec in specs:
        done = _done(spec, out)
        if done is None:
            todo.append(spec)
        else:
            results[spec.run_id] = done
    if todo:
        log.info("%d of %d runs to do (%d done before)", len(todo), len(specs), len(specs) - len(todo))
    n_workers = workers or os.cpu_count() or 1

    def tick() -> None:
        if progress is not None:
            progress(len(results), len(specs))

    tick()
    if todo and backend == "local":
        concurrent = min(n_workers, len(todo))
        with ProcessPoolExecutor(max_workers=concurrent) as pool:
            futures = {pool.submit(run_one, spec, str(out), concurrent): spec for spec in todo}
            for fut in as_completed(futures):
                results[futures[fut].run_id] = fut.result()
                tick()
    elif todo:
        _run_on_ray(todo, out, n_workers, ray_address, results, tick)
    ordered = [results[s.run_id] for s in specs]
    write_results(ordered, specs, out)
    return ordered


def _run_on_ray(todo: list[RunSpec], out: Path, n_workers: int, address: str | None,
                results: dict[str, dict[str, Any]], tick: Callable[[], None]) -> None:
    try:
        import ray
    except ImportError as exc:
        raise SweepError("--backend ray needs the optional extra: make ray, or pip install '.[ray]'") from exc
    started = not ray.is_initialized()
    if started:
        kwargs: dict[str, Any] = {"address": address} if address else {"num_cpus": n_workers}
        ray.init(include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING, **kwargs)
    try:
        remote = ray.remote(run_one)
        concurrent = min(n_workers, len(todo))  # per machine at most; fewer when a cluster spreads them
        pending = {remote.remote(spec, str(out), concurrent): spec for spec in todo}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                results[pending.pop(ref).run_id] = ray.get(ref)
                tick()
    finally:
        if started:
            ray.shutdown()


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            flat.update(_flatten(v, key + "."))
        elif isinstance(v, list):
            flat[key] = json.dumps(v)
        else:
            flat[key] = v
    return flat


def write_results(summaries: list[dict[str, Any]], specs: list[RunSpec], out: Path) -> None:
    """results.csv (one row per run) and sweep.md (aggregates over seeds), both written atomically."""
    rows = [_flatten(s) for s in summaries]
    fields: list[str] = []
    for row in rows:
        fields.extend(k for k in row if k not in fields)
    table = io.StringIO(newline="")
    writer = csv.DictWriter(table, fieldnames=fields)
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(out / "results.csv", table.getvalue())
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for spec, summary in zip(specs, summaries, strict=True):
        groups.setdefault(tuple((k, v) for k, v in spec.settings if k != "seed"), []).append(summary)
    lines = [f"# Sweep: {summaries[0]['scenario'] if summaries else ''}", "",
             f"{len(summaries)} runs; aggregates over the seeds of each setting.", ""]
    head = ["setting", "runs", "runs with collisions"] + [f"{f} ({how})" for f, how in AGGREGATES]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key, group in groups.items():
        label = ", ".join(f"{k}={v}" for k, v in key) or "(scenario as is)"
        cells = [label, str(len(group)), str(sum(1 for g in group if g.get("collisions", 0) > 0))]
        cells += [_aggregate([g.get(f) for g in group], how) for f, how in AGGREGATES]
        lines.append("| " + " | ".join(cells) + " |")
    write_text_atomic(out / "sweep.md", "\n".join(lines) + "\n")


def _aggregate(values: list[Any], how: str) -> str:
    nums = [float(v) for v in values if isinstance(v, (int, float)) and math.isfinite(float(v))]
    if not nums:
        return "-"
    if how == "sum":
        return f"{sum(nums):g}"
    if how == "min":
        return f"{min(nums):.4g}"
    if how == "max":
        return f"{max(nums):.4g}"
    return f"{sum(nums) / len(nums):.4g}"
