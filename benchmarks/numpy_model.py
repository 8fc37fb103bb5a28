"""The prescribed-kinematics flight model in plain NumPy: an independent second implementation.

Same equations as `vifs_sym.FlightModel(ins, drive="prescribed").dynamics`, written again from the
docstrings of vifs_sym (kinematics.py, aero.py, body.py, frames.py) and docs/design-notes.md,
without CasADi.
It serves two purposes: a cross-check of the symbolic model (tests/test_numpy_reference.py) and
the "a scientist writes it in NumPy" baseline of benchmarks/simulate.py.

    rhs(t, x, u, params) -> xdot            x: 12 body states, u: 20 kinematic parameters
    params = params_from_insect(ins)        a dict of floats / 3-vectors, SI

Conventions (docs/design-notes.md): inertial z up; body x forward, y left, z up;
R = Rz(yaw) Ry(pitch) Rx(roll); the stroke-plane frame is R_bs = Ry(stroke_plane_angle) away
from the body frame (a body pitched nose-up by that angle, pitch = -angle, has a horizontal
stroke plane).
"""

from __future__ import annotations

import math

import numpy as np

WING_PARAMS = (
    "amplitude", "offset", "stroke_shape", "aoa_mid", "rotation_shape", "rotation_phase",
    "rotation_offset", "deviation_amplitude", "deviation_phase", "deviation_offset",
)
N = len(WING_PARAMS)
SHAPE_FLOOR = 1e-4  # shape parameters below this act as this (sine limit), as kinematics.py says
SIDES = (1, -1)  # left wing (+1), right wing (-1)


def params_from_insect(ins) -> dict:
    """Everything rhs needs, from a vifs_sym Insect (already SI)."""
    w, b, e, k, a = ins.wing, ins.body, ins.environment, ins.kinematics, ins.aero
    return {
        "mass": b.mass, "inertia": np.array(b.inertia, dtype=float),
        "damping": b.damping, "rotational_damping": b.rotational_damping,
        "hinge": np.array(b.hinge_offset, dtype=float),
        "stroke_plane_angle": b.stroke_plane_angle,
        "length": w.length, "area": w.area, "chord_max": w.chord_max, "r2": w.r2,
        "c_hat": w.c_hat, "x0": w.x0, "root_offset": w.root_offset,
        "rho": e.air_density, "gravity": e.gravity, "wind": np.array(e.wind, dtype=float),
        "frequency": k.frequency,
        "deviation_harmonic": {"oval": 1, "figure-eight": 2}[k.deviation_path],
        "coefficients": a.coefficients, "body_velocity": a.body_velocity,
        "body_rotation": a.body_rotation, "eps": a.smoothing_speed,
    }


def nominal_kinematics(ins) -> np.ndarray:
    """The preset's wing kinematics for both wings: left ten parameters, then right ten."""
    k = ins.kinematics
    one = [k.stroke_amplitude, k.stroke_offset, k.stroke_shape, k.aoa_mid, k.rotation_shape,
           k.rotation_phase, k.rotation_offset, k.deviation_amplitude, k.deviation_phase,
           k.deviation_offset]
    return np.array(one + one)


# ------------------------------------------------------------------------------------------------
# wing kinematics (Berman & Wang 2007 family), derivatives in closed form


def stroke_rotation(tau, k, n_deviation=2):
    """(q, dq/dtau, d2q/dtau2) with q = (stroke, rotation, deviation), tau in wingbeats.

    stroke    = offset - A/2 asin(K cos th) / asin(K),        th = 2 pi tau
    rotation  = psi0 + B tanh(C sin(th + delta)) / tanh(C),   B = pi/2 - aoa_mid
    deviation = theta0 + D cos(N th + gamma)
    """
    amplitude, offset, K, aoa_mid, C, delta, psi0, D, gamma, theta0 = k
    K = max(K, SHAPE_FLOOR)
    C = max(C, SHAPE_FLOOR)
    w = 2.0 * math.pi
    th = w * tau

    # stroke: d/dtau asin(K cos th) = -w K sin th / sqrt(1 - K^2 cos^2 th), and
    # d/dtau [sin th / sqrt(1 - K^2 cos^2 th)] = w cos th (1 - K^2) / (1 - K^2 cos^2 th)^(3/2)
    c, s = math.cos(th), math.sin(th)
    g = 1.0 - (K * c) ** 2
    scale = amplitude / (2.0 * math.asin(K))
    stroke = offset - scale * math.asin(K * c)
    d_stroke = scale * w * K * s / math.sqrt(g)
    dd_stroke = scale * w * w * K * c * (1.0 - K * K) / g**1.5

    # rotation: with z = C sin(th + delta), d tanh z = sech^2 z dz and
    # d sech^2 z = -2 sech^2 z tanh z dz
    B = (0.5 * math.pi - aoa_mid) / math.tanh(C)
    cp, sp = math.cos(th + delta), math.sin(th + delta)
    tz = math.tanh(C * sp)
    sech2 = 1.0 - tz * tz
    rotation = psi0 + B * tz
    d_rotation = B * sech2 * C * w * cp
    dd_rotation = B * C * w * w * sech2 * (-2.0 * tz * C * cp * cp - sp)

    nw = n_deviation * w
    deviation = theta0 + D * math.cos(nw * tau + gamma)
    d_deviation = -D * nw * math.sin(nw * tau + gamma)
    dd_deviation = -D * nw * nw * math.cos(nw * tau + gamma)

    return (np.array([stroke, rotation, deviation]), np.array([d_stroke, d_rotation, d_deviation]),
            np.array([dd_stroke, dd_rotation, dd_deviation]))


