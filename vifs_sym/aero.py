"""Quasi-steady blade-element aerodynamics of one flapping wing (reference Sec. IV), vector form.

Everything is written in the stroke-plane frame (x forward, y to the left, z up when the stroke
plane is horizontal). For a wing with stroke angle phi, rotation psi and deviation theta
(kinematics.py; theta > 0 lifts the tip above the stroke plane):

    e_span = (cos theta sin phi, +-cos theta cos phi, sin theta)   (+ left wing, - right wing;
                                                                    reference p_l, p_r at theta = 0)
    e_t    = (cos phi, -+sin phi, 0)  direction of a forward stroke (d e_span / d phi / cos theta)
    e_up   = d e_span / d theta       the span's normal towards the dorsal side (e_z at theta = 0)
    a      = e_up x e_t  (= +-e_span) axis about which positive psi turns the wing
    chord  = cos psi e_up + sin psi e_t   trailing edge -> leading edge
    n      = a x chord                wing normal

The wing's angular velocity about its span, w_a, is taken from the frame itself: (e_up, e_t, a)
is right-handed (a = e_up x e_t), so the turning rate of that frame about a is (d e_up / dt) . e_t,
and the wing turns by psi about a on top of it. For both wings this is
w_a = psi_dot - phi_dot sin theta: the stroke turns the left wing about -e_z and the right wing
about +e_z, and with the span raised by theta, sin theta of that turning is about a (+-e_span).
tests/test_wing_symmetry.py checks it against finite differences of the rotation matrix
[a, chord, n]. At theta = 0 every vector is the two-angle model's, exactly, and w_a = psi_dot.

The centre of pressure sits at span r2 L and a quarter chord from the leading edge, i.e.
(x0 - 1/4) mean chords ahead of the rotation axis. Its velocity relative to the air, u, has the
spanwise part dropped (blade-element theory); u_n = u.n and u_c = u.chord give the angle of
attack alpha = atan2(|u_n|, |u_c|) in [0, 90 deg] and

    F_tr,N  = -1/2 rho A C_N(alpha) |u|^2 sgn(u_n) n          (Eq. 6)
    F_tr,T  = -1/2 rho A C_T(alpha) |u|^2 sgn(u_c) chord      (Eq. 7)
    F_rot   =  1/2 rho A C_rot c_hat c_max w_a |u| sgn(u_c) n (Eq. 8)

with w_a the wing's angular velocity about a. Eq. 8 is written with alpha_dot; in the wing
frame alpha_dot = -w_a sgn(u_n) sgn(u_c), so F_rot adds to F_tr,N while alpha grows (advanced
rotation raises lift). With u = r2 L phi_dot e_t this is exactly the scalar hover form
of Eq. 6-9 (tests/test_aero.py checks it).

Smoothness: |x| and sgn(x) are sqrt(x^2 + eps^2) and x / sqrt(x^2 + eps^2) with eps the
preset's aero.smoothing_speed (default 1 cm/s, 0.2 % of the blowfly's mean wing speed): forces are
C-infinity through stroke reversal, where |u| -> 0, and differ from the sharp model only where
|u_n| or |u_c| is within a few eps of zero, where the force itself is ~ eps^2.
"""

from __future__ import annotations

import casadi as ca

COEFFICIENT_SETS = ("deng2003", "dickinson1999")
WING_PARAM_NAMES = ("length", "area", "chord_max", "r2", "c_hat", "x0")


def force_coefficients(alpha, which: str = "deng2003"):
    """(C_N, C_T) at angle of attack alpha in [0, pi/2] (rad).

    deng2003: reference Eq. 2, C_N = 3.4 sin a, C_T = 0.4 cos^2 2a for a <= 45 deg else 0.
    dickinson1999: the robofly fits of Dickinson, Lehmann & Sane, Science 284 (1999), with a in
    degrees: C_L = 0.225 + 1.58 sin(2.13 a - 7.2), C_D = 1.92 - 1.55 cos(2.04 a - 9.82),
    turned into normal and tangential coefficients by inverting Eq. 3.
    """
    if which == "deng2003":
        c_n = 3.4 * ca.sin(alpha)
        c_t = 0.4 * ca.fmax(ca.cos(2 * alpha), 0) ** 2  # cos 2a >= 0 exactly when a <= 45 deg
        return c_n, c_t
    if which == "dickinson1999":
        c_l, c_d = lift_drag_coefficients(alpha, which)
        return (c_l * ca.cos(alpha) + c_d * ca.sin(alpha),
                c_d * ca.cos(alpha) - c_l * ca.sin(alpha))
    raise ValueError(f"aero.coefficients = {which!r}; expected one of {COEFFICIENT_SETS}")


def lift_drag_coefficients(alpha, which: str = "deng2003"):
    """(C_L, C_D) relative to the flow (Eq. 3): C_L = C_N cos a - C_T sin a, C_D = C_N sin a +
    C_T cos a. The extracted Eq. 11 swaps the two projections; Eq. 3 is the consistent one."""
    if which == "dickinson1999":
        a_deg = alpha * 180 / ca.pi
        d = ca.pi / 180
        return (0.225 + 1.58 * ca.sin((2.13 * a_deg - 7.2) * d),
                1.92 - 1.55 * ca.cos((2.04 * a_deg - 9.82) * d))
    c_n, c_t = force_coefficients(alpha, which)
    return c_n * ca.cos(alpha) - c_t * ca.sin(alpha), c_n * ca.sin(alpha) + c_t * ca.cos(alpha)


