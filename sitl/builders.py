"""Every builder from a loaded scenario to the objects a run is made of: parameters in, objects out (no I/O).

Which controller a method name means:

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

from dataclasses import asdict, replace
from typing import TYPE_CHECKING

import numpy as np

from aircraft.disturbance import (
    AdversarialDisturbance,
    Disturbance,
    NoDisturbance,
    RandomDisturbance,
    SinusoidDisturbance,
)
from bridge.commands import CommandLimits
from bridge.lockstep import TickClock
from controller.agent import AgentController, ControllerParams, FormationController
from controller.disturbance_observer import DobParams, InputModel
from controller.dmpc_params import DmpcParams
from controller.formation_law import LookaheadParams
from controller.hocbf import HocbfParams
from controller.nominal import NominalParams
from controller.observer import ObserverParams
from controller.potential_field import PotentialFieldController, PotentialFieldParams
from controller.qp import QpParams
from controller.staleness import StalenessParams
from sitl.schema import params_from_spec
from sitl.tables import AUTO_LAW, DOB_METHOD, METHODS

if TYPE_CHECKING:
    from sitl.scenario import Scenario

# ---- the controller's parameters ------------------------------------------------------------------------------
def hocbf_params(s: Scenario, robust: bool = True) -> HocbfParams:
    """The rows' parameters; ``robust`` False zeroes the disturbance bounds (method ``hocbf_nonrobust``)."""
    db = s.disturbance_bounds
    return params_from_spec(HocbfParams, s.safety, s.hocbf, s.bounds, da_max_m_s2=db.da_max_m_s2 if robust else 0.0,
                            dw_max_rad_s=db.dw_max_rad_s if robust else 0.0)


def dob_params(s: Scenario) -> DobParams | None:
    """The observer of method ``dob_hocbf`` (None for the other methods or without the table)."""
    o, db = s.disturbance_observer, s.disturbance_bounds
    if s.method != DOB_METHOD or o is None:
        return None
    return DobParams(tau_a_s=o.tau_a_s, tau_w_s=o.tau_w_s, rate_a_m_s3=o.rate_a_m_s3,
                     rate_w_rad_s2=o.rate_w_rad_s2, initial_a_m_s2=db.da_max_m_s2,
                     initial_w_rad_s=db.dw_max_rad_s, nominal_tau_s=o.nominal_tau_s)


def measures_wind(s: Scenario) -> bool:
    """Does the controller take each aircraft's measured wind (``input_model.measured_wind``)?  Then the plants
    send it to the agents (the run log keeps it in every JSBSim run)."""
    return s.input_model is not None and s.input_model.measured_wind


def input_model_params(s: Scenario) -> InputModel | None:
    """The reachable-input box of method ``dob_hocbf`` (None: the symmetric box)."""
    return reachable_inputs(s) if s.method == DOB_METHOD else None


def reachable_inputs(s: Scenario) -> InputModel | None:
    """The scenario's ``[input_model]`` with its bounds and steady wind, whatever the method (None: no table);
    building it runs its checks."""
    m, b = s.input_model, s.bounds
    if m is None:
        return None
    wind = (s.jsbsim.wind_north_m_s, s.jsbsim.wind_east_m_s)
    return InputModel(a_max_m_s2=b.a_max_m_s2, omega_max_rad_s=b.omega_max_rad_s, wind_ned_m_s=wind,
                      **asdict(m))


def assumed_bounds(s: Scenario) -> tuple[float, float]:
    """(a, omega) bounds the method's rows assume once started: the observer's steady error bound for
    ``dob_hocbf``, else ``[disturbance_bounds]`` [m/s^2, rad/s]."""
    dob = dob_params(s)
    if dob is None:
        return s.disturbance_bounds.da_max_m_s2, s.disturbance_bounds.dw_max_rad_s
    ea, ew = dob.steady_bound(s.control_dt_s)
    return float(ea), float(ew)


def observer_params(s: Scenario) -> ObserverParams:
    return params_from_spec(ObserverParams, s.observer, max_age_s=s.swarm_link.max_age_s)


def nominal_params(s: Scenario) -> NominalParams:
    db = s.disturbance_bounds
    return params_from_spec(NominalParams, s.nominal, da_max_m_s2=db.da_max_m_s2, dw_max_rad_s=db.dw_max_rad_s)


def lookahead_params(s: Scenario) -> LookaheadParams:
    return params_from_spec(LookaheadParams, s.lookahead, v_min_m_s=s.bounds.v_min_m_s,
                            v_max_m_s=s.bounds.v_max_m_s)


def nominal_law(s: Scenario) -> str:
    """The law the agents fly: ``[nominal] law``, with "auto" resolved (``sitl.tables.AUTO_LAW``)."""
    if s.nominal.law != AUTO_LAW:
        return s.nominal.law
    return "lookahead" if s.plant == "jsbsim" and s.method == DOB_METHOD else "paper"


