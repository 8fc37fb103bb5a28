"""Wing-thorax actuator (actuator.py, reference Sec. VI, Eq. 20).

The frequency-domain design (peak at f0, quality factor Q, reach of the torque limit, coupling)
is checked against the closed-form resonant peak of a second-order system written here, and
against python-control. In the time domain, simulations of the actuator drive (which never call
the frequency-domain code) are checked against the design numbers, and the inverse dynamics of
the prescribed drive against the forward dynamics of the actuator drive.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import vifs_sym as vs
from vifs_sym import actuator as act
from vifs_sym.integrators import Simulator

DEG = math.pi / 180


@pytest.fixture(scope="module")
def mats(blowfly):
    return act.thorax_matrices(blowfly)


def resonant_peak(J: float, b: float, k: float) -> tuple[float, float]:
    """(w_peak, |G|_max) of G(s) = 1/(J s^2 + b s + k), from d|den(jw)|^2 / d(w^2) = 0:
    |den|^2 = (k - J x)^2 + b^2 x with x = w^2 is least at x* = k/J - b^2/(2 J^2), where
    k - J x* = b^2/(2J) and |den|^2 = b^2 (k/J - b^2/(4 J^2))."""
    x = k / J - b**2 / (2 * J**2)
    return math.sqrt(x), 1.0 / (b * math.sqrt(k / J - b**2 / (4 * J**2)))


# ----------------------------------------------------------------------------------------------
# Frequency domain


def test_diagonal_responses_peak_at_the_resonance(blowfly, mats):
    """|G11| and |G22| peak at f0 = 150 Hz (reference Sec. VI), on a 0.005 Hz grid."""
    f = np.linspace(140.0, 160.0, 4001)
    G = act.frequency_response(mats, f)
    for i in range(2):
        f_peak = f[np.argmax(np.abs(G[:, i, i]))]
        assert abs(f_peak - blowfly.actuator.resonance_freq) <= 0.005, (i, f_peak)


def test_quality_factor_and_torque_reach(blowfly, mats):
    """|G_ii(j w0)| / |G_ii(0)| = Q = 3, and the torque limit at resonance swings each axis
    through its reach: |G11(j w0)| u_max = stroke_reach / 2, |G22(j w0)| u_max =
    rotation_reach / 2 (the preset's design numbers)."""
    a = blowfly.actuator
    G0, Gw0 = act.frequency_response(mats, [0.0, a.resonance_freq])
    for i in range(2):
        assert abs(Gw0[i, i]) / abs(G0[i, i]) == pytest.approx(3.0, rel=1e-12)
    assert abs(Gw0[0, 0]) * a.torque_limit == pytest.approx(a.stroke_reach / 2, rel=1e-12)
    assert abs(Gw0[1, 1]) * a.torque_limit == pytest.approx(a.rotation_reach / 2, rel=1e-12)
    assert a.stroke_reach == pytest.approx(125 * DEG) and a.rotation_reach == pytest.approx(math.pi)


def test_cross_coupling_is_small_at_every_frequency(blowfly, mats):
    """|G12| / |G11| = |G21| / |G22| = coupling (5 %) from 0.1 Hz to 10 kHz: "almost
    decoupled"."""
    G = act.frequency_response(mats, np.logspace(-1, 4, 301))
    c = blowfly.actuator.coupling
    np.testing.assert_allclose(np.abs(G[:, 0, 1]) / np.abs(G[:, 0, 0]), c, rtol=1e-12)
    np.testing.assert_allclose(np.abs(G[:, 1, 0]) / np.abs(G[:, 1, 1]), c, rtol=1e-12)


def test_transfer_function_agrees_with_frequency_response(mats):
    """The python-control TransferFunction evaluates to the same G(j w) as frequency_response."""
    f = np.logspace(0, 3.5, 57)
    tf = act.transfer_function(mats)
    assert tf.ninputs == 2 and tf.noutputs == 2
    G_tf = np.moveaxis(tf(2j * np.pi * f), -1, 0)
    G = act.frequency_response(mats, f)
    np.testing.assert_allclose(G_tf, G, rtol=1e-10, atol=0)


@pytest.mark.parametrize("Q, f0, reach", [(1.2, 150.0, 125.0), (2.0, 150.0, 125.0),
                                          (3.0, 150.0, 125.0), (10.0, 80.0, 125.0),
                                          (50.0, 400.0, 40.0)])
def test_damping_derivation_puts_the_peak_at_f0_with_height_q(blowfly, Q, f0, reach):
    """For several Q and f0, the derived (zeta, w_n) and the matrices J, b, k give a resonant
    peak at exactly f0 and of exactly Q times the static gain, by the closed form of the peak
    (resonant_peak above, and the textbook M_r = 1/(2 zeta sqrt(1 - zeta^2)) at
    w_n sqrt(1 - 2 zeta^2))."""
    zeta, wn_over_wpeak = act.damping_for_peak(Q)
    assert 1 / (2 * zeta * math.sqrt(1 - zeta**2)) == pytest.approx(Q, rel=1e-12)
    assert wn_over_wpeak * math.sqrt(1 - 2 * zeta**2) == pytest.approx(1.0, rel=1e-12)
    # (the reach keeps the loaded thorax feasible, which loading the vehicle checks)
    ins = (blowfly.replace("actuator.stroke_reach_deg", reach)
           .replace("actuator.quality_factor", Q).replace("actuator.resonance_hz", f0))
    m = act.thorax_matrices(ins)
    w0 = 2 * math.pi * f0
    for i in range(2):
        J, b, k = m.M0[i, i], m.B_total[i, i], m.K0[i, i]
        w_peak, g_max = resonant_peak(J, b, k)
        assert w_peak == pytest.approx(w0, rel=1e-12)
        assert g_max * k == pytest.approx(Q, rel=1e-12)
    # the textbook zeta = 1/(2Q) with w_n = w0 would not: it peaks below f0 (145.8 Hz at Q = 3,
    # actuator.py), and 3.04 times the static gain
    if Q == 3.0:
        k = m.K0[0, 0]
        J = k / w0**2
        w_tb, g_tb = resonant_peak(J, 2 * (1 / (2 * Q)) * math.sqrt(k * J), k)
        assert w_tb / (2 * math.pi) == pytest.approx(145.8, abs=0.05)
        assert g_tb * k == pytest.approx(3.04, abs=0.005)


def test_aerodynamic_damping_is_the_drag_moment_describing_function(blowfly, mats):
    """With the load fed back, the stroke axis's structural damping is the total less b_aero,
    the linear damping that dissipates per cycle what the quasi-steady drag moment k_a phi'|phi'|
    does at amplitude Phi = stroke_reach / 2 and frequency w0:
    pi b w0 Phi^2 = k_a w0^2 Phi^3 int_0^2pi |cos|^3 = (8/3) k_a w0^2 Phi^3. k_a is measured
    here from the model's own hinge torque of a wing translating at the nominal angle of attack."""
    ins = blowfly
    model = vs.FlightModel(ins, drive="actuator")
    rotation = math.pi / 2 - ins.kinematics.aoa_mid  # angle of attack = aoa_mid, moving forward
    k_a = []
    for rate in (500.0, 1000.0):  # the nominal peak stroke rate is 806 rad/s
        x = model.state.from_dict({"stroke_rate_l": rate, "rotation_l": rotation,
                                   "stroke_rate_r": rate, "rotation_r": rotation})
        out = model.output.to_dict(model.evaluate(x=x)["y"])
        # the smoothing speed eps shifts alpha and |u|^2 by ~ (eps/u)^2 ~ 1e-5 at these rates
        assert out["aoa_l"] == pytest.approx(ins.kinematics.aoa_mid, rel=1e-4)
        k_a.append(-out["aero_stroke_torque_l"] / rate**2)
    assert k_a[0] == pytest.approx(k_a[1], rel=1e-4)  # quadratic in the rate
    w0, phi = 2 * math.pi * ins.actuator.resonance_freq, ins.actuator.stroke_reach / 2
    b_aero = (8 / 3) * k_a[1] * w0**2 * phi**3 / (math.pi * w0 * phi**2)
    assert mats.aero_damping == pytest.approx(b_aero, rel=1e-4)
    assert mats.B_total[0, 0] - mats.B0[0, 0] == pytest.approx(b_aero, rel=1e-4)
    # the rotation axis (x0 = 1/4: no aerodynamic moment) keeps its whole damping, and without
    # the load fed back both axes do
    assert mats.B0[1, 1] == mats.B_total[1, 1]
    unloaded = act.thorax_matrices(ins, aero_load=False)
    np.testing.assert_array_equal(unloaded.B0, unloaded.B_total)


# ----------------------------------------------------------------------------------------------
# Time domain


def _fit_amplitude(t, y, f):
    """Amplitude of the fundamental of y(t) over whole periods: least squares on 1, sin, cos."""
    A = np.column_stack([np.ones_like(t), np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t)])
    c = np.linalg.lstsq(A, y, rcond=None)[0]
    return math.hypot(c[1], c[2])


