"""Rigid-body dynamics of the insect (reference Sec. V, Eq. 12-18), wing inertia neglected.

Body state (docs/design-notes.md): position p (inertial), Euler angles (roll, pitch, yaw),
body-frame velocity v_b, body-frame angular velocity w_b. Newton-Euler in the body frame (Eq. 12):

    m (v_b' + w_b x v_b) = f_b,      I w_b' + w_b x I w_b = tau_b,
    p' = R v_b,                      (roll, pitch, yaw)' = W(roll, pitch) w_b,

with the wrench of Eq. 13: aerodynamic (each wing's force at its centre of pressure, tau = r x f,
Eq. 14), gravity R^T (0, 0, -m g) (Eq. 16) and linear damping -b v_b (Eq. 17), plus an optional
rotational damping -b_w w_b (zero by default, as in the text).
"""

from __future__ import annotations

import casadi as ca

from .frames import euler_rates, euler_to_rotation, rot_y
from .layout import Layout

BODY_STATE = [
    ("position", ["x", "y", "z"]),
    ("attitude", ["roll", "pitch", "yaw"]),
    ("velocity", ["vx", "vy", "vz"]),
    ("angular_velocity", ["wx", "wy", "wz"]),
]
BODY = Layout(BODY_STATE)  # the 12 body states; every model's state layout begins with them


def stroke_to_body(stroke_plane_angle):
    """R_bs = Ry(angle): stroke-plane coordinates -> body coordinates. Relative to the body the
    stroke plane is tilted nose-down by the angle (positive pitch is nose-down), so a body
    pitched nose-up by the angle has a horizontal stroke plane."""
    return rot_y(stroke_plane_angle)


def gravity_force(R, mass, gravity):
    return R.T @ ca.vertcat(0, 0, -mass * gravity)


def rigid_body_derivative(xb, R, force_aero, torque_aero, P, v_air):
    """d/dt of the 12 body states under a body-frame aerodynamic wrench, with gravity and the
    body's linear damping (of the air-relative velocity v_air) and rotational damping added;
    P: the named parameters (mass, Ixx, Iyy, Izz, gravity, damping, rotational_damping), R
    the body-to-inertial rotation of xb's attitude."""
    force = force_aero + gravity_force(R, P["mass"], P["gravity"]) - P["damping"] * v_air
    torque = torque_aero - P["rotational_damping"] * BODY.get(xb, "angular_velocity")
    inertia = ca.vertcat(P["Ixx"], P["Iyy"], P["Izz"])
    return body_derivative(xb, force, torque, P["mass"], inertia)


def body_derivative(xb, force_b, torque_b, mass, inertia):
    """d/dt of the 12 body states under the total body-frame wrench (inertia: principal Ixx,
    Iyy, Izz)."""
    att = BODY.get(xb, "attitude")
    v, w = BODY.get(xb, "velocity"), BODY.get(xb, "angular_velocity")
    R = euler_to_rotation(att[0], att[1], att[2])
    Iw = inertia * w
    return ca.vertcat(
        R @ v,
        euler_rates(att[0], att[1], w),
        force_b / mass - ca.cross(w, v),
        (torque_b - ca.cross(w, Iw)) / inertia,
    )
