"""Which controller a method name means, built from a scenario (wiring only: parameters in, object out).

| method | controller |
|---|---|
| ``robust_hocbf`` | the paper's robust HOCBF-QP (``controller.agent.FormationController``) |
| ``hocbf_nonrobust`` | the same controller with the disturbance bounds set to zero in the rows only |
| ``potential_field`` | ``controller.potential_field.PotentialFieldController`` |
| ``dmpc`` | ``controller.dmpc.DmpcController`` |
| ``dob_hocbf`` | the same controller with a disturbance observer and the identified input box (not the paper's) |

Every method uses the scenario's observer, offsets and actuator box, so a comparison differs only in the law.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

from controller.agent import AgentController, FormationController
from controller.potential_field import PotentialFieldController, PotentialFieldParams
from sitl.scenario import METHODS, Scenario, params_from_spec

if TYPE_CHECKING:  # the MPC (OSQP, scipy) is imported only when a run uses it
    from controller.dmpc import DmpcParams


def potential_field_params(s: Scenario) -> PotentialFieldParams:
    return params_from_spec(PotentialFieldParams, s.potential_field, d_s_m=s.safety.d_s_m,
                            v_min_m_s=s.bounds.v_min_m_s, v_max_m_s=s.bounds.v_max_m_s)


def dmpc_params(s: Scenario) -> DmpcParams:
    from controller.dmpc import DmpcParams

    return params_from_spec(DmpcParams, s.dmpc, d_s_m=s.safety.d_s_m, v_min_m_s=s.bounds.v_min_m_s,
                            v_max_m_s=s.bounds.v_max_m_s, delay_ticks=s.swarm_link.delay_ticks)


def build_controller(s: Scenario, method: str | None = None, record: bool = False) -> AgentController:
    """The controller of ``method`` (default: the scenario's); ``record`` asks the MPC to keep its problems."""
    name = method or s.method
    if name not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {name!r}")
    robust = replace(s, method="robust_hocbf").controller_params()
    if name == "robust_hocbf":
        return FormationController(robust, s.offsets_d_m())
    if name == "dob_hocbf":
        return FormationController(replace(s, method=name).controller_params(), s.offsets_d_m())
    if name == "hocbf_nonrobust":
        return FormationController(robust, s.offsets_d_m()).with_rows(s.hocbf_params(robust=False))
    if name == "potential_field":
        return PotentialFieldController(potential_field_params(s), robust.observer, robust.qp, s.offsets_d_m())
    from controller.dmpc import DmpcController

    return DmpcController(dmpc_params(s), robust.observer, robust.qp, s.offsets_d_m(), record=record)
