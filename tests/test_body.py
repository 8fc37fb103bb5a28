"""Rigid-body dynamics (body.py) and the body wrench assembled in model.py.

Checked against closed forms (free fall with linear damping, reference Eq. 16-17), conservation
laws of torque-free rigid-body motion (angular momentum and kinetic energy), finite-difference
derivatives of the attitude and position along simulated trajectories (Eq. 18), the sign
conventions of DESIGN.md, and rotation / lever-arm identities for the stroke-plane transform
(Eq. 14-15).

"Still, unloaded wings": the kinematic input (u of the prescribed drive) with stroke amplitude 0
and aoa_mid 90 deg (rotation amplitude pi/2 - aoa_mid = 0), and aero.body_velocity and
aero.body_rotation off, so the air velocity at the wings is identically zero and the aerodynamic
wrench vanishes: the body is a bare rigid body.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import vifs_sym as vs
from vifs_sym.averaging import phase_samples
from vifs_sym.frames import euler_to_rotation
from vifs_sym.integrators import Simulator

DEG = math.pi / 180


def unloaded(ins: vs.Insect) -> vs.Insect:
    """No body motion in the wings' air velocity."""
    return ins.replace("aero.body_velocity", False).replace("aero.body_rotation", False)


def bare_model(ins: vs.Insect) -> vs.FlightModel:
    return vs.FlightModel(unloaded(ins), drive="prescribed")


def still(model: vs.FlightModel) -> np.ndarray:
    """Kinematic input of wings at rest: no stroke, no rotation."""
    u = model.u0.copy()
    for side in ("left", "right"):
        u[model.input.index(f"amplitude_{side}")] = 0.0
        u[model.input.index(f"aoa_mid_{side}")] = math.pi / 2
    return u


def rot(att) -> np.ndarray:
    return euler_to_rotation(*(float(a) for a in att)).full()