def controller_params(s: Scenario) -> ControllerParams:
    """Every method's nominal law sees ``[disturbance_bounds]`` (its sign terms' gains, the same for the paper's
    method and ``dob_hocbf``); the rows see :func:`hocbf_params` (``dob_hocbf``: the observer's error bound, per
    tick)."""
    return ControllerParams(
        observer=observer_params(s),
        nominal=nominal_params(s),
        hocbf=hocbf_params(s, robust=s.method != "hocbf_nonrobust"),
        qp=QpParams(a_max_m_s2=s.bounds.a_max_m_s2, omega_max_rad_s=s.bounds.omega_max_rad_s,
                    slack_penalty=s.hocbf.slack_penalty),
        sensing_radius_m=s.safety.sensing_radius_m,
        solver=s.hocbf.solver,
        dob=dob_params(s),
        input_model=input_model_params(s),
        law=nominal_law(s),
        lookahead=lookahead_params(s) if nominal_law(s) == "lookahead" else None,
    )


def potential_field_params(s: Scenario) -> PotentialFieldParams:
    return params_from_spec(PotentialFieldParams, s.potential_field, d_s_m=s.safety.d_s_m,
                            v_min_m_s=s.bounds.v_min_m_s, v_max_m_s=s.bounds.v_max_m_s)


def dmpc_params(s: Scenario) -> DmpcParams:
    return params_from_spec(DmpcParams, s.dmpc, d_s_m=s.safety.d_s_m, v_min_m_s=s.bounds.v_min_m_s,
                            v_max_m_s=s.bounds.v_max_m_s, delay_ticks=s.swarm_link.delay_ticks)


# ---- controllers ------------------------------------------------------------------------------------------------
def build_controller(s: Scenario, method: str | None = None, record: bool = False) -> AgentController:
    """The controller of ``method`` (default: the scenario's) for all N UAVs; ``record`` asks the MPC to keep its
    problems."""
    name = method or s.method
    if name not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {name!r}")
    robust = controller_params(replace(s, method="robust_hocbf"))
    if name == "robust_hocbf":
        return FormationController(robust, s.offsets_d_m())
    if name == "dob_hocbf":
        return FormationController(controller_params(replace(s, method=name)), s.offsets_d_m())
    if name == "hocbf_nonrobust":
        return FormationController(robust, s.offsets_d_m()).with_rows(hocbf_params(s, robust=False))
    if name == "potential_field":
        return PotentialFieldController(potential_field_params(s), robust.observer, robust.qp, s.offsets_d_m())
    from controller.dmpc import DmpcController  # OSQP and scipy only when a run uses the MPC

    return DmpcController(dmpc_params(s), robust.observer, robust.qp, s.offsets_d_m(), record=record)


def build_group_controller(s: Scenario, idx: np.ndarray) -> FormationController:
    """The scenario's controller for the followers ``idx`` (0-based) of one agent process."""
    ctrl = FormationController(controller_params(s), s.offsets_d_m()[idx])
    return ctrl.with_rows(hocbf_params(s, robust=False)) if s.method == "hocbf_nonrobust" else ctrl


# ---- links, plants and the disturbance ---------------------------------------------------------------------------
def staleness_params(s: Scenario) -> StalenessParams:
    """The motion bounds of the staleness rule (the disturbance bounds the method assumes)."""
    hp = hocbf_params(s, robust=s.method != "hocbf_nonrobust")
    return StalenessParams(s.bounds.v_max_m_s, s.bounds.a_max_m_s2, s.bounds.omega_max_rad_s,
                           hp.da_max_m_s2, hp.dw_max_rad_s)


def command_limits(s: Scenario) -> CommandLimits:
    """What a plant endpoint accepts from its agent."""
    b, model = s.bounds, input_model_params(s)
    a_limit = b.a_max_m_s2 if model is None else model.ground_accel_limit(b.v_min_m_s)
    return CommandLimits(a_limit, b.omega_max_rad_s, b.v_min_m_s, b.v_max_m_s)


def tick_clock(s: Scenario) -> TickClock:
    """The lockstep or wall clock of a MAVLink run's processes."""
    m = s.mavlink
    return TickClock.from_seconds(s.control_dt_s, m.clock, m.resend_s, m.timeout_s, m.busy_wait_s)


def disturbance_model(s: Scenario) -> Disturbance:
    """The disturbance the kinematic plant applies (``[disturbance]``, ``[adversary]``)."""
    d = s.disturbance
    if d.model == "none":
        return NoDisturbance()
    if d.model == "sinusoid":
        return SinusoidDisturbance(d.a_amp_m_s2, d.omega_amp_rad_s, d.rate_rad_s)
    if d.model == "adversarial":
        obst, adv = s.obstacles(), s.adversary
        return AdversarialDisturbance(d.a_amp_m_s2, d.omega_amp_rad_s, s.safety.d_s_m, obst.centre_m,
                                      obst.safe_radius_m, adv.hold_s, adv.lookahead_s, adv.lookahead_step_s)
    return RandomDisturbance(d.a_amp_m_s2, d.omega_amp_rad_s, d.hold_s, s.n_uav, s.seed)
