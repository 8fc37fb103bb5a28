"""The two wings are mirror images: with the same kinematics on both, the left wing's loads are
the right wing's at every phase, and the body feels no side force, roll or yaw torque. A
deviation raises the span out of the stroke plane, which makes part of the stroke's turning a
spin about the span; that spin is checked against finite differences of the wing's own rotation
matrix."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import vifs_sym as vs
from vifs_sym import aero
from vifs_sym.aero import wing_frame

PHASES = 32
MIRROR_TOL = 1e-12  # round-off, relative to the peak over the wingbeat

# mirror-symmetric kinematics (each wing the preset's), body states in the plane of symmetry
CASES = {
    "deviation offset": ("bumblebee", [("kinematics.deviation_offset_deg", 6.0)], {}),
    "figure-eight deviation": ("blowfly_mfi", [
        ("kinematics.deviation_amplitude_deg", 12.0), ("kinematics.deviation_phase_deg", 40.0),
        ("kinematics.deviation_offset_deg", -4.0)], {}),
    "oval deviation and rotation offset": ("blowfly_mfi", [
        ("kinematics.deviation_path", "oval"), ("kinematics.deviation_amplitude_deg", 10.0),
        ("kinematics.deviation_phase_deg", -30.0), ("kinematics.rotation_offset_deg", 8.0)], {}),
    "forward flight, pitching": ("bumblebee", [
        ("kinematics.deviation_offset_deg", 6.0), ("kinematics.deviation_amplitude_deg", 8.0),
        ("kinematics.rotation_offset_deg", 5.0), ("environment.wind_m_s", [-2.0, 0.0, 0.0])],
        {"pitch": -0.4, "vx": 0.3, "vz": -0.1, "wy": 5.0}),
}


def _wingbeat(model, u, x):
    f = model.insect.kinematics.frequency
    t = np.arange(PHASES) / PHASES / f
    res = model.function.map(PHASES).call({"x": x, "u": u, "p": model.p0, "t": t[None, :]})
    return {k: np.array(v) for k, v in res.items()}


def _assert_mirrored(res):
    def small(value, peak_of):
        return np.max(np.abs(value)) <= MIRROR_TOL * np.max(np.abs(peak_of))

    lift, drag, hinge, wrench = res["lift"], res["drag"], res["hinge_torque"], res["wrench"]
    assert small(lift[0] - lift[1], lift), "left and right lift differ"
    assert small(drag[0] - drag[1], drag), "left and right drag differ"
    # (stroke, rotation) hinge torques of the left wing, then the right's: mirrored, equal
    assert small(hinge[0] - hinge[2], hinge[[0, 2]]), "stroke hinge torques differ"
    assert small(hinge[1] - hinge[3], hinge[[1, 3]]), "rotation axis torques differ"
    assert small(wrench[1], wrench[:3]), "side force"
    assert small(wrench[3], wrench[3:]), "roll torque"
    assert small(wrench[5], wrench[3:]), "yaw torque"


@pytest.mark.parametrize("case", list(CASES))
def test_mirror_symmetric_kinematics_load_the_wings_equally_at_every_phase(case):
    species, changes, state = CASES[case]
    ins = vs.Insect.preset(species).replace_many(changes)
    model = vs.FlightModel(ins)
    x = model.x0.copy()
    for name, value in state.items():
        x[model.state.index(name)] = value
    res = _wingbeat(model, model.u0, x)
    assert np.ptp(res["wing_q"][1]) > 0 and np.max(np.abs(res["lift"])) > 0
    _assert_mirrored(res)


def test_the_fry2005_series_loads_its_two_wings_equally():
    """The shipped measured wingbeat has the same series on both wings (with its deviation)."""
    from vifs_sym.measured import load_kinematics

    m = load_kinematics("drosophila_fry2005")
    n = m.coefficients.size // 2
    assert np.array_equal(m.coefficients[:n], m.coefficients[n:])
    model = vs.FlightModel(vs.Insect.preset("drosophila"), kinematics=m.kinematics)
    _assert_mirrored(_wingbeat(model, m.coefficients, model.x0))


def test_the_numpy_model_is_mirror_symmetric_too():
    """benchmarks/numpy_model.py, the independent implementation, with the same kinematics on
    both wings: no side acceleration, no roll or yaw acceleration at any phase."""
    path = Path(__file__).resolve().parent.parent / "benchmarks" / "numpy_model.py"
    spec = importlib.util.spec_from_file_location("numpy_model", path)
    nm = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(nm)
    for species, changes, _ in CASES.values():
        ins = vs.Insect.preset(species).replace_many(changes)
        P, u = nm.params_from_insect(ins), nm.nominal_kinematics(ins)
        f = ins.kinematics.frequency
        xdot = np.array([nm.rhs(k / PHASES / f, np.zeros(12), u, P) for k in range(PHASES)])
        assert np.max(np.abs(xdot[:, 7])) <= MIRROR_TOL * np.max(np.abs(xdot[:, 6:9]))
        assert np.max(np.abs(xdot[:, [9, 11]])) <= MIRROR_TOL * np.max(np.abs(xdot[:, 9:12]))


def _rate_from_rotation_matrix(frame, q, dq):
    """The wing's angular velocity about its axis a: R = [a, chord, n] is the wing's rotation
    matrix (stroke-plane frame <- wing frame), R^T dR/dt its angular velocity as a skew matrix in
    wing axes; dR/dt by a central difference along q + s dq, a step of 1e-6 rad."""
    h = 1e-6 / np.abs(dq).max()
    R = np.array(frame(q))
    dR = (np.array(frame(q + h * dq)) - np.array(frame(q - h * dq))) / (2 * h)
    W = R.T @ dR
    return 0.5 * (W[2, 1] - W[1, 2])


@pytest.mark.parametrize("side", [1, -1])
def test_the_wing_rate_is_the_rotation_rate_of_the_wing_frame(side):
    """The rotational force's rate w_a (recovered from f_rotational = 1/2 rho A C_rot c_hat c_max
    w_a |u| sgn(u_c) n) equals the angular velocity about a of the frame [a, chord, n], by finite
    differences, plus the body's rotation about a; and that is psi_dot - phi_dot sin theta for
    either wing."""
    qs = ca.SX.sym("q", 3)
    frame = ca.Function("R", [qs], [ca.horzcat(*wing_frame(qs, side)[2:])])
    fn = aero.wing_aero_function(side)
    length, area, chord_max, r2, c_hat, x0, rho = 0.01, 2.5e-5, 3.5e-3, 0.55, 0.7, 0.3, 1.2
    wing = [length, area, chord_max, r2, c_hat, x0]
    gain = 0.5 * rho * area * 2 * math.pi * (0.75 - x0) * c_hat * chord_max
    rng = np.random.default_rng(22 + side)
    checked = 0
    for _ in range(40):
        q = rng.uniform([-1.2, -1.4, -0.6], [1.2, 1.4, 0.6])
        dq = rng.uniform(-800, 800, 3)
        w = rng.uniform(-20, 20, 3)
        r = fn.call({"q": q, "dq": dq, "v": rng.uniform(-1, 1, 3), "w": w, "root": [0, 1e-3, 0],
                     "wing": wing, "rho": rho})
        u_c, speed = float(r["u_chord"]), float(r["speed"])
        if abs(u_c) < 1.0:  # sgn(u_c) is smoothed near zero: w_a is not recoverable there
            continue
        R = np.array(frame(q))
        sgn_c = u_c / math.sqrt(u_c**2 + 0.01**2)
        w_a = float(r["f_rotational"].full().ravel() @ R[:, 2]) / (gain * speed * sgn_c)
        body = w @ R[:, 0]
        expected = _rate_from_rotation_matrix(frame, q, dq) + body
        assert w_a == pytest.approx(expected, rel=1e-7, abs=1e-7 * np.abs(dq).max())
        assert w_a == pytest.approx(dq[1] - dq[0] * math.sin(q[2]) + body, rel=1e-12,
                                    abs=1e-12 * np.abs(dq).max())
        checked += 1
    assert checked >= 30