def skew(w) -> np.ndarray:
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def ry(a: float) -> np.ndarray:
    """Rotation about +y by a, written out here (not taken from frames.py)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


# ----------------------------------------------------------------------------------------------
# Free fall with linear damping


@pytest.fixture(scope="module")
def free_fall(blowfly):
    ins = blowfly.replace("body.damping_N_s_per_m", 1e-3)
    model = bare_model(ins)
    # 75 wingbeats = 0.5 s = 5 time constants; 10 steps per beat: h / tau = 6.7e-3
    return ins, Simulator(model, steps_per_beat=10, compiled=False).run(75, u=still(model))


def test_still_unloaded_wings_carry_no_load(free_fall):
    """The aerodynamic wrench of still wings in a body without air-velocity feedback is zero, so
    the runs below test the bare rigid body."""
    _, r = free_fall
    assert np.abs(r.y[:, r.output.slice("wing_dq")]).max() == 0.0
    assert np.abs(r.y[:, r.output.slice("wrench")]).max() == 0.0


def test_free_fall_reaches_terminal_velocity(free_fall):
    """m v' = -m g - b v from rest (Eq. 16-17): vz = -(mg/b)(1 - exp(-b t/m)) and
    z = -(mg/b)(t - (m/b)(1 - exp(-b t/m))), the closed form of the linear ODE."""
    ins, r = free_fall
    m, g, b = ins.body.mass, ins.environment.gravity, ins.body.damping
    v_term, tau = m * g / b, m / b
    t = r.t
    vz = -v_term * (1 - np.exp(-t / tau))
    z = -v_term * (t - tau * (1 - np.exp(-t / tau)))
    # RK4 global error ~ (h/tau)^4 / 120 ~ 2e-11 of v_term: 1e-9 leaves a margin of 50
    np.testing.assert_allclose(r.s("vz"), vz, rtol=0, atol=1e-9 * v_term)
    np.testing.assert_allclose(r.s("z"), z, rtol=0, atol=1e-9 * v_term * t[-1])
    # after 5 tau the speed is within exp(-5) = 0.7 % of terminal
    assert r.s("vz")[-1] == pytest.approx(-v_term * (1 - math.exp(-5)), rel=1e-9)
    # nothing else moves: a vertical fall stays vertical and does not rotate
    for name in ("x", "y", "roll", "pitch", "yaw", "vx", "vy", "wx", "wy", "wz"):
        assert np.abs(r.s(name)).max() == 0.0, name


# ----------------------------------------------------------------------------------------------
# Torque-free tumbling


@pytest.fixture(scope="module")
def tumbling(blowfly):
    ins = blowfly
    for key, value in (("body.damping_N_s_per_m", 0.0),
                       ("body.inertia_mg_mm2", [100.0, 200.0, 300.0])):
        ins = ins.replace(key, value)
    model = bare_model(ins)
    # no gravity: through the model's parameter vector (a preset must have a weight to carry)
    p = model.p0.copy()
    p[model.param.index("gravity")] = 0.0
    # spin mostly about the major axis (stable), so roll and pitch nutate by < 20 deg and stay
    # far from the ZYX singularity; a body velocity too, for the translational checks
    x0 = model.state.from_dict({"roll": 0.2, "pitch": -0.3, "yaw": 0.5,
                                "vx": 0.3, "vy": -0.2, "vz": 0.1,
                                "wx": 6.0, "wy": 8.0, "wz": 40.0})
    # 30 wingbeats = 0.2 s, longer than one nutation period (~0.16 s)
    runs = {S: Simulator(model, steps_per_beat=S, compiled=False).run(30, x0=x0, u=still(model),
                                                                    p=p)
            for S in (20, 40)}
    return ins, model, runs


def _momentum_energy(ins, r):
    inertia = np.array(ins.body.inertia)
    L, E = [], []
    for x in r.x:
        w = x[9:12]
        L.append(rot(x[3:6]) @ (inertia * w))
        E.append(0.5 * w @ (inertia * w))
    return np.array(L), np.array(E)


def test_torque_free_tumbling_conserves_momentum_and_energy(tumbling):
    """Without torques, the inertial angular momentum R I w_b and the kinetic energy
    1/2 w_b.I w_b are constants of the motion (Euler's equations); RK4 keeps them to its
    truncation error, which falls ~16x when the step halves (fourth order)."""
    ins, _, runs = tumbling
    errors = {}
    for S, r in runs.items():
        L, E = _momentum_energy(ins, r)
        errors[S] = (np.abs(L - L[0]).max() / np.linalg.norm(L[0]),
                     np.abs(E - E[0]).max() / E[0])
    # the motion is a real tumble: the body-frame angular velocity changes a lot
    w = runs[40].x[:, 9:12]
    assert np.ptp(w[:, 0]) > 6.0 and np.ptp(w[:, 1]) > 6.0
    assert np.degrees(np.abs(runs[40].s("pitch")).max()) < 30
    for k, what in enumerate(("angular momentum", "energy")):
        coarse, fine = errors[20][k], errors[40][k]
        assert coarse < 2e-9, what  # measured 4.3e-10 (L), 8.2e-12 (E)
        assert 12 < coarse / fine < 20, (what, coarse, fine)  # measured 15.9, 15.5


def test_torque_free_translation_is_uniform(tumbling):
    """With no force, the inertial velocity R v_b is constant while v_b itself turns with the
    body (v_b' = -w_b x v_b), and the position moves on a straight line at that velocity."""
    _, _, runs = tumbling
    r = runs[40]
    V = np.array([rot(x[3:6]) @ x[6:9] for x in r.x])
    np.testing.assert_allclose(V, np.tile(V[0], (len(V), 1)), rtol=0, atol=1e-9)
    assert np.ptp(r.s("vx")) > 0.1  # v_b does change
    np.testing.assert_allclose(r.x[:, 0:3], np.outer(r.t, V[0]), rtol=0, atol=1e-10)


def test_euler_kinematics_match_finite_differences(tumbling):
    """Along the simulated attitude, the central difference of R(roll, pitch, yaw) =
    euler_to_rotation equals R skew(w_b) (Eq. 18: w_b^ = R^T R'), and that of the position
    equals R v_b."""
    _, _, runs = tumbling
    r = runs[40]
    h = r.t[1] - r.t[0]
    Rs = np.array([rot(x[3:6]) for x in r.x])
    k = np.arange(2, len(Rs) - 2)
    expected = np.array([Rs[i] @ skew(r.x[i, 9:12]) for i in k])
    err = {n: np.abs((Rs[k + n] - Rs[k - n]) / (2 * n * h) - expected).max() for n in (1, 2)}
    # the mismatch is the difference quotient's own O(h^2) error: it falls 4x with the step
    wmax = np.linalg.norm(r.x[:, 9:12], axis=1).max()
    assert err[1] < 2e-5 * wmax  # measured 3.5e-4 at |w| = 41 rad/s: 8.5e-6 of |R'|
    assert 3.8 < err[2] / err[1] < 4.2
    dp = (r.x[2:, 0:3] - r.x[:-2, 0:3]) / (2 * h)
    pdot = np.einsum("nij,nj->ni", Rs[1:-1], r.x[1:-1, 6:9])
    assert np.abs(dp - pdot).max() < 1e-9  # p is linear in t here: only round-off remains


def test_sign_conventions():
    """DESIGN.md: z up, x forward, y left; positive pitch puts the nose down, positive roll the
    right wing (at -y) down, positive yaw turns the nose left (+y)."""
    a = 0.3
    assert (rot([0, a, 0]) @ [1, 0, 0])[2] < 0  # pitch: nose down
    assert (rot([a, 0, 0]) @ [0, -1, 0])[2] < 0  # roll: right wing down
    assert (rot([0, 0, a]) @ [1, 0, 0])[1] > 0  # yaw: nose left
    # R = Rz(yaw) Ry(pitch) Rx(roll): one full composition against rotations written out here
    roll, pitch, yaw = 0.3, -0.4, 1.1
    c, s = math.cos, math.sin
    rx = np.array([[1, 0, 0], [0, c(roll), -s(roll)], [0, s(roll), c(roll)]])
    rz = np.array([[c(yaw), -s(yaw), 0], [s(yaw), c(yaw), 0], [0, 0, 1]])
    np.testing.assert_allclose(rot([roll, pitch, yaw]), rz @ ry(pitch) @ rx, atol=1e-15)


def test_body_rates_and_velocities_move_the_body_as_named(blowfly):
    """In the dynamics: w_y > 0 raises pitch (nose goes down), w_x > 0 raises roll, w_z > 0 yaw;
    flying forward (v_x > 0) while pitched nose-down loses height; a body pitched nose-down
    feels gravity along its +x axis (R^T (0, 0, -g), Eq. 16)."""
    model = bare_model(blowfly)
    u = still(model)
    for w_name, angle in (("wx", "roll"), ("wy", "pitch"), ("wz", "yaw")):
        x = model.state.from_dict({w_name: 1.0})
        xdot = model.state.to_dict(model.evaluate(x=x, u=u)["xdot"])
        assert xdot[angle] == pytest.approx(1.0, abs=1e-15)
    x = model.state.from_dict({"pitch": 30 * DEG, "vx": 1.0})
    xdot = model.state.to_dict(model.evaluate(x=x, u=u)["xdot"])
    g = blowfly.environment.gravity
    assert xdot["z"] == pytest.approx(-0.5, abs=1e-12)  # sin 30 deg: nose-down flight descends
    assert xdot["x"] == pytest.approx(math.cos(30 * DEG), abs=1e-12)
    b_over_m = blowfly.body.damping / blowfly.body.mass
    assert xdot["vx"] == pytest.approx(g * 0.5 - b_over_m, abs=1e-12)
    assert xdot["vz"] == pytest.approx(-g * math.cos(30 * DEG), abs=1e-12)


def test_gravity_accelerates_a_resting_body_straight_down(blowfly):
    """At any attitude, a body at rest with unloaded wings accelerates at (0, 0, -g) in the
    inertial frame and gets no angular acceleration (gravity acts at the centre of mass)."""
    model = bare_model(blowfly)
    g = blowfly.environment.gravity
    for att in ([0.4, -0.7, 2.0], [-1.2, 0.9, -0.3], [3.0, 1.3, 0.0]):
        x = model.state.from_dict(dict(zip(("roll", "pitch", "yaw"), att, strict=True)))
        xdot = model.evaluate(x=x, u=still(model))["xdot"]
        np.testing.assert_allclose(rot(att) @ xdot[6:9], [0, 0, -g], atol=1e-12)
        np.testing.assert_allclose(xdot[9:12], 0, atol=0)


# ----------------------------------------------------------------------------------------------
# Stroke-plane transform and torques (Eq. 14-15)


@pytest.fixture(scope="module")
def hover_model(blowfly):
    return vs.FlightModel(blowfly, drive="prescribed")


def _samples(model, p, x=None, n=64):
    """Outputs at n phases of the nominal wingbeat with the body at rest (x0)."""
    x = model.x0 if x is None else x
    _, y = phase_samples(model, x, model.u0, p, n_phase=n)
    return y


def _with(model, **values):
    p = model.p0.copy()
    for name, v in values.items():
        p[model.param.index(name)] = v
    return p


def _force_torque(model, y):
    s = model.output.slice("wrench")
    return y[:, s][:, :3], y[:, s][:, 3:]


def test_stroke_plane_angle_rotates_the_wrench(hover_model):
    """Eq. 15: with a stroke-plane angle beta the stroke-plane wrench reaches the body frame
    rotated by R_bs = Ry(beta): the lift along the stroke-plane normal appears in the body frame
    along Ry(beta) e_z, and force and torque (about the centre of mass) are Ry(beta) times those
    of the beta = 0 model whose hinge is the same point written in stroke-plane coordinates."""
    m = hover_model
    beta = 25 * DEG
    hinge_b = np.array([0.4e-3, 0.0, 1.0e-3])
    hinge_s = ry(beta).T @ hinge_b
    y_b = _samples(m, _with(m, stroke_plane_angle=beta, hinge_x=hinge_b[0], hinge_z=hinge_b[2]))
    y_s = _samples(m, _with(m, stroke_plane_angle=0.0, hinge_x=hinge_s[0], hinge_z=hinge_s[2]))
    f_b, t_b = _force_torque(m, y_b)
    f_s, t_s = _force_torque(m, y_s)
    scale_f, scale_t = np.abs(f_s).max(), np.abs(t_s).max()
    assert scale_f > 1e-4 and scale_t > 1e-8  # the check sees real forces
    np.testing.assert_allclose(f_b, f_s @ ry(beta).T, rtol=0, atol=1e-12 * scale_f)
    np.testing.assert_allclose(t_b, t_s @ ry(beta).T, rtol=0, atol=1e-12 * scale_t)
    # the lift outputs are the force along the stroke-plane normal, seen from the body
    lift = y_b[:, m.output.index("lift_l")] + y_b[:, m.output.index("lift_r")]
    normal_b = ry(beta) @ [0, 0, 1]
    np.testing.assert_allclose(f_b @ normal_b, lift, rtol=0, atol=1e-12 * scale_f)
    # the normal leans forward (+x) for beta > 0: a level body gets forward thrust
    # (the beta = 0 mean force is vertical by the wingbeat's fore-aft symmetry)
    mean = f_b.mean(axis=0)
    assert normal_b[0] > 0 and mean[0] == pytest.approx(mean[2] * math.tan(beta), rel=1e-9)


def test_body_pitched_up_by_stroke_plane_angle_has_a_horizontal_stroke_plane(hover_model):
    """A body pitched nose-up by the stroke-plane angle (pitch = -beta) gets, in the inertial
    frame, exactly the wrench of a level body with beta = 0: its stroke plane is horizontal."""
    m = hover_model
    beta = 30 * DEG
    x_up = m.state.from_dict({"pitch": -beta})
    y_tilted = _samples(m, _with(m, stroke_plane_angle=beta, hinge_z=0.0), x=x_up)
    y_level = _samples(m, _with(m, stroke_plane_angle=0.0, hinge_z=0.0))
    f_t, _ = _force_torque(m, y_tilted)
    f_l, _ = _force_torque(m, y_level)
    R = rot([0, -beta, 0])
    np.testing.assert_allclose(f_t @ R.T, f_l, rtol=0, atol=1e-12 * np.abs(f_l).max())
    # and the mean force of the symmetric wingbeat is vertical
    mean = (f_t @ R.T).mean(axis=0)
    assert abs(mean[0]) < 1e-12 * mean[2] and abs(mean[1]) < 1e-12 * mean[2]


def test_torque_is_lever_arm_cross_force(hover_model):
    """Torques are taken about the centre of mass (Eq. 14): moving the wing hinges by d moves
    every instantaneous torque by d x f (f unchanged, the body being at rest). With symmetric
    wings and a symmetric wingbeat the mean torque about the hinges vanishes, so the mean torque
    about the centre of mass is hinge_offset x mean force."""
    m = hover_model
    d = np.array([0.8e-3, 0.0, 1.5e-3])
    y0 = _samples(m, _with(m, hinge_x=0.0, hinge_y=0.0, hinge_z=0.0))
    y1 = _samples(m, _with(m, hinge_x=d[0], hinge_y=d[1], hinge_z=d[2]))
    f0, t0 = _force_torque(m, y0)
    f1, t1 = _force_torque(m, y1)
    scale_t = np.abs(t1).max()
    np.testing.assert_allclose(f1, f0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(t1 - t0, np.cross(d, f0), rtol=0, atol=1e-12 * scale_t)
    # symmetry: the half-beat shift mirrors the flow fore-aft, and left mirrors right, so the
    # 64-phase mean torque about the hinge midpoint is zero (to round-off)
    np.testing.assert_allclose(t0.mean(axis=0), 0, atol=1e-12 * scale_t)
    F = f1.mean(axis=0)
    np.testing.assert_allclose(t1.mean(axis=0), np.cross(d, F), rtol=0, atol=1e-12 * scale_t)
    # the lever-arm picture in one number: a hinge ahead of the centre of mass under the
    # weight-carrying lift pitches the nose up (negative torque about +y)
    assert t1.mean(axis=0)[1] == pytest.approx(-d[0] * F[2], rel=1e-9)
    assert F[2] > 0 and t1.mean(axis=0)[1] < 0
