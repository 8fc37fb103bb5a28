"""Wingbeat averaging, hover trim, the periodic hover orbit, linearisation and stability.

Independent checks: convergence of the quadrature with its order; the trim's force balance at
round-off (and lift = weight exactly); the periodic orbit closing; exact Jacobians against
central finite differences; the averaged model against the full flapping simulation from the same
perturbed hover; Floquet multipliers against exp(lambda T) where averaging is accurate; the
thorax's periodic steady state against a long, tightly toleranced ODE integration.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import vifs_sym as vs
from analysis.stability import floquet, modes
from ocp.linearize import LATERAL, LONGITUDINAL, averaged_model, linearize
from ocp.trim import TrimError, hover_trim, periodic_orbit
from vifs_sym.averaging import (
    AveragedModel,
    actuator_mean_function,
    torque_waveform,
    wingbeat_mean_function,
)
from vifs_sym.integrators import Simulator, explicit_rk_step


@pytest.fixture(scope="module")
def lin(blowfly, trim):
    return linearize(blowfly, trim)


@pytest.mark.parametrize("moving", [False, True])
def test_averaging_converges_with_quadrature_order(blowfly, moving):
    """The mean force by the rectangle rule over n phases, against n = 512 (in units of g).
    At hover the error falls by ~4 orders of magnitude from n = 8 to 48 (measured: 1.3e-2,
    6.8e-4, 3.5e-5, 3.5e-6 at 8, 16, 32, 48). With the body moving (0.2 m/s forward, 3 rad/s
    yaw) the air-relative wing velocity crosses zero away from stroke reversal, where the
    eps-smoothed sign has a sharp (1 cm/s) corner, and convergence turns algebraic beyond
    n ~ 48 (measured 6.5e-5 at 48, 2.9e-5 at 128)."""
    m = vs.FlightModel(blowfly)
    x = np.zeros(12)
    if moving:
        x[6], x[11] = 0.2, 3.0
    g = blowfly.environment.gravity
    vals = {n: wingbeat_mean_function(m, n)(x, m.u0, m.p0)[1].full().ravel()[6:9] / g
            for n in (8, 16, 32, 48, 512)}
    err = {n: np.max(np.abs(v - vals[512])) for n, v in vals.items() if n != 512}
    assert err[8] > err[16] > err[32] > err[48]
    assert err[16] < err[8] / 10
    assert err[48] < (1e-4 if moving else 1e-5)


def test_trim_balances_at_round_off(blowfly, trim):
    """Zero mean force and torque at hover: residual at round-off, mean lift = weight, the
    mirror-symmetric solution (left = right), level attitude, inside the torque limit."""
    assert trim.residual_relative < 1e-12
    assert trim.mean_lift == pytest.approx(blowfly.weight, rel=1e-10)
    k = trim.kinematics
    for n in ("amplitude", "aoa_mid", "rotation_phase"):
        assert k[f"{n}_left"] == pytest.approx(k[f"{n}_right"], abs=1e-9)
    assert abs(trim.x[3]) < 1e-9 and abs(trim.x[4]) < 1e-6
    assert trim.peak_actuator_torque <= blowfly.actuator.torque_limit * (1 + 1e-9)
    # the nominal kinematics carry 1.065 x the weight: trim must lower the amplitude
    assert k["amplitude_left"] < blowfly.kinematics.stroke_amplitude


def test_trim_reaches_the_torque_limit_when_it_must(blowfly):
    """A heavier vehicle needs more amplitude: at 110 mg the trim is still inside the limit
    (9.6 uN m), at 120 mg the limit is active (the trim trades angle of attack for amplitude),
    and at 300 mg there is no hover at all and the error says so."""
    assert not hover_trim(blowfly.replace("body.mass_mg", 110.0)).torque_limit_active
    heavier = hover_trim(blowfly.replace("body.mass_mg", 120.0))
    assert heavier.torque_limit_active
    assert heavier.residual_relative < 1e-10
    assert heavier.peak_actuator_torque < blowfly.actuator.torque_limit * (1 + 1e-8)


def test_periodic_orbit_closes(orbit):
    """The full time-periodic model returns to its state after one wingbeat."""
    assert orbit.residual < 1e-12
    # the body rocks in pitch within the wingbeat: a periodic orbit, not an equilibrium
    assert abs(orbit.x0[10]) > 1.0


def test_jacobians_match_central_differences(blowfly, trim, lin):
    """A and B from CasADi's exact derivatives against central finite differences of the
    averaged dynamics."""
    avg = averaged_model(blowfly, trim)
    z0 = np.array([trim.kinematics[n] for n in lin.inputs])
    f = lambda x, z: avg.dynamics(x, z, avg.p0, 0).full().ravel()  # noqa: E731
    for M, n, arg in ((lin.A, 12, "x"), (lin.B, 8, "z")):
        fd = np.zeros_like(M)
        for j in range(n):
            h = 1e-6
            dx = np.zeros(n)
            dx[j] = h
            if arg == "x":
                fd[:, j] = (f(trim.x + dx, z0) - f(trim.x - dx, z0)) / (2 * h)
            else:
                fd[:, j] = (f(trim.x, z0 + dx) - f(trim.x, z0 - dx)) / (2 * h)
        assert np.allclose(M, fd, rtol=1e-5, atol=1e-6 * np.abs(M).max())


def test_longitudinal_and_lateral_decouple(lin):
    assert lin.coupling < 1e-12


def test_hover_is_unstable_like_hovering_insects(blowfly, lin):
    """Longitudinal: one unstable oscillatory mode and two stable subsidences, the pattern
    published for hovering insects (Sun & Xiong 2005, J. Exp. Biol. 208, bumblebee; Cheng &
    Deng 2011, IEEE T-RO 27). Lateral: an unstable divergence of roll and side-slip."""
    idx = [lin.states.index(n) for n in LONGITUDINAL]
    lon = modes(lin.A[np.ix_(idx, idx)], LONGITUDINAL, blowfly)
    unstable = [m for m in lon if m.eigenvalue.real > 0]
    assert len(unstable) == 1 and abs(unstable[0].eigenvalue.imag) > 1.0
    assert "pitch" in unstable[0].dominant_states
    assert sum(m.eigenvalue.real < 0 and abs(m.eigenvalue.imag) < 1e-9 for m in lon) == 2
    idx = [lin.states.index(n) for n in LATERAL]
    lat = modes(lin.A[np.ix_(idx, idx)], LATERAL, blowfly)
    assert sum(m.eigenvalue.real > 0 for m in lat) == 1


def test_floquet_matches_averaging_for_the_longitudinal_modes(blowfly, orbit, lin):
    """For the longitudinal modes the Floquet multipliers of the full model equal exp(lambda T)
    of the averaged one to within 1.5 % of mu - 1, and the monodromy is block-diagonal like A.
    The lateral roll modes differ by ~40 %: see the next test for why."""
    fl = floquet(blowfly, orbit, lin)
    assert fl.block_leak < 1e-9
    lon = [c for c in fl.comparison if c["subsystem"] == "longitudinal"]
    assert len(lon) == 4
    for c in lon:
        assert c["relative_difference_of_mu_minus_1"] < 0.015


def test_lateral_gap_is_a_higher_order_averaging_effect(blowfly):
    """Frozen-state averaging is the first term of an expansion in |A| T (the Jacobian of the
    fast dynamics times the wingbeat period); the next term, ~|A|^2 T, is what separates the
    lateral Floquet exponents from the averaged eigenvalues (roll has the smallest inertia and
    the fastest modes). Doubling the wingbeat frequency at the same lift (half the amplitude,
    the thorax retuned) shrinks the gap of the unstable lateral mode, as such a term must;
    cf. Taha et al. 2015, Bioinspir. Biomim. 10, 016002, on higher-order averaging in hover."""
    gaps = []
    for k in (1, 2):
        # in this order, so that every intermediate vehicle is a valid one
        ins = (blowfly.replace("actuator.stroke_reach_deg", 125 / k)
               .replace("kinematics.stroke_amplitude_deg", 98 / k)
               .replace("kinematics.frequency_hz", 150 * k)
               .replace("actuator.resonance_hz", 150 * k))
        t = hover_trim(ins)
        fl = floquet(ins, periodic_orbit(ins, t, steps_per_beat=20), linearize(ins, t))
        unstable = max((c for c in fl.comparison if c["subsystem"] == "lateral"),
                       key=lambda c: c["averaged_lambda_1_s"][0])
        gaps.append(abs(unstable["floquet_exponent_1_s"][0] - unstable["averaged_lambda_1_s"][0])
                    / abs(unstable["averaged_lambda_1_s"][0]))
    assert gaps[0] > 0.2  # 38 % at 150 Hz
    assert gaps[1] < 0.5 * gaps[0]  # 11 % at 300 Hz


def test_averaged_and_full_model_agree_from_a_perturbed_hover(blowfly, trim, orbit):
    """From the same small pitch perturbation of hover, the averaged model (integrated finely)
    and the full flapping model (compiled RK4, sampled once per wingbeat, relative to the
    periodic orbit) agree over 20 wingbeats to within 3 % of the excursion."""
    m = vs.FlightModel(blowfly)
    n_beats, S = 20, 40
    d = np.zeros(12)
    d[4] = np.radians(0.5)
    full = Simulator(m, S, outputs=False).run(n_beats, x0=orbit.x0 + d, u=orbit.u)
    dev_full = full.x[::S] - orbit.x0  # at wingbeat boundaries
    step = explicit_rk_step(AveragedModel(blowfly).dynamics, "rk4")
    T = 1 / blowfly.kinematics.frequency
    x = trim.x + d
    dev_avg = [x - trim.x]
    for _ in range(n_beats):
        for _ in range(4):
            x = step(x, trim.u, m.p0, 0, T / 4).full().ravel()
        dev_avg.append(x - trim.x)
    dev_avg = np.array(dev_avg)
    i = m.state.index("pitch")
    excursion = np.max(np.abs(dev_full[:, i]))
    assert excursion > 1.5 * d[4]  # the unstable oscillation swung through (to -1.02 deg)
    assert np.max(np.abs(dev_full[:, i] - dev_avg[:, i])) < 0.03 * excursion


def test_thorax_steady_state_matches_a_long_integration(blowfly):
    """The periodic steady state of the actuator-driven wings (rootfinder on one period of RK4)
    against a tight DOP853 integration of the same equations over 30 wingbeats, body frozen."""
    m = vs.FlightModel(blowfly, drive="actuator")
    F = actuator_mean_function(m, 128)
    c = np.zeros(12)
    c[0], c[2], c[8], c[5], c[11] = 1e-6, 8e-6, 8e-6, 6e-6, 6e-6
    xw0 = F(np.zeros(12), c, m.p0)[2].full().ravel()
    ts, xs = ca.SX.sym("t"), ca.SX.sym("x", 20)
    f = ca.Function("f", [ts, xs], [m.dynamics(xs, torque_waveform(ts, 150, ca.DM(c)), m.p0, ts)])
    sol = solve_ivp(lambda t, x: f(t, np.r_[np.zeros(12), x]).full().ravel()[12:],
                    (0, 30 / 150), np.zeros(8), rtol=1e-11, atol=1e-12, method="DOP853")
    ref = sol.y[:, -1]
    scale = np.array([1, 942, 1, 942] * 2)  # rad and rad/s at 150 Hz
    assert np.max(np.abs(xw0 - ref) / scale) < 3e-3
    # the rotation axis carries no aerodynamic load (x0 = 1/4): linear, so RK4-exact
    assert abs(xw0[2] - ref[2]) < 1e-6


def test_heavy_vehicle_has_no_trim(blowfly):
    with pytest.raises(TrimError, match="blowfly_mfi.*(torque limit|balance)"):
        hover_trim(blowfly.replace("body.mass_mg", 300.0))
