"""Every command in README.md and docs/*.md runs: a test per page, its commands in the order they stand.

Commands come from fenced ``sh`` / ``bash`` / ``shell`` blocks (and ``python`` blocks, run as scripts) and from
inline code that starts with ``.venv/bin/`` or ``make ``.  Each runs in a scratch folder that looks like a
checkout after ``make`` (``.venv`` is the interpreter's environment, ``scenarios/`` a copy, ``bench/`` and
``tests/`` links), in a shortened form where the full one is long (``SHORTENED``):

- ``sitl run`` and ``sitl compare`` fly 2 s (``--set duration_s=2`` / ``--duration 2``), JSBSim ones on free port
  blocks (base ports 0);
- benchmarks, the Rerun viewer and synopses (a command with ``[options]``, ``a | b`` or a placeholder such as
  ``SCENARIO`` or ``DIR``) run as ``--help``, and every ``--option`` the page names must be in that help;
- ``python -m pytest FILE`` only collects (the file is run by the suite itself); ``make TARGET`` is a dry run.

A page that other documentation adds later is covered by the same extraction.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: Pages whose commands a test of their own runs (a ground station beside a running plant needs a script).
OWN_TEST = {"ground-station.md": "tests/test_ground_station_docs.py"}
PAGES = [p for p in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))] if p.name not in OWN_TEST]
SHELL_LANGS = frozenset({"sh", "bash", "shell", "console"})
PYTHON_LANG = "python"
VENV_PREFIX = ".venv/bin/"
#: The shortened flight of every documented `sitl run` / `sitl compare` [s of sim time].
SHORT_DURATION_S = 2
#: Generous per command: the longest shortened one takes a few seconds.
COMMAND_TIMEOUT_S = 300.0
#: Pages whose commands take tens of seconds (all four methods, several runs, a 1000-UAV scenario): marked slow.
SLOW_PAGES = frozenset({"README.md", "outputs.md", "scenarios.md"})

FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```", re.M | re.S)
INLINE = re.compile(r"`((?:\.venv/bin/|make )[^`]+)`")
#: A word that stands for something the reader fills in (SCENARIO, DIR, HOST:PORT, KEY=VALUE, DIR/x.rrd).
PLACEHOLDER = re.compile(r"(?<![\w./-])[A-Z][A-Z0-9_]*(?=$|[\s:=/\]])")
OPTION = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")
QUOTED = re.compile(r"\"[^\"]*\"|'[^']*'")


@dataclass(frozen=True)
class Command:
    page: str
    text: str
    python: bool = False

    @property
    def words(self) -> list[str]:
        return shlex.split(self.text)


def _join_lines(block: str) -> list[str]:
    """Shell lines of a block: comments dropped, backslash continuations joined."""
    out: list[str] = []
    pending = ""
    for raw in block.splitlines():
        line = re.sub(r"(^|\s)#.*$", "", raw).rstrip()
        if line.endswith("\\"):
            pending += line[:-1] + " "
            continue
        line = (pending + line).strip()
        pending = ""
        if line:
            out.append(" ".join(line.split()))
    return out


def page_commands(path: Path) -> list[Command]:
    """The commands of one page, in the order they stand."""
    text = path.read_text(encoding="utf-8")
    found: list[tuple[int, Command]] = []
    fenced_spans = []
    for m in FENCE.finditer(text):
        fenced_spans.append(m.span())
        lang, body = m.group(1).lower(), m.group(2)
        if lang in SHELL_LANGS:
            found += [(m.start(), Command(path.name, line)) for line in _join_lines(body)]
        elif lang == PYTHON_LANG:
            found.append((m.start(), Command(path.name, body, python=True)))
    for m in INLINE.finditer(text):
        if any(a <= m.start() < b for a, b in fenced_spans):
            continue
        line = " ".join(m.group(1).split())
        if line.rstrip("/") + "/" != VENV_PREFIX:
            found.append((m.start(), Command(path.name, line)))
    return [c for _, c in sorted(found, key=lambda x: x[0])]


def _is_synopsis(text: str) -> bool:
    bare = QUOTED.sub("", text)
    return "[" in bare or " | " in bare or "..." in bare or PLACEHOLDER.search(bare) is not None


def _program(words: list[str]) -> tuple[list[str], list[str]]:
    """(the program, the rest): ``sitl run``, ``python bench/x.py``, ``python -m pytest``, ``rerun``."""
    prog = words[:1]
    rest = words[1:]
    if prog[0].endswith("/python") and rest:
        if rest[0] == "-m":
            prog, rest = prog + rest[:2], rest[2:]
        else:
            prog, rest = prog + rest[:1], rest[1:]
    return prog, rest


def _subcommands(rest: list[str]) -> list[str]:
    """Leading subcommand words (``run``; ``compare | sweep | ...``) up to the first argument."""
    subs = []
    for w in rest:
        if w in ("|", "...") or w.startswith(("-", "[")) or "/" in w or PLACEHOLDER.fullmatch(w.split(":")[0]):
            if w == "|":
                continue
            break
        subs.append(w)
    return subs


@dataclass(frozen=True)
class Plan:
    """What the test runs for one documented command, and the options its output must name."""

    argv: list[str] | None
    shell: str | None = None
    options: tuple[str, ...] = ()


def _jsbsim_ports(scenario: Path) -> list[str]:
    if not scenario.is_file() or tomllib.loads(scenario.read_text()).get("plant") != "jsbsim":
        return []
    return ["--set", "mavlink.plant_base_port=0", "--set", "mavlink.swarm_base_port=0"]  # free blocks, any size


def _helps(prog: list[str], subs: list[str], options: tuple[str, ...]) -> list[Plan]:
    if not subs:
        return [Plan([*prog, "--help"], options=options)]
    return [Plan([*prog, sub, "--help"], options=options if len(subs) == 1 else ()) for sub in subs]


def plan(cmd: Command, cwd: Path) -> list[Plan]:
    """The shortened form of one documented command (SHORTENED in the module docstring)."""
    text = cmd.text
    options = tuple(dict.fromkeys(OPTION.findall(QUOTED.sub("", text))))
    if any(op in text for op in (">", "|&", "&&")) and not _is_synopsis(text):
        return [Plan(None, shell=text)]
    words = cmd.words
    if words[0] == "make":
        return [Plan(["make", "-n", "-f", str(ROOT / "Makefile"), *words[1:]])]
    words[0] = str(cwd / words[0]) if words[0].startswith(VENV_PREFIX) else words[0]
    prog, rest = _program(words)
    name = Path(prog[0]).name
    if _is_synopsis(text):
        return _helps(prog, _subcommands(rest), options)
    if name == "rerun" and rest[:1] != ["rrd"]:
        return [Plan([*prog, "--help"])]  # the viewer: a window, not a command to run here
    if name == "python" and prog[1:2] == ["-m"] and prog[2] == "pytest":
        return [Plan([*prog, *rest, "--collect-only", "-q"])]
    if name == "python" and prog[1].startswith("bench/"):
        return [Plan([*prog, "--help"], options=options)]
    if name == "sitl" and rest[:1] == ["run"]:
        return [Plan([*prog, *rest, "--set", f"duration_s={SHORT_DURATION_S}", "--quiet",
                      *_jsbsim_ports(cwd / rest[1])])]
    if name == "sitl" and rest[:1] == ["compare"]:
        return [Plan([*prog, *rest, "--duration", str(SHORT_DURATION_S), "--quiet"])]
    return [Plan([*prog, *rest])]


def _scratch(tmp: Path) -> Path:
    """A folder that looks like a checkout after `make`: .venv, a copy of scenarios/, bench/ and tests/."""
    (tmp / ".venv").symlink_to(Path(sys.prefix))
    shutil.copytree(ROOT / "scenarios", tmp / "scenarios")
    for name in ("bench", "tests", "pyproject.toml"):
        (tmp / name).symlink_to(ROOT / name)
    return tmp


def _run(cmd: Command, cwd: Path) -> str | None:
    """None when the command works, else what went wrong."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    if cmd.python:
        script = cwd / "docs_example.py"
        script.write_text(cmd.text, encoding="utf-8")
        plans = [Plan([sys.executable, str(script)])]
    else:
        plans = plan(cmd, cwd)
    for p in plans:
        proc = subprocess.run(p.argv if p.argv is not None else ["bash", "-c", p.shell or ""], cwd=cwd, env=env,
                              capture_output=True, text=True, timeout=COMMAND_TIMEOUT_S)
        shown = " ".join(p.argv) if p.argv is not None else p.shell
        if proc.returncode != 0:
            return f"{cmd.text!r}\n  ran {shown!r}: exit {proc.returncode}\n{proc.stderr[-2000:]}"
        missing = [o for o in p.options if o not in proc.stdout + proc.stderr]
        if missing:
            return f"{cmd.text!r}\n  ran {shown!r}: the help does not name {missing}"
    return None


