"""Mutation check: apply each formula mutation of a fixed list, one at a time, to a temporary copy of the
repository, run the non-slow tests there and print which tests kill (fail under) each mutation.

    python bench/mutations.py [--all] [--only NAME ...] [--markdown FILE] [--list]

A mutation is an exact text patch (old -> new) of one file; a patch that does not apply exactly once is reported
as such, so the list cannot silently go stale.  The working tree is never written to: the files the git index
knows (plus new, not ignored ones) are copied into a temporary folder per mutation, the patch is applied to the
copy, and pytest runs in the copy with the copy first on the import path.  A check at the end confirms that the
working tree's patched files are unchanged.

By default the tests are the non-slow unit, property and closed-loop tests of the mathematics
(:data:`DEFAULT_TESTS`); ``--all`` runs every non-slow test (``-m "not slow"``), which takes several times as
long.  An unmutated copy is tested first: a test that fails there is not counted as a kill.
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
log = logging.getLogger("mutations")

#: The non-slow test files that check formulas and the closed loop on the kinematic plant.
DEFAULT_TESTS = (
    "tests/test_hocbf.py",
    "tests/test_qp.py",
    "tests/test_nominal.py",
    "tests/test_graph_observer.py",
    "tests/test_metrics.py",
    "tests/test_closed_loop.py",
    "tests/test_scenario.py",
    "tests/test_head_on.py",
    "tests/test_baselines.py",
    "tests/test_compare.py",
    "tests/test_scale.py",
    "tests/test_sampled_data.py",
)
#: pytest's marker expression for "non-slow".
NON_SLOW = "not slow"
#: Generous per-mutation limit [s]: a mutation that makes a run hang counts as killed by the timeout.
RUN_TIMEOUT_S = 3600.0
#: Test names shown per mutation in the table (the count is always complete).
SHOWN_TESTS = 4


@dataclass(frozen=True)
class Mutation:
    """One formula mutation: in ``path``, the text ``old`` (present exactly once) becomes ``new``."""

    name: str
    path: str
    old: str
    new: str
    what: str


MUTATIONS: tuple[Mutation, ...] = (
    Mutation("observer_b_v1_halved", "controller/observer.py",
             "np.array([p.b_v1, p.b_theta1])", "np.array([0.5 * p.b_v1, p.b_theta1])",
             "observer: super-twisting gain b_v1 halved"),
    Mutation("observer_b_theta2_halved", "controller/observer.py",
             "np.array([p.b_v2, p.b_theta2])", "np.array([p.b_v2, 0.5 * p.b_theta2])",
             "observer: super-twisting gain b_theta2 halved"),
    Mutation("obstacle_safe_radius_without_margin", "sitl/scenario.py",
             "o.radius_m + o.margin_m for o in self.obstacle", "o.radius_m for o in self.obstacle",
             "obstacle safe radius D_sO taken as the radius, without the margin"),
    Mutation("nominal_k3_own_speed", "controller/nominal.py",
             "params.k3 * est.speed_m_s *", "params.k3 * speed_m_s *",
             "nominal law: k3 term with the UAV's own speed instead of the estimated leader speed"),
    Mutation("nominal_filter_time_constant_halved", "controller/nominal.py",
             "decay = np.exp(-dt_s)", "decay = np.exp(-2.0 * dt_s)",
             "nominal law: filter time constant 0.5 s instead of 1 s"),
    Mutation("pairwise_separation_skips_last_pair", "sitl/metrics.py",
             "    iu, ju = np.triu_indices(n, 1)\n",
             "    iu, ju = np.triu_indices(n, 1)\n    iu, ju = iu[:-1], ju[:-1]\n",
             "metrics: pairwise_separation leaves out the last pair"),
    Mutation("all_pairs_fallback_skips_last_uav", "sitl/metrics.py",
             "best = min(best, float(dist.min()))", "best = min(best, float(dist[:-1, :-1].min()))",
             "metrics: the all-pairs fallback of separation_events leaves out the last UAV's pairs"),
    Mutation("separation_episodes_drop_the_last", "sitl/metrics.py",
             "    episodes += [SeparationEpisode(p[0], p[1], a, t_n, low) for p, (a, low) in open_eps.items()]\n", "",
             "metrics: a separation violation still open at the end of the run is not counted"),
    Mutation("printed_bearing", "controller/hocbf.py",
             "phi = np.arctan2(dp[..., 1], dp[..., 0])", "phi = np.arctan2(-dp[..., 1], -dp[..., 0])",
             "rows: the paper's printed bearing atan2(y_j - y_i, x_j - x_i) (towards the other body)"),
    Mutation("printed_da_term", "controller/hocbf.py",
             "- params.da_max_m_s2 * np.abs(1.0 - abs_d)", "- params.da_max_m_s2 * (1.0 - abs_d)",
             "rows: the paper's printed -da_max (1 - |D|) instead of -da_max |1 - |D||"),
    Mutation("kink_band_removed", "controller/hocbf.py",
             "kink_band_rad: float = KINK_BAND_RAD", "kink_band_rad: float = 0.0",
             "rows: the paper's |D| with sgn(0) = 0 (no rounding at D = 0)"),
    Mutation("dw_term_dropped", "controller/hocbf.py",
             "        - params.dw_max_rad_s * vi * np.abs(slope)\n", "",
             "rows: the course-rate disturbance term -dw_max v_i |H'| left out"),
    Mutation("speed_row_da_sign", "controller/hocbf.py",
             "c = -np.abs(dv) * params.da_max_m_s2 + 0.5 * params.k6 * h_v",
             "c = np.abs(dv) * params.da_max_m_s2 + 0.5 * params.k6 * h_v",
             "speed row: the disturbance term added instead of removed"),
    Mutation("qp_replaced_by_clipping", "controller/qp.py",
             "            u[idx], ok[idx] = self._project(u_nom, rows, speed_c, lo, hi, idx)\n",
             "            u[idx] = np.clip(u_nom[idx], [-p.a_max_m_s2, -p.omega_max_rad_s],"
             " [p.a_max_m_s2, p.omega_max_rad_s])\n            ok[idx] = True\n",
             "QP: the exact solver replaced by clipping u_nom to the box"),
)


@dataclass(frozen=True)
class Outcome:
    """Result of one run of the tests in a copy: failed test ids, how many ran, wall time [s], a note."""

    failed: tuple[str, ...]
    n_tests: int
    wall_s: float
    note: str = ""


def tracked_files(root: Path) -> list[str]:
    """Paths (relative to root) git knows or would add: the index plus untracked files that are not ignored."""
    out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"], cwd=root,
                         check=True, capture_output=True).stdout
    return sorted({p for p in out.decode().split("\0") if p and (root / p).is_file()})


def copy_tree(root: Path, dest: Path, files: list[str]) -> None:
    for rel in files:
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(root / rel, target)


def apply(m: Mutation, tree: Path) -> None:
    """Patch the copy in ``tree``; raises ValueError naming the mutation when the patch does not apply once."""
    path = tree / m.path
    text = path.read_text(encoding="utf-8")
    count = text.count(m.old)
    if count != 1:
        raise ValueError(f"{m.name}: the text to mutate occurs {count} times in {m.path} (must be once)")
    path.write_text(text.replace(m.old, m.new), encoding="utf-8")


def copy_env(tree: Path) -> dict[str, str]:
    """The environment that puts ``tree`` first on the import path."""
    return {**os.environ, "PYTHONPATH": str(tree) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def imports_from(tree: Path) -> bool:
    """Whether Python started in ``tree`` imports the project's packages from the copy (not an installed tree)."""
    probe = "import controller, sitl; print(controller.__file__); print(sitl.__file__)"
    out = subprocess.run([sys.executable, "-c", probe], cwd=tree, env=copy_env(tree), capture_output=True,
                         text=True, check=False).stdout.split()
    return len(out) == 2 and all(Path(p).resolve().is_relative_to(tree.resolve()) for p in out)


