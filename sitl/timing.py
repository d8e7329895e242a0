"""Wall-time accounting around a controller, for benchmarks (the controller itself has no clock)."""

from __future__ import annotations

import time
from typing import Any

from controller.agent import AgentController, AgentState, StepOutput


class TimedController:
    """Wraps any AgentController and adds up the wall time [s] of its ``step`` calls."""

    def __init__(self, inner: AgentController) -> None:
        self.inner = inner
        self.step_s = 0.0
        self.calls = 0

    def initial_state(self, *args: Any, **kwargs: Any) -> AgentState:
        return self.inner.initial_state(*args, **kwargs)

    def step(self, *args: Any, **kwargs: Any) -> tuple[AgentState, StepOutput]:
        t0 = time.perf_counter()
        out = self.inner.step(*args, **kwargs)
        self.step_s += time.perf_counter() - t0
        self.calls += 1
        return out