def wing_motion(t, frequency, k, n_deviation=2):
    """(q, q_dot, q_ddot) of one wing at time t."""
    q, dq, ddq = stroke_rotation(frequency * t, k, n_deviation)
    return q, frequency * dq, frequency**2 * ddq


# ------------------------------------------------------------------------------------------------
# aerodynamics


def force_coefficients(alpha, which="deng2003"):
    """(C_N, C_T) at angle of attack alpha (rad, in [0, pi/2])."""
    if which == "deng2003":
        # reference Eq. 2
        c_t = 0.4 * math.cos(2.0 * alpha) ** 2 if alpha <= 0.25 * math.pi else 0.0
        return 3.4 * math.sin(alpha), c_t
    if which == "dickinson1999":
        # Dickinson, Lehmann & Sane 1999, alpha in degrees, turned into normal / tangential by
        # inverting C_L = C_N cos a - C_T sin a, C_D = C_N sin a + C_T cos a (a rotation by a)
        a = math.degrees(alpha)
        c_l = 0.225 + 1.58 * math.sin(math.radians(2.13 * a - 7.2))
        c_d = 1.92 - 1.55 * math.cos(math.radians(2.04 * a - 9.82))
        ca_, sa = math.cos(alpha), math.sin(alpha)
        return c_l * ca_ + c_d * sa, c_d * ca_ - c_l * sa
    raise ValueError(f"unknown coefficient set {which!r}")


def cross(a, b):
    # np.cross on 3-vectors spends most of its time on argument handling
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def wing_aero(side, q, dq, v, w, root, P):
    """Aerodynamic force on one wing and its centre of pressure (from the centre of mass), both in
    the stroke-plane frame. v: centre-of-mass velocity relative to the air, w: body angular
    velocity, root: wing hinge from the centre of mass (all stroke-plane frame)."""
    phi, psi, theta = q
    phi_dot, psi_dot, theta_dot = dq
    sphi, cphi, spsi, cpsi = math.sin(phi), math.cos(phi), math.sin(psi), math.cos(psi)
    sth, cth = math.sin(theta), math.cos(theta)
    flat = np.array([sphi, side * cphi, 0.0])  # the span's direction in the stroke plane
    e_t = np.array([cphi, -side * sphi, 0.0])  # horizontal, normal to the span: a forward stroke
    e_span = cth * flat + sth * np.array([0.0, 0.0, 1.0])  # raised by the deviation theta
    e_up = -sth * flat + cth * np.array([0.0, 0.0, 1.0])  # d e_span / d theta
    axis = side * e_span  # e_up x e_t: positive rotation turns the chord about it
    chord = cpsi * e_up + spsi * e_t  # trailing edge -> leading edge
    normal = cpsi * e_t - spsi * e_up  # axis x chord = d chord / d psi

    # centre of pressure: r2 L along the span, (x0 - 1/4) mean chords ahead of the rotation axis
    d = (P["x0"] - 0.25) * P["area"] / P["length"]
    r2l = P["r2"] * P["length"]
    r_cp = root + r2l * e_span + d * chord
    # its velocity from the wing's own motion, with d flat / d phi = e_t, d e_t / d phi = -flat:
    # d e_span/d phi = cos theta e_t, d e_up/d phi = -sin theta e_t, d e_span/d theta = e_up,
    # d e_up/d theta = -e_span, so
    # d r/d phi = r2 L cos theta e_t + d (-cos psi sin theta e_t - sin psi flat),
    # d r/d theta = r2 L e_up - d cos psi e_span, d r/d psi = d normal
    u = (phi_dot * (r2l * cth * e_t - d * (cpsi * sth * e_t + spsi * flat))
         + theta_dot * (r2l * e_up - d * cpsi * e_span) + psi_dot * d * normal)
    # the wing's angular velocity from its rotation sequence: the stroke turns the span about
    # -side e_z (e_t = d flat / d phi = -side e_z x flat), the deviation about e_span x e_up
    # (d e_span / d theta = e_up), and the rotation psi about the axis itself, so about the axis
    # w_axis = psi_dot - phi_dot sin theta for both wings
    spin = -side * phi_dot * np.array([0.0, 0.0, 1.0]) + theta_dot * cross(e_span, e_up)
    w_axis = psi_dot + spin @ axis
    if P["body_velocity"]:
        u = u + v
    if P["body_rotation"]:
        u = u + cross(w, r_cp)
        w_axis = w_axis + w @ axis

    # blade element: only the components in the wing's chord-normal plane count
    eps2 = P["eps"] ** 2
    u_n, u_c = u @ normal, u @ chord
    speed = math.sqrt(u_n * u_n + u_c * u_c + eps2)
    abs_n, abs_c = math.sqrt(u_n * u_n + eps2), math.sqrt(u_c * u_c + eps2)
    alpha = math.atan2(abs_n, abs_c)
    c_n, c_t = force_coefficients(alpha, P["coefficients"])
    qa = 0.5 * P["rho"] * P["area"] * speed * speed
    # Eq. 6 and 7: normal force against the normal flow, tangential force against the chordwise
    # flow; Eq. 8: rotational force along the normal, adding to the normal force while the angle
    # of attack grows (d alpha/dt = -w_axis sgn(u_n) sgn(u_c))
    f_n = -qa * c_n * (u_n / abs_n)
    f_t = -qa * c_t * (u_c / abs_c)
    c_rot = 2.0 * math.pi * (0.75 - P["x0"])
    f_rot = (0.5 * P["rho"] * P["area"] * c_rot * P["c_hat"] * P["chord_max"] * w_axis * speed
             * (u_c / abs_c))
    force = (f_n + f_rot) * normal + f_t * chord
    return force, r_cp