def run_tests(tree: Path, tests: list[str], marker: str) -> Outcome:
    """pytest in ``tree`` with ``tree`` first on the import path; failures and errors from its JUnit report."""
    report = tree / "mutation-report.xml"
    env = copy_env(tree)
    cmd = [sys.executable, "-m", "pytest", "-q", "-m", marker, "-p", "no:cacheprovider", f"--junitxml={report}",
           *tests]
    t0 = time.monotonic()
    try:
        subprocess.run(cmd, cwd=tree, env=env, capture_output=True, timeout=RUN_TIMEOUT_S, check=False)
    except subprocess.TimeoutExpired:
        return Outcome(("(timeout)",), 0, time.monotonic() - t0, "timed out")
    wall = time.monotonic() - t0
    if not report.exists():
        return Outcome(("(no report: pytest did not run)",), 0, wall, "no report")
    failed, n = [], 0
    for case in ET.parse(report).getroot().iter("testcase"):
        n += 1
        if case.find("failure") is not None or case.find("error") is not None:
            module = case.get("classname", "").rsplit(".", 1)[-1]
            failed.append(f"{module}::{case.get('name')}")
    return Outcome(tuple(failed), n, wall)


def digest(paths: list[Path]) -> str:
    h = hashlib.sha256()
    for p in paths:
        h.update(p.read_bytes())
    return h.hexdigest()