def test_torque_limit_at_resonance_reaches_the_stroke_reach(blowfly):
    """Time domain, without the frequency-domain code: the decoupled thorax (aero_load=False,
    the text's linear model) driven by u_stroke = u_max sin(2 pi f0 t) settles to a stroke
    amplitude of stroke_reach / 2 (62.5 deg), and the rotation, driven only through the 5 %
    coupling, to coupling * rotation_reach / 2 (4.5 deg)."""
    ins = blowfly
    a = ins.actuator
    model = vs.FlightModel(ins, drive="actuator", aero_load=False)
    S, n = 100, 15
    sim = Simulator(model, steps_per_beat=S, compiled=False)
    h = 1 / (ins.kinematics.frequency * S)
    t = h * np.arange(n * S)
    U = np.zeros((n * S, 4))
    U[:, 0] = U[:, 2] = a.torque_limit * np.sin(2 * np.pi * a.resonance_freq * t)
    r = sim.run(n, u=U, check=False)  # the wings drag the body, which may tumble: not checked
    # after 14 beats the transient has decayed by exp(-zeta w_n t) = exp(-15)
    last = slice(len(r.t) - S - 1, len(r.t) - 1)
    f0 = a.resonance_freq
    # the zero-order hold of u (one sample per step) scales the fundamental of the input by
    # sinc(pi/S) = 1 - 1.6e-4 at S = 100; what remains (aliased harmonics of the hold, RK4
    # error) is ~ 1/(Q S^3): measured 5e-7 of the amplitude
    zoh = math.sin(math.pi / S) / (math.pi / S)
    for side in ("l", "r"):
        stroke = _fit_amplitude(r.t[last], r.s(f"stroke_{side}")[last], f0)
        rotation = _fit_amplitude(r.t[last], r.s(f"rotation_{side}")[last], f0)
        assert stroke == pytest.approx(zoh * a.stroke_reach / 2, rel=1e-5)
        assert rotation == pytest.approx(zoh * a.coupling * a.rotation_reach / 2, rel=1e-5)