def _span_frame(q, side: int):
    """(e_span, e_t, e_up) of a wing at q: the frame before its rotation psi."""
    phi, theta = q[0], q[2]
    ct, st = ca.cos(theta), ca.sin(theta)
    e_span = ca.vertcat(ct * ca.sin(phi), side * ct * ca.cos(phi), st)
    e_t = ca.vertcat(ca.cos(phi), -side * ca.sin(phi), 0)
    e_up = ca.vertcat(-st * ca.sin(phi), -side * st * ca.cos(phi), ct)
    return e_span, e_t, e_up


def wing_frame(q, side: int):
    """(e_span, e_t, a, chord, n) of a wing at q = (stroke, rotation, deviation); side +1
    left, -1 right."""
    psi = q[1]
    e_span, e_t, e_up = _span_frame(q, side)
    a = ca.cross(e_up, e_t)
    chord = ca.cos(psi) * e_up + ca.sin(psi) * e_t
    n = ca.cross(a, chord)
    return e_span, e_t, a, chord, n


def frame_spin(q, dq, side: int):
    """The rate at which the stroke and the deviation turn the wing about its axis a: the spin of
    the rotation-free frame (a, e_up, e_t) about a, (d e_up / dt) . e_t, differentiated from the
    frame (= -phi_dot sin theta). Written this way rather than as (d chord / dt) . n so that the
    rotation's own part is dq[1] exactly and the spin is an exact zero where theta and
    theta_dot are: a wingbeat without deviation keeps its forces bit for bit."""
    _, e_t, e_up = _span_frame(q, side)
    return ca.dot(ca.jtimes(e_up, q, dq), e_t)


def wing_aero_function(side: int, coefficients: str = "deng2003", body_velocity: bool = True,
                       body_rotation: bool = True, smoothing_speed: float = 0.01) -> ca.Function:
    """The aerodynamics of one wing as an SX Function.

    Inputs (stroke-plane frame): q, dq (stroke, rotation, deviation and their rates); v
    (velocity of the body's centre of mass relative to the air); w (body angular velocity); root
    (wing hinge seen from the centre of mass); wing (length, area, chord_max, r2, c_hat, x0); rho.
    Outputs: force (total), f_normal, f_tangential, f_rotational (its three terms), r_cp (centre
    of pressure from the centre of mass), gen_force (the load on the wing's own coordinates,
    J^T force with J = d r_cp / d q: the stroke-hinge moment, the rotation-axis moment and the
    deviation moment),
    aero_power (power the wing gives the air by its own motion, -gen_force . dq), aoa, speed,
    lift (force along the stroke-plane normal), drag (force against a forward stroke, -f . e_t),
    u_chord (u_c: where it changes sign with |u| > 0 the rotational force jumps, which is what
    limits the accuracy of wingbeat averages; vifs_sym.averaging).
    """
    if side not in (1, -1):
        raise ValueError(f"side = {side}; expected +1 (left) or -1 (right)")
    q, dq = ca.SX.sym("q", 3), ca.SX.sym("dq", 3)
    v, w, root = ca.SX.sym("v", 3), ca.SX.sym("w", 3), ca.SX.sym("root", 3)
    wing, rho = ca.SX.sym("wing", len(WING_PARAM_NAMES)), ca.SX.sym("rho")
    length, area, chord_max, r2, c_hat, x0 = (wing[i] for i in range(len(WING_PARAM_NAMES)))
    eps = smoothing_speed

    e_span, e_t, a, chord, n = wing_frame(q, side)
    chord_mean = area / length
    r_wing = r2 * length * e_span + (x0 - 0.25) * chord_mean * chord  # from the hinge
    r_cp = root + r_wing
    jac = ca.jacobian(r_wing, q)
    u = jac @ dq
    w_a = dq[1] + frame_spin(q, dq, side)
    if body_velocity:
        u = u + v
    if body_rotation:
        u = u + ca.cross(w, r_cp)
        w_a = w_a + ca.dot(w, a)

    u_n, u_c = ca.dot(u, n), ca.dot(u, chord)
    speed = ca.sqrt(u_n**2 + u_c**2 + eps**2)
    abs_n, abs_c = ca.sqrt(u_n**2 + eps**2), ca.sqrt(u_c**2 + eps**2)
    sgn_n, sgn_c = u_n / abs_n, u_c / abs_c
    alpha = ca.atan2(abs_n, abs_c)
    if coefficients == "deng2003":  # the same as force_coefficients(alpha), without atan2-sin-cos
        hyp = ca.sqrt(abs_n**2 + abs_c**2)
        sin_a, cos_a = abs_n / hyp, abs_c / hyp
        c_n, c_t = 3.4 * sin_a, 0.4 * ca.fmax(cos_a**2 - sin_a**2, 0) ** 2
    else:
        c_n, c_t = force_coefficients(alpha, coefficients)
    qbar_area = 0.5 * rho * area * speed**2
    f_normal = -qbar_area * c_n * sgn_n * n
    f_tangential = -qbar_area * c_t * sgn_c * chord
    c_rot = 2 * ca.pi * (0.75 - x0)
    f_rot = 0.5 * rho * area * c_rot * c_hat * chord_max * w_a * speed * sgn_c * n
    force = f_normal + f_tangential + f_rot
    gen_force = jac.T @ force
    return ca.Function(
        f"wing_aero_{'left' if side > 0 else 'right'}",
        [q, dq, v, w, root, wing, rho],
        [force, f_normal, f_tangential, f_rot, r_cp, gen_force, -ca.dot(gen_force, dq),
         alpha, speed, force[2], -ca.dot(force, e_t), u_c],
        ["q", "dq", "v", "w", "root", "wing", "rho"],
        ["force", "f_normal", "f_tangential", "f_rotational", "r_cp", "gen_force",
         "aero_power", "aoa", "speed", "lift", "drag", "u_chord"],
    )