def markdown(rows: list[tuple[Mutation, Outcome | str]], baseline: Outcome, tests_label: str) -> str:
    lines = [
        f"Tests run per mutation: {tests_label} ({baseline.n_tests} tests, "
        f"{len(baseline.failed)} failing unmutated).",
        "",
        "| mutation | file | what it changes | killed by | tests that fail (first few) |",
        "|---|---|---|---|---|",
    ]
    for m, res in rows:
        what = m.what.replace("|", "\\|")  # a bar inside a table cell must be escaped
        if isinstance(res, str):
            lines.append(f"| `{m.name}` | `{m.path}` | {what} | not applied | {res} |")
            continue
        shown = ", ".join(f"`{t}`" for t in res.failed[:SHOWN_TESTS]) + (" ..." if len(res.failed) > SHOWN_TESTS
                                                                          else "")
        lines.append(f"| `{m.name}` | `{m.path}` | {what} | {len(res.failed)} | {shown or '**survives**'} |")
    lines += ["", "Every killing test, per mutation:", ""]
    for m, res in rows:
        if not isinstance(res, str):
            lines.append(f"- `{m.name}`: " + (", ".join(f"`{t}`" for t in res.failed) or "none"))
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--all", action="store_true", help='run every non-slow test (-m "not slow") per mutation')
    ap.add_argument("--only", nargs="+", metavar="NAME", help="run only these mutations")
    ap.add_argument("--markdown", type=Path, help="also write the table to this Markdown file")
    ap.add_argument("--list", action="store_true", help="list the mutations and exit")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    chosen = [m for m in MUTATIONS if not args.only or m.name in args.only]
    if args.list or not chosen:
        for m in MUTATIONS:
            print(f"{m.name:40s} {m.path:26s} {m.what}")
        return 0 if chosen or args.list else 2
    tests = ["tests"] if args.all else [t for t in DEFAULT_TESTS if (ROOT / t).is_file()]
    label = 'every non-slow test (`-m "not slow"`)' if args.all else "the non-slow tests of " + ", ".join(
        f"`{t}`" for t in tests)
    files = tracked_files(ROOT)
    watched = sorted({ROOT / m.path for m in MUTATIONS})
    before = digest(watched)
    with tempfile.TemporaryDirectory(prefix="mutation-base-") as tmp:
        base_tree = Path(tmp)
        copy_tree(ROOT, base_tree, files)
        if not imports_from(base_tree):
            log.error("a copy does not import its own packages (an installed tree comes first): nothing checked")
            return 1
        baseline = run_tests(base_tree, tests, NON_SLOW)
    log.info("unmutated: %d tests, %d failing, %.0f s", baseline.n_tests, len(baseline.failed), baseline.wall_s)
    if baseline.n_tests == 0:
        log.error("the unmutated copy ran no test: %s", baseline.note or "see pytest")
        return 1
    pre_failing = set(baseline.failed)
    rows: list[tuple[Mutation, Outcome | str]] = []
    for m in chosen:
        with tempfile.TemporaryDirectory(prefix=f"mutation-{m.name}-") as tmp:
            tree = Path(tmp)
            copy_tree(ROOT, tree, files)
            try:
                apply(m, tree)
            except ValueError as exc:
                log.error("%s", exc)
                rows.append((m, str(exc)))
                continue
            res = run_tests(tree, tests, NON_SLOW)
        kills = tuple(t for t in res.failed if t not in pre_failing)
        res = Outcome(kills, res.n_tests, res.wall_s, res.note)
        rows.append((m, res))
        log.info("%-40s killed by %3d  (%.0f s)  %s", m.name, len(kills), res.wall_s, ", ".join(kills[:SHOWN_TESTS]))
    if digest(watched) != before:
        log.error("the working tree's files changed during the run: this must not happen")
        return 1
    table = markdown(rows, baseline, label)
    print(table)
    if args.markdown:
        args.markdown.write_text(table, encoding="utf-8")
    survivors = [m.name for m, r in rows if isinstance(r, str) or not r.failed]
    if survivors:
        log.warning("not killed or not applied: %s", ", ".join(survivors))
    return 1 if survivors else 0


if __name__ == "__main__":
    raise SystemExit(main())