def _inverse_dynamics_tracking(models, S: int, n_beats: int, mid_step: bool) -> np.ndarray:
    """Max |wing angle error| (stroke_l, rotation_l, stroke_r, rotation_r) of the actuator drive
    fed the prescribed drive's actuator_torque output, sampled at each step's start (the plain
    zero-order hold) or at its midpoint (the ZOH's phase lag of h/2 removed)."""
    mp, ma = models
    rp = Simulator(mp, S, compiled=False).run(n_beats)
    h = rp.t[1] - rp.t[0]
    if mid_step:
        xm = 0.5 * (rp.x[:-1] + rp.x[1:])  # body state at mid-step (it barely moves)
        tm = rp.t[:-1] + h / 2
        res = mp.function.map(len(tm)).call({"x": xm.T, "u": mp.u0, "p": mp.p0,
                                             "t": tm[None, :]})
        U = res["actuator_torque"].full().T
    else:
        U = rp.y[:, mp.output.slice("actuator_torque")]
    assert np.abs(U).max() < mp.insect.actuator.torque_limit  # the saturation never acts
    q0 = rp.y[0, mp.output.slice("wing_q")]
    dq0 = rp.y[0, mp.output.slice("wing_dq")]
    wings = [v for i in range(4) for v in (q0[i], dq0[i])]
    # order of the actuator wing states: stroke, stroke rate, rotation, rotation rate per wing
    x0 = np.r_[rp.x[0, :12], wings]
    ra = Simulator(ma, S, compiled=False).run(n_beats, x0=x0, u=U)
    q_a = ra.y[:, ma.output.slice("wing_q")]
    return np.abs(q_a - rp.y[:, mp.output.slice("wing_q")]).max(axis=0)


@pytest.fixture(scope="module")
def both_drives(blowfly):
    return (vs.FlightModel(blowfly, drive="prescribed"),
            vs.FlightModel(blowfly, drive="actuator"))


