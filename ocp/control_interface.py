"""What the closed loop asks of a controller and of an estimator, once per wingbeat.

At each wingbeat boundary k the loop (analysis.closed_loop.ClosedLoop.fly) does

    estimate = estimator.full()                # the prior s_k over the design's states
    v = controller.step(estimate)              # the next wingbeat's control axes (rad)
    ...                                        # the plant flies wingbeat k under v
    estimator.update(y, v, predicted)          # wingbeat k's readings: correct, predict s_k+1

after `reset()` of both at the start. s is the deviation from the hover orbit over the design
model's states (ocp.design.DesignModel.states), v the deviation of the control axes
(DesignModel.axes). With the true state fed back there is no estimator: the loop hands the
controller the true deviation.

A controller of your own subclasses Controller (or only has its methods); the LQR, the linear
and the nonlinear MPC, and the plan tracker (ocp.tracking.Tracking) are such controllers. The
Kalman filter (ocp.kalman.KalmanFilter) is the estimator.
"""

from __future__ import annotations

import numpy as np


class Controller:
    """The interface every wingbeat-rate controller has.

    Optional attributes the loop reports where a controller has them: `name`,
    `spectral_radius` (of its closed loop on the design model), `stats` (one dict per solve).
    """

    name = "controller"

    def reset(self) -> None:
        """Forget internal state (warm starts, integrators)."""

    def warm_start(self, *args) -> None:
        """Seed the next solve (controllers that solve an optimisation)."""

    def step(self, estimate: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        """The next wingbeat's control axes v (rad, from the orbit's) for the state deviation
        `estimate` (over the design's states) and, where tracking, the reference's."""
        raise NotImplementedError


class Estimator:
    """The interface of a wingbeat-rate state estimator fed by the onboard readings.

    Attributes the loop reads: `states`, the design states it estimates (the others are 0 in
    `full()`; the estimation errors are reported over these), and `measurement`, the readings
    it takes (ocp.kalman.MeasurementModel: `names`, their noise `std`, which the loop draws,
    and `mocap`, the motion capture, or None).
    """

    states: list[str]

    def reset(self) -> None:
        """Back to the prior of the start."""
        raise NotImplementedError

    def full(self) -> np.ndarray:
        """The current estimate (the prior of this wingbeat) over the design's states."""
        raise NotImplementedError

    def update(self, y: np.ndarray, v: np.ndarray, predicted=None) -> np.ndarray:
        """Correct with the wingbeat's readings y (in measurement.names' order) under its
        command v and predict the next boundary's state; predicted: (y_hat, s_next) of the
        nominal vehicle's own wingbeat from the prior (over `states`), or None."""
        raise NotImplementedError


__all__ = ["Controller", "Estimator"]
