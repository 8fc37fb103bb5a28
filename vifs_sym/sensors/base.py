"""The interface between the flight model and its sensors.

A sensor is a small dynamical system driven by the body's motion and the environment:

    x_s' = f_s(x_s, ctx),     y_s = g_s(x_s, ctx)

where ctx (a SensorContext) carries the symbolic body state, its time derivative, the rotation
matrix, the body-frame accelerations, time, the wingbeat frequency, the model parameters and the
Environment. The model appends each sensor's states to its state vector (block named after the
sensor) and its outputs to its output vector, so they are integrated, compiled and named with
everything else. Measurement noise is added to the sampled outputs after the run
(`add_measurement_noise`), so the compiled integrator stays deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import casadi as ca
import numpy as np


@dataclass
class SensorContext:
    t: ca.SX
    x_body: ca.SX  # 12 body states
    xdot_body: ca.SX  # their derivatives
    R: ca.SX  # body -> inertial
    position: ca.SX
    v_b: ca.SX
    w_b: ca.SX
    a_b: ca.SX  # acceleration of the centre of mass, body frame: v_b' + w_b x v_b
    w_dot: ca.SX  # angular acceleration, body frame
    frequency: ca.SX  # wingbeat frequency (Hz)
    params: dict  # parameter name -> SX (the model's `param` layout)
    environment: object  # vifs_sym.environment.Environment
    x_sensor: ca.SX  # this sensor's own states
    insect: object = None
    extra: dict = field(default_factory=dict)

    @staticmethod
    def of_body(t, x_body, xdot_body, params: dict, environment, x_sensor, insect=None,
                R=None) -> SensorContext:
        """The context of a body in the state x_body with derivative xdot_body (the 12 body
        states): rotation, velocities and accelerations derived from them, in one place for
        the flight model, the prescribed-motion harness and any other driver. R: the rotation
        matrix where the caller has it already (else from the Euler angles)."""
        from ..body import BODY
        from ..frames import euler_to_rotation

        att = BODY.get(x_body, "attitude")
        v_b, w_b = BODY.get(x_body, "velocity"), BODY.get(x_body, "angular_velocity")
        return SensorContext(
            t=t, x_body=x_body, xdot_body=xdot_body,
            R=euler_to_rotation(att[0], att[1], att[2]) if R is None else R,
            position=BODY.get(x_body, "position"), v_b=v_b, w_b=w_b,
            a_b=BODY.get(xdot_body, "velocity") + ca.cross(w_b, v_b),
            w_dot=BODY.get(xdot_body, "angular_velocity"), frequency=params["frequency"],
            params=params, environment=environment, x_sensor=x_sensor, insect=insect)

    @property
    def gravity_inertial(self):
        return ca.vertcat(0, 0, -self.params["gravity"])


class Sensor:
    """Base class: override state_names, output_names and equations."""

    name = "sensor"

    def state_names(self) -> list[str]:
        return []

    def output_names(self) -> list[str]:
        raise NotImplementedError

    def equations(self, ctx: SensorContext) -> tuple[ca.SX, ca.SX]:
        """(d/dt of the sensor's states, its outputs), both column SX."""
        raise NotImplementedError

    def primary_outputs(self) -> list[str]:
        """The outputs a person looks at first (plots): the estimates, not the internals."""
        return self.output_names()[:6]

    def estimated_states(self) -> dict[str, str]:
        """output name -> the body state it estimates, where it estimates one (for plots)."""
        return {}

    def initial_state(self) -> np.ndarray:
        return np.zeros(len(self.state_names()))

    def noise_std(self) -> np.ndarray:
        """Standard deviation of the additive measurement noise of each output (0 = none)."""
        return np.zeros(len(self.output_names()))


def merged_params(cls, params, overrides: dict, what: str):
    """params (default cls()) with some fields overridden by keyword, refusing unknown ones:
    Ocelli(half_angle=0.0) is Ocelli(OcelliParams(half_angle=0.0))."""
    base = cls() if params is None else params
    known = {f.name for f in fields(cls)}
    bad = set(overrides) - known
    if bad:
        raise TypeError(f"unknown {what} parameters {sorted(bad)}; expected {sorted(known)}")
    return replace(base, **overrides)


def add_measurement_noise(result, sensors, seed: int | None = 0, scale: float = 1.0):
    """A copy of result.y with Gaussian noise (each sensor's noise_std() times scale) added to
    the sensor outputs; reproducible for a given seed."""
    rng = np.random.default_rng(seed)
    y = result.y.copy()
    for s in sensors:
        std = scale * np.asarray(s.noise_std(), dtype=float)
        idx = [result.output.index(n) for n in s.output_names()]
        y[:, idx] += rng.standard_normal((y.shape[0], len(idx))) * std
    return y