def test_inverse_dynamics_torques_reproduce_the_prescribed_wing_motion(both_drives):
    """The prescribed drive's actuator_torque is the input of Eq. 20 (with the aerodynamic load)
    that makes the thorax follow the kinematics: fed into the actuator drive from the same wing
    state, the wings follow the prescribed stroke and rotation over 4 wingbeats. Sampled at the
    step midpoints, the tracking error is second order in the step; the plain zero-order hold of
    start-of-step samples lags by h/2 and is first order."""
    err = {(S, mid): np.degrees(_inverse_dynamics_tracking(both_drives, S, 4, mid))
           for S in (100, 200) for mid in (True, False)}
    # measured (deg, stroke / rotation): mid 0.012 / 0.0071 at S = 100, 0.0029 / 0.0018 at 200;
    # start 1.52 / 1.67 at 100, 0.76 / 0.84 at 200 (of a 49 deg stroke, 50 deg rotation)
    assert err[100, True].max() < 0.03
    assert err[100, False].max() < 3.0
    assert np.all(err[100, True] / err[200, True] > 3.5)
    assert np.all((1.8 < err[100, False] / err[200, False]) & (err[100, False] / err[200, False]
                                                                < 2.2))
    # left and right are mirror images and track identically
    for e in err.values():
        assert e[0] == pytest.approx(e[2], rel=1e-9) and e[1] == pytest.approx(e[3], rel=1e-9)


# ----------------------------------------------------------------------------------------------
# Bad design values


def _unchecked(ins: vs.Insect, **actuator) -> vs.Insect:
    """A copy with actuator fields (SI) changed, bypassing the load-time validation."""
    return dataclasses.replace(ins, actuator=dataclasses.replace(ins.actuator, **actuator))


def test_infeasible_stroke_reach_is_refused_with_the_fields_named(blowfly):
    """The preset documents that Q = 3 caps the stroke reach at 136 deg (the drag alone would be
    all the damping Q allows). 135 deg passes; 137 deg and more are refused with a ParameterError
    naming quality_factor and stroke_reach_deg, when the vehicle loads and by thorax_matrices and
    FlightModel (both drives) themselves; the decoupled model (aero_load=False) accepts them."""
    m = act.thorax_matrices(blowfly.replace("actuator.stroke_reach_deg", 135.0))
    assert 0 < m.B0[0, 0] < 0.05 * m.B_total[0, 0]  # barely any structural damping left
    for reach in (137.0, 200.0):
        with pytest.raises(vs.ParameterError) as e:
            blowfly.replace("actuator.stroke_reach_deg", reach)
        ins = _unchecked(blowfly, stroke_reach=reach * DEG)
        errors = [e]
        for call in (lambda ins=ins: act.thorax_matrices(ins),
                     lambda ins=ins: vs.FlightModel(ins, drive="prescribed"),
                     lambda ins=ins: vs.FlightModel(ins, drive="actuator")):
            with pytest.raises(vs.ParameterError) as e:
                call()
            errors.append(e)
        for e in errors:
            assert "actuator.quality_factor = 3" in str(e.value)
            assert f"stroke_reach_deg = {reach:g}" in str(e.value)
        act.thorax_matrices(ins, aero_load=False)
        vs.FlightModel(ins, drive="actuator", aero_load=False)


def test_low_quality_factor_is_refused(blowfly):
    """A lower Q leaves less total damping at the same reach (b = 2 zeta k / w_n falls as zeta
    grows toward 1/sqrt 2), so at 125 deg Q = 1.1 cannot carry the drag, while Q = 1.2 can;
    Q <= 1 has no resonant peak at all and is refused by the schema and by damping_for_peak."""
    blowfly.replace("actuator.quality_factor", 1.2)
    with pytest.raises(vs.ParameterError, match="actuator.quality_factor = 1.1"):
        blowfly.replace("actuator.quality_factor", 1.1)
    with pytest.raises(vs.ParameterError, match="actuator.quality_factor = 1.1"):
        act.thorax_matrices(_unchecked(blowfly, quality_factor=1.1))
    with pytest.raises(vs.ParameterError, match="actuator.quality_factor"):
        blowfly.replace("actuator.quality_factor", 1.0)
    with pytest.raises(vs.ParameterError, match="quality_factor"):
        act.damping_for_peak(1.0)
