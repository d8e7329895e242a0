"""Which controller a method name means, built from a scenario (wiring only: parameters in, object out).

| method | controller |
|---|---|
| ``robust_hocbf`` | the paper's robust HOCBF-QP (``controller.agent.FormationController``) |
| ``hocbf_nonrobust`` | the same controller with the disturbance bounds set to zero in the rows only |
| ``potential_field`` | ``controller.potential_field.PotentialFieldController`` |
| ``dmpc`` | ``controller.dmpc.DmpcController`` |

Every method uses the scenario's observer, offsets and actuator box, so a comparison differs only in the law.
"""

from __future__ import annotations

from dataclasses import replace

from controller.agent import AgentController, FormationController
from controller.dmpc import DmpcController, DmpcParams
from controller.potential_field import PotentialFieldController, PotentialFieldParams
from sitl.scenario import METHODS, Scenario


def potential_field_params(s: Scenario) -> PotentialFieldParams:
    pf = s.potential_field
    return PotentialFieldParams(
        k_att_1_s=pf.k_att_1_s,
        k_rep_m4_s=pf.k_rep_m4_s,
        influence_m=pf.influence_m,
        min_clearance_m=pf.min_clearance_m,
        k_speed_1_s=pf.k_speed_1_s,
        k_heading_1_s=pf.k_heading_1_s,
        d_s_m=s.safety.d_s_m,
        v_min_m_s=s.bounds.v_min_m_s,
        v_max_m_s=s.bounds.v_max_m_s,
    )


def dmpc_params(s: Scenario) -> DmpcParams:
    m = s.dmpc
    return DmpcParams(
        horizon_steps=m.horizon_steps,
        step_s=m.step_s,
        sqp_iterations=m.sqp_iterations,
        w_pos=m.w_pos,
        w_speed=m.w_speed,
        w_heading=m.w_heading,
        w_a=m.w_a,
        w_omega=m.w_omega,
        w_da=m.w_da,
        w_domega=m.w_domega,
        terminal_weight=m.terminal_weight,
        slack_l1=m.slack_l1,
        slack_l2=m.slack_l2,
        margin_m=m.margin_m,
        d_s_m=s.safety.d_s_m,
        v_min_m_s=s.bounds.v_min_m_s,
        v_max_m_s=s.bounds.v_max_m_s,
        delay_ticks=s.swarm_link.delay_ticks,
        speed_margin_m_s=m.speed_margin_m_s,
        osqp_eps=m.osqp_eps,
        osqp_max_iter=m.osqp_max_iter,
    )


def build_controller(s: Scenario, method: str | None = None, record: bool = False) -> AgentController:
    """The controller of ``method`` (default: the scenario's); ``record`` asks the MPC to keep its problems."""
    name = method or s.method
    if name not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {name!r}")
    robust = replace(s, method="robust_hocbf").controller_params()
    if name == "robust_hocbf":
        return FormationController(robust, s.offsets_d_m())
    if name == "hocbf_nonrobust":
        return FormationController(robust, s.offsets_d_m()).with_rows(s.hocbf_params(robust=False))
    if name == "potential_field":
        return PotentialFieldController(potential_field_params(s), robust.observer, robust.qp, s.offsets_d_m())
    return DmpcController(dmpc_params(s), robust.observer, robust.qp, s.offsets_d_m(), record=record)
