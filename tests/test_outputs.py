"""Outputs that cannot be written are refused before anything flies: ``sitl run``, ``sweep``, ``compare`` and
``plot`` with an unwritable ``--out`` exit 2 at once with one line naming the path, and write nothing."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from sitl.commands import EXIT_BAD_INPUT, main
from sitl.outputs import check_out_dir, write_atomic, write_text_atomic
from sitl.schema import ScenarioError

ROOT = Path(__file__).resolve().parent.parent
PAPER = str(ROOT / "scenarios" / "paper_5uav.toml")
JSBSIM = str(ROOT / "scenarios" / "jsbsim_5uav.toml")
#: Refusing a bad folder takes no flight: far less than the runs these commands would fly [s].
REFUSE_WITHIN_S = 2.0


def _kinds(tmp: Path) -> dict[str, Path]:
    """Five kinds of folder that cannot be written, each with the reason the error must name."""
    a_file = tmp / "a_file"
    a_file.write_text("not a folder\n")
    return {
        "under a file": a_file / "out",
        "an existing file": a_file,
        "under /proc": Path("/proc/formation-sitl-out"),
        "a name too long": tmp / ("x" * 300),
        "under /dev/null": Path("/dev/null/out"),
    }


COMMANDS = {
    "run kinematic": lambda out: ["run", PAPER, "--out", str(out), "--quiet"],
    "run jsbsim": lambda out: ["run", JSBSIM, "--out", str(out), "--quiet"],
    "sweep": lambda out: ["sweep", PAPER, "--seeds", "2", "--out", str(out), "--quiet"],
    "compare": lambda out: ["compare", PAPER, "--out", str(out), "--quiet"],
}


@pytest.mark.parametrize("command", list(COMMANDS))
@pytest.mark.parametrize("kind", ["under a file", "an existing file", "under /proc", "a name too long",
                                  "under /dev/null"])
def test_an_unwritable_out_is_refused_at_once(tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str,
                                              kind: str) -> None:
    out = _kinds(tmp_path)[kind]
    before = sorted(tmp_path.rglob("*"))
    t0 = time.perf_counter()
    code = main(COMMANDS[command](out))
    took = time.perf_counter() - t0
    err = capsys.readouterr().err
    assert code == EXIT_BAD_INPUT, err
    assert err.count("\n") == 1 and err.startswith("error: --out ") and str(out) in err, err
    assert took < REFUSE_WITHIN_S, took
    assert sorted(tmp_path.rglob("*")) == before  # nothing written, nothing flown


@pytest.mark.integration  # flies a short run to have something to plot
@pytest.mark.parametrize("kind", ["under a file", "an existing file", "under /proc", "a name too long",
                                  "under /dev/null"])
def test_plot_refuses_an_unwritable_figure_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                  kind: str) -> None:
    run = tmp_path / "run"
    assert main(["run", PAPER, "--out", str(run), "--quiet", "--set", "duration_s=2"]) == 0
    capsys.readouterr()
    out = _kinds(tmp_path)[kind]
    code = main(["plot", str(run), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == EXIT_BAD_INPUT and err.count("\n") == 1 and str(out) in err, err


def test_a_missing_folder_is_made_only_when_written(tmp_path: Path) -> None:
    out = tmp_path / "a" / "b"
    assert check_out_dir(out) == out and not (tmp_path / "a").exists()
    write_text_atomic(out / "x.txt", "x\n")
    assert (out / "x.txt").read_text() == "x\n" and [p.name for p in out.iterdir()] == ["x.txt"]


def test_an_atomic_write_that_fails_leaves_nothing(tmp_path: Path) -> None:
    def fail(fh: object) -> None:
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        write_atomic(tmp_path / "summary.json", fail)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ScenarioError, match="exists and is not a folder"):
        check_out_dir(_kinds(tmp_path)["an existing file"])
