"""Timing of a MAVLink run: control ticks, their sim time on the wire, lockstep waits and wall-clock pacing.

Tick k holds sim time k * dt.  On the wire it is ``time_boot_ms = k * dt_ms`` (dt a whole number of ms) or
``time_usec = k * dt_us``.  In ``lockstep`` a plant publishes tick k's telemetry, then waits until the command
stamped with tick k has arrived before it steps; an agent waits for tick k's telemetry and for the swarm
messages it needs.  Nothing depends on arrival times, so a run is repeatable bit for bit.  A side that waits
longer than ``resend_s`` sends its last packets again (a lost datagram costs a delay, never a deadlock); after
``timeout_s`` it gives up with :class:`~bridge.wire.LinkError`.  A lockstep wait may poll without sleeping for
its first ``spin_s``: the hand-over between a plant and its agent then costs no process wake-up (tens of
microseconds each, twice a tick), at the price of a busy core while waiting.  In ``wall`` mode tick k starts at
wall time start + k * dt and nobody waits for anybody (for ground stations and people).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

LOCKSTEP = "lockstep"
WALL = "wall"
CLOCKS = (LOCKSTEP, WALL)
US_PER_MS = 1000
MS_PER_S = 1000


@dataclass(frozen=True)
class TickClock:
    """Control period ``dt_ms`` [ms] and the waiting rules of one run: resend after ``resend_s``, give up after
    ``timeout_s``, and poll without sleeping for the first ``spin_s`` of a lockstep wait [s of wall time]."""

    dt_ms: int
    mode: str = LOCKSTEP
    resend_s: float = 0.5
    timeout_s: float = 20.0
    spin_s: float = 0.0

    def __post_init__(self) -> None:
        if self.dt_ms <= 0:
            raise ValueError(f"TickClock.dt_ms must be > 0, got {self.dt_ms}")
        if self.mode not in CLOCKS:
            raise ValueError(f"TickClock.mode must be one of {CLOCKS}, got {self.mode!r}")
        if not 0.0 <= self.spin_s < float("inf"):
            raise ValueError(f"TickClock.spin_s must be a finite number >= 0, got {self.spin_s}")

    @property
    def lockstep_spin_s(self) -> float:
        """How long a wait polls before it sleeps [s]: ``spin_s`` in lockstep, 0 in wall mode (pacing waits)."""
        return self.spin_s if self.mode == LOCKSTEP else 0.0

    @staticmethod
    def from_seconds(dt_s: float, mode: str = LOCKSTEP, resend_s: float = 0.5, timeout_s: float = 20.0,
                     spin_s: float = 0.0) -> TickClock:
        dt_ms = round(dt_s * MS_PER_S)
        if abs(dt_ms - dt_s * MS_PER_S) > 1e-9:
            raise ValueError(f"control period {dt_s} s is not a whole number of milliseconds")
        return TickClock(dt_ms, mode, resend_s, timeout_s, spin_s)

    @property
    def lockstep(self) -> bool:
        return self.mode == LOCKSTEP

    @property
    def dt_s(self) -> float:
        return self.dt_ms / MS_PER_S

    @property
    def dt_us(self) -> int:
        return self.dt_ms * US_PER_MS

    def time_ms(self, tick: int) -> int:
        return tick * self.dt_ms

    def time_us(self, tick: int) -> int:
        return tick * self.dt_us

    def time_s(self, tick: int) -> float:
        """Sim time of tick k [s], exactly as the in-process loop computes it (k * dt)."""
        return tick * self.dt_s

    def tick_of_ms(self, time_ms: int) -> int:
        return time_ms // self.dt_ms

    def tick_of_us(self, time_us: int) -> int:
        return time_us // self.dt_us


class WallPacer:
    """Sleeps so that tick k starts at start + k * dt of wall time (``wall`` mode)."""

    def __init__(self, dt_s: float, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.dt_s = dt_s
        self._clock = clock
        self._sleep = sleep
        self._start = clock()

    def remaining(self, tick: int) -> float:
        """Wall time left until tick k is due [s] (negative when late)."""
        return self._start + tick * self.dt_s - self._clock()


class Deadline:
    """Tracks one lockstep wait: when to resend and when to give up."""

    def __init__(self, clock: TickClock, what: str, monotonic: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._now = monotonic
        self.what = what
        self.start = monotonic()
        self._next_resend = self.start + clock.resend_s
        self.resends = 0

    def slice_s(self) -> float:
        """How long the next select() may sleep [s]."""
        return max(0.0, self._next_resend - self._now())

    def due_resend(self) -> bool:
        now = self._now()
        if now < self._next_resend:
            return False
        self._next_resend = now + self._clock.resend_s
        self.resends += 1
        return True

    def expired(self) -> bool:
        return self._now() - self.start > self._clock.timeout_s

    def message(self) -> str:
        kind = "lockstep" if self._clock.lockstep else "wall-clock"
        return (f"{self.what}: nothing within {self._clock.timeout_s:.1f} s ({kind} timeout, mavlink.timeout_s); "
                "is the peer running?")
