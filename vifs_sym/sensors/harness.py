"""Sensors driven by a prescribed body motion, without the flight model.

For tests and sensor studies: the body's pose is given as symbolic functions of time,
(position(t), (roll, pitch, yaw)(t)); velocities, angular velocity and accelerations follow by
exact differentiation, the sensor's states are integrated with the same RK steps as the model.
"""

from __future__ import annotations

from collections.abc import Callable

import casadi as ca
import numpy as np

from ..environment import Environment
from ..frames import euler_to_rotation
from ..integrators import explicit_rk_step
from ..param_vector import PARAMS, nominal_params
from ..params import Insect
from .base import Sensor, SensorContext

Motion = Callable[[ca.SX], tuple]  # t -> (position (3), euler angles (3)), SX expressions


def _vee(S):
    return ca.vertcat(S[2, 1], S[0, 2], S[1, 0])


def prescribed_motion_function(sensor: Sensor, motion: Motion, insect: Insect,
                               environment: Environment | None = None) -> ca.Function:
    """(x_s, p, t) -> (x_s', y_s, x_body, xdot_body) for the sensor under the given motion."""
    env = Environment() if environment is None else environment
    t = ca.SX.sym("t")
    names = [n for _, block in PARAMS for n in block]
    p = ca.SX.sym("p", len(names))
    P = {n: p[i] for i, n in enumerate(names)}
    xs = ca.SX.sym("xs", len(sensor.state_names()))
    pos, euler = motion(t)
    pos, euler = ca.vertcat(*[pos[i] for i in range(3)]), ca.vertcat(*[euler[i] for i in range(3)])
    R = euler_to_rotation(euler[0], euler[1], euler[2])
    p_dot = ca.jacobian(pos, t)
    p_ddot = ca.jacobian(p_dot, t)
    R_dot = ca.reshape(ca.jacobian(ca.vec(R), t), 3, 3)
    w_b = _vee(R.T @ R_dot)
    w_dot = ca.jacobian(w_b, t)
    v_b = R.T @ p_dot
    a_b = R.T @ p_ddot  # = v_b' + w_b x v_b
    x_body = ca.vertcat(pos, euler, v_b, w_b)
    xdot_body = ca.vertcat(p_dot, ca.jacobian(euler, t), a_b - ca.cross(w_b, v_b), w_dot)
    ctx = SensorContext.of_body(t, x_body, xdot_body, P, env, xs, insect, R=R)
    xs_dot, ys = sensor.equations(ctx)
    if xs.numel() == 0:
        xs_dot = ca.SX(0, 1)
    return ca.Function("sensor_motion", [xs, p, t], [xs_dot, ys, x_body, xdot_body],
                       ["x", "p", "t"], ["xdot", "y", "x_body", "xdot_body"])


def simulate_sensor(sensor: Sensor, motion: Motion, insect: Insect, t_end: float, dt: float,
                    environment: Environment | None = None, x0=None):
    """RK4 run of the sensor under the motion: (t (N+1,), x_s (N+1, ns), y (N+1, ny))."""
    f = prescribed_motion_function(sensor, motion, insect, environment)
    ns = len(sensor.state_names())
    xs, p, t = f.sx_in()
    u = ca.SX.sym("u", 0)
    dyn = ca.Function("dyn", [xs, u, p, t], [f(xs, p, t)[0]])
    step = explicit_rk_step(dyn, "rk4")
    n = int(round(t_end / dt))
    x0 = sensor.initial_state() if x0 is None else np.asarray(x0, float)
    both = ca.Function("both", [xs, u, p, t, step.sx_in()[4]],
                       [step(xs, u, p, t, step.sx_in()[4]), f(xs, p, t)[1]])
    run = both.mapaccum("run", n)
    T = dt * np.arange(n)
    X, Y = run(x0, np.zeros((0, n)), nominal_params(insect), T[None, :], dt)
    x = np.vstack([x0[None, :], X.full().T]) if ns else np.zeros((n + 1, 0))
    y_last = f(x[-1], nominal_params(insect), n * dt)[1].full().T
    y = np.vstack([Y.full().T, y_last])
    return np.append(T, n * dt), x, y
