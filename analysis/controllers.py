"""The controllers `vifs fly --controller` knows: name -> how to build one, and what it needs.

The CLI's choices, Scenario's check, the default input weights, the reports' wording and
whether a flight compiles end to end all read CONTROLLERS. Adding a controller is one file
(a class with the interface of ocp.control_interface.Controller) and one entry here:

    CONTROLLERS["mine"] = ControllerSpec(build=lambda design, scenario, plan: Mine(design),
                                         input_weight=1.0, label="MINE", help="my own")

A build function takes the design model the loop controls (ocp.design.DesignModel), the
Scenario (analysis.closed_loop: feedback, weights, horizons) and the Plan to track (None for
hover), and returns the controller. The controllers' modules are imported when one is built,
not here: the CLI reads this table at start-up. This module imports neither the loop nor the
compiled loop (they read it), so the scenarios are not annotated here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ocp.control_interface import Controller
    from ocp.design import DesignModel
    from ocp.tracking import Plan


@dataclass(frozen=True)
class ControllerSpec:
    build: Callable[..., Controller]  # (design, scenario, plan) -> the controller
    input_weight: float  # the default (ocp.lqr.bryson_weights), where the scenario has none
    label: str  # as the reports name it
    help: str  # one line for `vifs fly --help`
    # the loop with its filter compiles into one C function (analysis.compiled_loop, which
    # takes an ocp.lqr.LQR) where there is no maneuver (a tracking controller's reference
    # changes every wingbeat)
    compiles_end_to_end: bool = False
    no_maneuver: str | None = None  # why it cannot track a maneuver, where it cannot
    solver: str | None = None  # the QP solver the report names beside its iterations


def position_fed_back(scenario) -> bool:
    """The feedback measures the position (motion capture, or the true state)."""
    return scenario.feedback != "onboard"


def input_weight(scenario) -> float:
    return scenario.input_weight or CONTROLLERS[scenario.controller].input_weight


def integral_action(scenario) -> bool:
    """Integral action on the position (ocp.lqr.LQR): by default with motion capture, the
    setup that holds a position; the truth feedback stays the design model's own closed loop
    (what the control study's multipliers describe) unless asked."""
    return scenario.feedback == "mocap" if scenario.integral is None else scenario.integral


def build_lqr(design: DesignModel, scenario, plan: Plan | None) -> Controller:
    """The LQR; with a plan, feedforward of the plan and feedback of its deviation."""
    from ocp.lqr import LQR
    from ocp.tracking import Tracking

    lqr = LQR(design, position=position_fed_back(scenario), input_weight=input_weight(scenario),
              integral=integral_action(scenario))
    return lqr if plan is None else Tracking(lqr, plan)


def build_mpc(design: DesignModel, scenario, plan: Plan | None) -> Controller:
    from ocp.mpc import LinearMPC

    return LinearMPC(design, horizon=scenario.horizon, position=position_fed_back(scenario),
                     input_weight=input_weight(scenario), integral=integral_action(scenario))


def build_nmpc(design: DesignModel, scenario, plan: Plan | None) -> Controller:
    """No integral action: the NMPC's model has no position sum (it tracks the plan's
    positions directly)."""
    from ocp.nmpc import NonlinearMPC

    return NonlinearMPC(design, horizon=scenario.nmpc_horizon,
                        prediction=scenario.nmpc_prediction,
                        position=position_fed_back(scenario),
                        input_weight=input_weight(scenario), plan=plan,
                        compiled=scenario.compiled,
                        jacobian_nodes=(scenario.nmpc_jacobian_nodes
                                        if scenario.nmpc_prediction == "wingbeat" else None))


# default input weights: the LQR's keeps 5 + 5 deg inside the torque limit with every
# feedback (30 did with the truth, but the filter's first corrections of a start it has not
# seen are large and noisy: 10.3 of 10 uN m onboard at 30, 10.2 with motion capture at 50;
# 100 costs 7-13 ms of recovery); the MPC, which has the limit as a constraint, can be faster
CONTROLLERS: dict[str, ControllerSpec] = {
    "lqr": ControllerSpec(build=build_lqr, input_weight=100.0, label="LQR",
                          help="LQR on the design model (ocp.lqr)", compiles_end_to_end=True),
    "mpc": ControllerSpec(build=build_mpc, input_weight=3.0, label="MPC",
                          help="linear MPC with the torque and input limits as constraints "
                               "(ocp.mpc)",
                          no_maneuver="the linear MPC regulates to a hover", solver="OSQP"),
    "nmpc": ControllerSpec(build=build_nmpc, input_weight=3.0, label="NMPC",
                           help="nonlinear MPC, a real-time iteration on the exact "
                                "one-wingbeat map (ocp.nmpc)", solver="HPIPM"),
}


def compiles_end_to_end(scenario) -> bool:
    """Whether `vifs fly` flies this scenario's loop compiled end to end."""
    return CONTROLLERS[scenario.controller].compiles_end_to_end and scenario.maneuver is None


__all__ = ["CONTROLLERS", "ControllerSpec", "compiles_end_to_end", "input_weight",
           "integral_action", "position_fed_back"]