# ------------------------------------------------------------------------------------------------
# body


def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotation_matrix(roll, pitch, yaw):
    """R = Rz(yaw) Ry(pitch) Rx(roll), body -> inertial, written out."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def rhs(t, x, u, P):
    """xdot of the 12 body states (position, roll/pitch/yaw, body velocity, body angular
    velocity) at time t with kinematic parameters u (20: left wing's ten, right wing's ten)."""
    roll, pitch, yaw = x[3], x[4], x[5]
    v, w = x[6:9], x[9:12]
    R = rotation_matrix(roll, pitch, yaw)
    R_bs = rot_y(P["stroke_plane_angle"])
    v_air = v - R.T @ P["wind"]  # body-frame velocity relative to the air
    v_s, w_s = R_bs.T @ v_air, R_bs.T @ w

    force = np.zeros(3)
    torque = np.zeros(3)
    for i, side in enumerate(SIDES):
        q, dq, _ = wing_motion(t, P["frequency"], u[N * i:N * i + N], P["deviation_harmonic"])
        root_b = P["hinge"] + np.array([0.0, side * P["root_offset"], 0.0])
        f_s, r_s = wing_aero(side, q, dq, v_s, w_s, R_bs.T @ root_b, P)
        f_b = R_bs @ f_s
        force += f_b
        torque += cross(R_bs @ r_s, f_b)

    m, inertia = P["mass"], P["inertia"]
    force += R.T @ np.array([0.0, 0.0, -m * P["gravity"]]) - P["damping"] * v_air
    torque -= P["rotational_damping"] * w

    # ZYX Euler rates
    sr, cr = math.sin(roll), math.cos(roll)
    tp, cp = math.tan(pitch), math.cos(pitch)
    wx, wy, wz = w
    euler_dot = [wx + (wy * sr + wz * cr) * tp, wy * cr - wz * sr, (wy * sr + wz * cr) / cp]

    xdot = np.empty(12)
    xdot[0:3] = R @ v
    xdot[3:6] = euler_dot
    xdot[6:9] = force / m - cross(w, v)
    xdot[9:12] = (torque - cross(w, inertia * w)) / inertia
    return xdot


def rk4(x0, u, P, h, n_steps, t0=0.0):
    """Fixed-step classical RK4 over rhs: states at every step boundary, (n_steps + 1, 12)."""
    X = np.empty((n_steps + 1, len(x0)))
    X[0] = x = np.asarray(x0, dtype=float)
    t = t0
    for n in range(n_steps):
        k1 = rhs(t, x, u, P)
        k2 = rhs(t + 0.5 * h, x + 0.5 * h * k1, u, P)
        k3 = rhs(t + 0.5 * h, x + 0.5 * h * k2, u, P)
        k4 = rhs(t + h, x + h * k3, u, P)
        x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        t = t0 + (n + 1) * h
        X[n + 1] = x
    return X
