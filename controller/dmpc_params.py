"""The distributed MPC baseline's parameters (``controller.dmpc``), apart from the solver so that a scenario can be
loaded and checked without importing OSQP and scipy."""

from __future__ import annotations

from dataclasses import dataclass

from controller.config import ConfigError, check_fields


@dataclass(frozen=True)
class DmpcParams:
    """Horizon, weights and solver settings of the distributed MPC (units in the names; weights per unit^2).

    ``horizon_steps`` H and ``step_s`` h give a horizon of H h seconds; ``sqp_iterations`` rounds of
    linearise-and-solve per control step; ``delay_ticks``: swarm-link delay of shared plans beyond the one tick
    a plan needs to be made; bounds as in the proposed method.
    """

    d_s_m: float
    v_min_m_s: float
    v_max_m_s: float
    horizon_steps: int = 20
    step_s: float = 0.1
    sqp_iterations: int = 2
    w_pos: float = 1.0
    w_speed: float = 0.2
    w_heading: float = 0.2
    w_a: float = 0.01
    w_omega: float = 0.01
    w_da: float = 0.05
    w_domega: float = 0.05
    terminal_weight: float = 5.0
    slack_l1: float = 1000.0
    slack_l2: float = 1000.0
    margin_m: float = 0.0
    delay_ticks: int = 0
    speed_margin_m_s: float = 0.0
    osqp_eps: float = 1e-5
    osqp_max_iter: int = 4000

    def __post_init__(self) -> None:
        for name in ("horizon_steps", "sqp_iterations", "osqp_max_iter"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.delay_ticks < 0:
            raise ConfigError(f"delay_ticks must be >= 0, got {self.delay_ticks}")
        check_fields(self, ("step_s", "d_s_m", "v_min_m_s", "v_max_m_s", "terminal_weight", "osqp_eps", "slack_l1",
                            "slack_l2"))
        check_fields(self, ("w_pos", "w_speed", "w_heading", "w_a", "w_omega", "w_da", "w_domega", "margin_m",
                            "speed_margin_m_s"), zero_ok=True)
        if self.v_min_m_s + self.speed_margin_m_s >= self.v_max_m_s - self.speed_margin_m_s:
            raise ConfigError("v_min_m_s + speed_margin_m_s must be below v_max_m_s - speed_margin_m_s")

    @property
    def horizon_s(self) -> float:
        return self.horizon_steps * self.step_s