def _page_param(path: Path) -> object:
    marks = [pytest.mark.slow] if path.name in SLOW_PAGES else []
    return pytest.param(path, id=path.name, marks=marks)


def test_the_extraction_finds_the_documented_commands() -> None:
    by_page = {p.name: page_commands(p) for p in PAGES}
    texts = [c.text for cs in by_page.values() for c in cs]
    assert "make run" in texts and "make test" in texts
    assert any(c.python for c in by_page["outputs.md"])
    # a continuation line joins its command, a comment is dropped
    sweeps = [c.text for c in by_page["scenarios.md"] if c.text.startswith(".venv/bin/sitl sweep")]
    assert sweeps and "--set hocbf.k5=2,3" in sweeps[0]
    shell = [c.text for cs in by_page.values() for c in cs if not c.python]
    assert not any("#" in t for t in shell if not t.startswith(".venv/bin/python -m timeit"))


def test_a_synopsis_runs_as_help_and_its_options_are_checked(tmp_path: Path) -> None:
    (p,) = plan(Command("x.md", ".venv/bin/sitl run SCENARIO [--out DIR] [--quiet]"), tmp_path)
    assert p.argv is not None and p.argv[-2:] == ["run", "--help"] and p.options == ("--out", "--quiet")
    bad = Command("x.md", ".venv/bin/sitl run SCENARIO [--no-such-option]")
    assert _run(bad, _scratch(tmp_path)) is not None


@pytest.mark.parametrize("path", [_page_param(p) for p in PAGES])
def test_every_command_of_the_page_works(path: Path, tmp_path: Path) -> None:
    commands = page_commands(path)
    if not commands:
        pytest.skip(f"{path.name} documents no command")
    cwd = _scratch(tmp_path)
    failures = []
    for cmd in commands:
        problem = _run(cmd, cwd)
        if problem is not None:
            failures.append(problem)
    # a documented command that writes a committed file (sitl generate) writes it as committed
    committed = {p.name: p.read_bytes() for p in (ROOT / "scenarios").glob("*.toml")}
    changed = sorted(p.name for p in (cwd / "scenarios").glob("*.toml") if committed.get(p.name, p.read_bytes())
                     != p.read_bytes())
    assert not failures, "\n\n".join(failures)
    assert not changed, f"documented commands wrote scenarios that differ from the committed ones: {changed}"
