"""Child processes of a run: launch, supervision and teardown, with no orphan and no port left behind.

* Every child is started in a session of its own, so a terminal's Ctrl-C (SIGINT to the whole foreground process
  group) reaches only the supervisor, which then stops the children in order; and with ``PR_SET_PDEATHSIG`` =
  SIGTERM (Linux): if the supervisor dies, even by SIGKILL, the kernel tells its children to stop.
* :meth:`ProcessGroup.watch` returns when all children have exited with 0, and raises :class:`ChildFailedError`
  as soon as one exits otherwise (killed, crashed, timed out).
* :meth:`ProcessGroup.close` (also on ``with`` exit, Ctrl-C included) sends SIGTERM to every child still
  running, waits ``term_grace_s``, then SIGKILLs and reaps whatever is left.  Children close their sockets
  in ``finally`` blocks on SIGTERM/SIGINT, and the kernel frees them in any case once a child is reaped.
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from bridge.closing import Closing

log = logging.getLogger(__name__)

#: How often the supervisor looks at its children [s].
WATCH_PERIOD_S = 0.05
#: Time a child gets to exit after SIGTERM before it is killed [s].
TERM_GRACE_S = 3.0
_PR_SET_PDEATHSIG = 1


class ChildFailedError(RuntimeError):
    """A child process exited before the run was over; the message names it and its exit status.

    ``name``, ``pid``, ``returncode`` (negative: the signal) and ``wall_s`` (when it was seen, from the start of
    :meth:`ProcessGroup.watch`) say which and when."""

    def __init__(self, name: str, pid: int, returncode: int, wall_s: float) -> None:
        self.name, self.pid, self.returncode, self.wall_s = name, pid, returncode, wall_s
        super().__init__(f"{name} (pid {pid}) stopped with {self.how}")

    @property
    def how(self) -> str:
        code = self.returncode
        return f"signal {-code} ({signal.Signals(-code).name})" if code < 0 else f"exit code {code}"


def _die_with_parent() -> None:  # runs in the child between fork and exec
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


@dataclass(frozen=True)
class ChildSpec:
    """One child: a name for messages, its command line, file descriptors it inherits (sockets bound for it) and
    environment variables it gets beyond the supervisor's."""

    name: str
    argv: tuple[str, ...]
    pass_fds: tuple[int, ...] = ()
    env: tuple[tuple[str, str], ...] = ()


class ProcessGroup(Closing):
    """The children of one run."""

    def __init__(self, term_grace_s: float = TERM_GRACE_S) -> None:
        self.term_grace_s = term_grace_s
        self.children: list[tuple[ChildSpec, subprocess.Popen[bytes]]] = []

    def start(self, spec: ChildSpec) -> subprocess.Popen[bytes]:
        env = {**os.environ, **dict(spec.env)} if spec.env else None
        proc = subprocess.Popen(list(spec.argv), preexec_fn=_die_with_parent, start_new_session=True,
                                pass_fds=spec.pass_fds, env=env)
        self.children.append((spec, proc))
        log.info("started %s (pid %d)", spec.name, proc.pid)
        return proc

    def start_all(self, specs: Sequence[ChildSpec]) -> None:
        for spec in specs:
            self.start(spec)

    @property
    def pids(self) -> list[int]:
        return [p.pid for _, p in self.children]

    def watch(self, tick: Callable[[], None] | None = None) -> None:
        """Block until every child exited with 0; ChildFailedError when one did not."""
        start = time.monotonic()
        while True:
            running = 0
            for spec, proc in self.children:
                code = proc.poll()
                if code is None:
                    running += 1
                elif code != 0:
                    raise ChildFailedError(spec.name, proc.pid, code, time.monotonic() - start)
            if running == 0:
                return
            if tick is not None:
                tick()
            time.sleep(WATCH_PERIOD_S)

    def wait_any_exit(self, names: Callable[[str], bool], timeout_s: float) -> None:
        """Wait up to ``timeout_s`` [s] while every child whose name ``names`` accepts is still running."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if any(proc.poll() is not None for spec, proc in self.children if names(spec.name)):
                return
            time.sleep(WATCH_PERIOD_S)

    def close(self) -> None:
        """Stop every child still running (SIGTERM, then SIGKILL after the grace period) and reap all."""
        alive = [(s, p) for s, p in self.children if p.poll() is None]
        for _, proc in alive:
            proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + self.term_grace_s
        for spec, proc in alive:
            try:
                proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("%s (pid %d) ignored SIGTERM; killing it", spec.name, proc.pid)
                proc.kill()
                proc.wait()
        for _, proc in self.children:
            proc.wait()


def exit_on_sigterm() -> None:
    """In a child: the first SIGTERM becomes SystemExit and the first SIGINT KeyboardInterrupt, so ``finally``
    blocks run (sockets closed, parts written); from then on both are ignored, so a second signal cannot cut the
    writing of a part short."""

    def _handler(signum: int, frame: object) -> None:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, _handler)
    signal.signal(signal.SIGINT, _handler)
