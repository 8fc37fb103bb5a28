"""The wingbeat-rate control design (ocp.design, ocp.lqr, ocp.kalman, ocp.mpc), each part
against something independent of its own formula:

- design: Phi, Gamma against central differences of the compiled-model Simulator's wingbeat
  (the plant a closed loop flies), y0, C, D against differences of the wingbeat means of its
  outputs, the torque model against differences of the generator's torque; the body/wing
  block's eigenvalues as the Floquet multipliers of the commanded orbit (the orbit closes, hover
  is invariant in position and yaw, and their product obeys Liouville's formula);
- LQR: the gain against python-control's dlqr; the closed loop on the whole exact map stable;
- Kalman filter: the gain against python-control's dlqe and the Riccati recursion iterated to
  its fixed point, the prior covariance against a Monte Carlo run of the filter on the linear
  model with the noise it is tuned for, convergence on a noise-free linear simulation; the
  motion-capture reading model against the reading the closed loop takes from the Simulator;
  the filter in the closed loop on the nonlinear plant without noise (deterministic, converging);
- MPC: the OSQP path against cvxpy's solve with another solver (Clarabel), the LQR where no
  limit is active, the torque limit where one is.

Two design models are built once for the module: without sensors (~5-10 s), and with the
ocelli, compass and halteres (~12-20 s). The optic flow sensor is left out: its Jacobian costs
~30 s more, and at hover it carries next to no linear information (ocp/kalman.py).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from analysis.closed_loop import ClosedLoop, Scenario
from ocp.design import POSITION, design_model
from ocp.kalman import (
    KalmanFilter,
    MotionCapture,
    measurement_model,
    position_before_end,
    process_covariance,
)
from ocp.lqr import AXIS_SCALES, LQR, state_scales
from ocp.mpc import LinearMPC, phase_rows
from vifs_sym.controls import control_bounds, stroke_extents
from vifs_sym.integrators import Simulator
from vifs_sym.sensors import make_sensors

SENSORS = "ocelli,compass,halteres"
AXIS_SIZE = np.array(list(AXIS_SCALES.values()))


@pytest.fixture(scope="module")
def design(blowfly):
    return design_model(blowfly)


@pytest.fixture(scope="module")
def sensed(blowfly):
    return design_model(blowfly, make_sensors(SENSORS))


def deviation(design, **values) -> np.ndarray:
    """s with the named entries set (SI)."""
    s = np.zeros(len(design.states))
    for name, value in values.items():
        s[design.states.index(name)] = value
    return s


class BeatMap:
    """The plant's wingbeat as the closed loop flies it: Simulator.step of design.model from
    x_orbit + dx under the command of axes v after v_prev (CasADi's VM: no compile)."""

    def __init__(self, design):
        self.design, self.model = design, design.model
        self.sim = Simulator(design.model, design.steps_per_beat, compiled=False)
        self.readings = [self.model.output.index(n) for n in design.measured]
        self.nx = self.model.nx

    def __call__(self, s, v):
        d, m = self.design, self.model
        dx, v_prev = s[:self.nx], s[self.nx:]
        u = m.command(d.command(v), d.command(v_prev), 0.0)
        x_end = self.sim.step(d.x_orbit + dx, u, t0=0.0)
        return x_end, self.sim.beat_outputs[:, self.readings].mean(axis=0)

    def jacobians(self, rel: float = 1e-4):
        """Central differences of (x_end, y_mean) in s and v, each entry stepped by rel times
        its typical size (ocp.lqr.state_scales, AXIS_SCALES)."""
        d = self.design
        ns, na = len(d.states), len(d.axes)
        s0, v0 = np.zeros(ns), np.zeros(na)
        cols = []
        for i, h in enumerate(rel * state_scales(d, d.states)):
            e = np.zeros(ns)
            e[i] = h
            (xp, yp), (xm, ym) = self(s0 + e, v0), self(s0 - e, v0)
            cols.append(np.r_[xp - xm, yp - ym] / (2 * h))
        Js = np.array(cols).T
        cols = []
        for j, h in enumerate(rel * AXIS_SIZE):
            e = np.zeros(na)
            e[j] = h
            (xp, yp), (xm, ym) = self(s0, v0 + e), self(s0, v0 - e)
            cols.append(np.r_[xp - xm, yp - ym] / (2 * h))
        Jv = np.array(cols).T
        nx = self.nx
        return Js[:nx], Jv[:nx], Js[nx:], Jv[nx:]


def relative_error(A, B, axis):
    """max over rows (axis=1) or columns (axis=0) of |A - B| / |B| (Euclidean norms)."""
    return float(np.max(np.linalg.norm(A - B, axis=axis)
                        / np.maximum(np.linalg.norm(B, axis=axis), 1e-300)))


@pytest.fixture(scope="module")
def fd_bare(design):
    return BeatMap(design).jacobians()


@pytest.fixture(scope="module")
def fd_sensed(sensed):
    beat = BeatMap(sensed)
    x_end, y = beat(np.zeros(len(sensed.states)), np.zeros(len(sensed.axes)))
    return (x_end, y), beat.jacobians()


# --------------------------------------------------------------------------------------------
# the design model


def test_phi_and_gamma_are_the_simulated_wingbeats_derivatives(design, fd_bare):
    """Phi and Gamma (CasADi's derivative of one_beat_map) against central differences of the
    Simulator's wingbeat from x_orbit with the command model.command(design.command(v),
    design.command(v_prev), 0): every column within 1e-6 of its norm (measured 3e-8; the
    difference's own error is ~1e-8 at steps of 1e-4 of each state's size). The last rows of
    s (the previous command) take the new command: v_{k-1} of wingbeat k+1 is v_k."""
    Fs, Fv, _, _ = fd_bare
    nx = design.model.nx
    assert relative_error(Fs, design.Phi[:nx], axis=0) < 1e-6
    assert relative_error(Fv, design.Gamma[:nx], axis=0) < 1e-6
    na = len(design.axes)
    np.testing.assert_array_equal(design.Phi[nx:], np.zeros((na, nx + na)))
    np.testing.assert_array_equal(design.Gamma[nx:], np.eye(na))


def test_sensed_design_and_its_readings_are_the_simulated_derivatives(sensed, fd_sensed):
    """With the ocelli, compass and halteres, their filter states in s: Phi, Gamma against
    differences of the Simulator's wingbeat; y0 the wingbeat means of the readings on the
    orbit (the haltere's pitch-rate channel carries its beat-frequency bias there, -8.8 rad/s)
    and C, D against differences of those means. Each row or column within 1e-6 (measured
    1e-7 for Phi, 1e-9 for C and D). The sensors' filters are on their periodic steady state:
    the orbit closes in every state."""
    (x_end, y_orbit), (Fs, Fv, Cs, Dv) = fd_sensed
    nx = sensed.model.nx
    assert sensed.measured == ["ocelli_y1", "ocelli_y2", "compass", "haltere_wx",
                               "haltere_wy", "haltere_wz"]
    np.testing.assert_allclose(x_end, sensed.x_orbit, rtol=0, atol=1e-9)
    np.testing.assert_allclose(sensed.y0, y_orbit, rtol=1e-12, atol=1e-12)
    assert sensed.y0[sensed.measured.index("haltere_wy")] < -5.0
    assert relative_error(Fs, sensed.Phi[:nx], axis=0) < 1e-6
    assert relative_error(Fv, sensed.Gamma[:nx], axis=0) < 1e-6
    assert relative_error(Cs, sensed.C, axis=1) < 1e-6
    assert relative_error(Dv, sensed.D, axis=1) < 1e-6


def test_torque_model_is_the_generators_torque_to_first_order(design):
    """u0, Tv, Tp against the generator's commanded torque (model.torque_function) at the
    model's phases: u0 on the orbit exactly, Tv and Tp against central differences in v_k and
    v_{k-1}, each column within 1e-6 of its norm. Guards the phase-major row order (4
    channels a phase) and the roles of the command and the previous one."""
    d, tq = design, design.torque
    m, f = d.model, d.insect.kinematics.frequency

    def torques(v, v_prev):
        u = m.command(d.command(v), d.command(v_prev), 0.0)
        return np.concatenate([m.torque_function(u, m.p0, j / (tq.n_phase * f)).full().ravel()
                               for j in range(tq.n_phase)])

    zero = np.zeros(len(d.axes))
    np.testing.assert_allclose(tq.u0, torques(zero, zero), rtol=1e-12, atol=1e-20)
    Tv, Tp = np.zeros_like(tq.Tv), np.zeros_like(tq.Tp)
    for j, h in enumerate(1e-4 * AXIS_SIZE):
        e = np.zeros(len(d.axes))
        e[j] = h
        Tv[:, j] = (torques(e, zero) - torques(-e, zero)) / (2 * h)
        Tp[:, j] = (torques(zero, e) - torques(zero, -e)) / (2 * h)
    assert relative_error(Tv, tq.Tv, axis=0) < 1e-6
    assert relative_error(Tp, tq.Tp, axis=0) < 1e-6
    assert tq.u0.size == 4 * tq.n_phase
    assert np.max(np.abs(tq.u0)) < tq.limit  # hover fits inside the limit


def test_body_and_wing_block_holds_the_floquet_multipliers_of_the_commanded_orbit(design,
                                                                                  fd_bare):
    """The body/wing block of Phi is the monodromy matrix of the commanded periodic orbit:
    - the orbit closes under the Simulator (max |x(T) - x(0)| < 1e-11);
    - its eigenvalues are those of the monodromy matrix differenced from the Simulator
      (matched one to one within 1e-6);
    - hover is invariant in position and yaw: four multipliers 1 with those unit vectors as
      eigenvectors;
    - Liouville's formula: the product of the multipliers is exp of the integral of the trace
      of the model's Jacobian along the orbit (1 % measured: the RK4 map of 40 steps against
      the exact flow, which has sharp features at stroke reversal), within 3 %;
    - at least one multiplier outside the unit circle: open-loop hover is unstable."""
    m, nx = design.model, design.model.nx
    Fx = design.Phi[:nx, :nx]
    beat = BeatMap(design)
    x_end, _ = beat(np.zeros(len(design.states)), np.zeros(len(design.axes)))
    np.testing.assert_allclose(x_end, design.x_orbit, rtol=0, atol=1e-11)

    mu = np.linalg.eigvals(Fx)
    mu_fd = list(np.linalg.eigvals(fd_bare[0][:, :nx]))
    for value in mu:
        j = int(np.argmin(np.abs(np.array(mu_fd) - value)))
        assert abs(mu_fd.pop(j) - value) < 1e-6
    for name in ["x", "y", "z", "yaw"]:
        e = np.zeros(nx)
        e[m.state.index(name)] = 1.0
        np.testing.assert_allclose(Fx @ e, e, rtol=0, atol=1e-12)
    assert np.sum(np.abs(mu - 1) < 1e-9) == 4

    x, u, p, t = m.dynamics.sx_in()
    trace = ca.Function("trace", [x, u, p, t],
                        [ca.trace(ca.jacobian(m.dynamics(x, u, p, t), x))])
    S, T = 400, design.period
    fine = Simulator(m, S, compiled=False)
    u0 = m.command(design.z_orbit)
    fine.step(design.x_orbit, u0)
    integral = T * np.mean([float(trace(fine.beat_states[k], u0, m.p0, k * T / S))
                            for k in range(S)])
    sign, logdet = np.linalg.slogdet(Fx)
    assert sign > 0
    assert abs(logdet - integral) < 0.03
    assert np.max(np.abs(mu)) > 1.01


# --------------------------------------------------------------------------------------------
# LQR


@pytest.mark.parametrize("position", [True, False])
def test_lqr_gain_is_python_controls_dlqr(design, position):
    """K against control.dlqr on the same A, B, Q, R (the design's physical states, with or
    without position), and the cost-to-go P its S."""
    import control

    lqr = LQR(design, position=position, input_weight=30.0)
    A = design.Phi[np.ix_(lqr.idx, lqr.idx)]
    B = design.Gamma[lqr.idx, :]
    K, S, _ = control.dlqr(A, B, lqr.weights.Q, lqr.weights.R)
    np.testing.assert_allclose(lqr.K, K, rtol=1e-8, atol=1e-10 * np.max(np.abs(K)))
    np.testing.assert_allclose(lqr.P, S, rtol=1e-8, atol=1e-10 * np.max(np.abs(S)))


def closed_loop_map(design, lqr):
    """Phi - Gamma K over the whole of s (K acting on its states, zero on the others)."""
    K = np.zeros((len(design.axes), len(design.states)))
    K[:, lqr.idx] = lqr.K
    return design.Phi - design.Gamma @ K


def test_lqr_closes_a_stable_loop_on_the_whole_exact_map(design, sensed):
    """The LQR's loop over the whole state of the exact map (sensor filters included, where
    the LQR has no gain) is stable: with position feedback every eigenvalue is inside the
    unit circle; without it, all but the three position modes, which are neutral (1: hover
    holds any position). The open loop is not."""
    lqr = LQR(design, position=True, input_weight=30.0)
    assert np.max(np.abs(np.linalg.eigvals(design.Phi))) > 1.01
    assert np.max(np.abs(np.linalg.eigvals(closed_loop_map(design, lqr)))) < 1.0
    for d in (design, sensed):
        lqr = LQR(d, position=False, input_weight=30.0)
        mu = np.abs(np.linalg.eigvals(closed_loop_map(d, lqr)))
        assert np.sum(np.abs(mu - 1) < 1e-9) == 3
        assert np.sort(mu)[-4] < 1.0


# --------------------------------------------------------------------------------------------
# the Kalman filter


@pytest.fixture(scope="module")
def kalman(sensed):
    return KalmanFilter.build(sensed)


def test_kalman_gain_against_dlqe_and_the_riccati_recursion(sensed, kalman):
    """python-control's dlqe returns the predictor's gain A P C' (C P C' + R)^-1 with the
    prior covariance P; the filter's correction gain L (for the correction before the
    prediction) must be that with A taken off: A L = dlqe's gain, with the same P. And P is
    the fixed point of the Riccati recursion of the prior covariance, iterated from Q (a
    different algorithm from the Schur method of solve_discrete_are)."""
    import control

    kf = kalman
    A, C = kf.A, kf.measurement.C
    Q = process_covariance(sensed, kf.states)
    R = np.diag(kf.measurement.std ** 2)
    L_pred, P, _ = control.dlqe(A, np.eye(len(A)), C, Q, R)
    np.testing.assert_allclose(A @ kf.L, L_pred, rtol=1e-8, atol=1e-10 * np.max(np.abs(L_pred)))
    np.testing.assert_allclose(kf.P, P, rtol=1e-8, atol=1e-12 * np.max(np.abs(P)))
    Pk = Q.copy()
    for _ in range(20000):
        gain = Pk @ C.T @ np.linalg.inv(C @ Pk @ C.T + R)
        Pk = A @ (Pk - gain @ C @ Pk) @ A.T + Q
    assert np.max(np.abs(Pk - kf.P)) < 1e-9 * np.max(np.abs(kf.P))


def test_kalman_prior_covariance_is_the_error_covariance_of_a_noisy_run(sensed, kalman):
    """The filter run on the linear design model driven by the process and reading noise it is
    tuned for (seeded; LQR feedback on the estimate keeps the unstable plant bounded): the
    empirical variance of the prior error (truth - prediction) of roll, pitch and the three
    rates is P's, within 7 % (measured 0.2-1.7 % over 30000 wingbeats). The posterior
    variance would be 18-31 % lower for these states, so the test tells the two apart."""
    kf = kalman
    kf.reset()
    lqr = LQR(sensed, position=False, input_weight=30.0)
    k_cols = [kf.states.index(n) for n in lqr.weights.states]
    q_std = np.sqrt(np.diag(process_covariance(sensed, kf.states)))
    m = kf.measurement
    rng = np.random.default_rng(1)
    s = np.zeros(len(kf.states))
    burn, n = 1000, 30000
    sq = np.zeros(len(kf.states))
    for k in range(burn + n):
        v = -lqr.K @ kf.estimate[k_cols]
        if k >= burn:
            sq += (s - kf.estimate) ** 2
        y = m.y0 + m.C @ s + m.D @ v + m.std * rng.standard_normal(m.std.size)
        kf.update(y, v)
        s = kf.A @ s + kf.B @ v + q_std * rng.standard_normal(s.size)
    kf.reset()
    for name in ("roll", "pitch", "wx", "wy", "wz"):
        i = kf.states.index(name)
        assert sq[i] / n == pytest.approx(kf.P[i, i], rel=0.07), name


def test_kalman_converges_on_a_noise_free_linear_simulation(sensed, kalman):
    """The design model simulated without noise (position included, the LQR closing the loop
    on the true state) from 5 deg of roll and pitch; the filter starts at zero. Its estimate
    converges to the truth: roll and pitch within 1 % of their start error after 30
    wingbeats (200 ms), every state within 1e-5 of its typical size after 3000, 1e-5 of its
    largest error (measured 2.6e-6 and 4e-7: the slowest error mode, the heave velocity that
    no sensor of this set reads, decays by 0.9955 a wingbeat, the open-loop heave damping)."""
    kf, d = kalman, sensed
    kf.reset()
    lqr = LQR(d, position=False, input_weight=30.0)
    s = deviation(d, roll=math.radians(5), pitch=math.radians(5))
    idx = d.index(kf.states)
    scale = state_scales(d, kf.states)
    attitude = [kf.states.index("roll"), kf.states.index("pitch")]
    largest = 0.0
    for k in range(3000):
        error = np.abs(kf.estimate - s[idx])
        largest = max(largest, np.max(error / scale))
        if k == 30:
            assert np.max(error[attitude]) < 0.01 * math.radians(5)
        v = -lqr.K @ s[lqr.idx]
        kf.update(d.y0 + d.C @ s + d.D @ v, v)
        s = d.Phi @ s + d.Gamma @ v
    final = np.max(np.abs(kf.estimate - s[idx]) / scale)
    assert final < 1e-5 and final < 1e-5 * largest
    kf.reset()


class MocapReading:
    """The motion-capture reading the closed loop takes after a wingbeat from (s, v): the
    Simulator's step positions interpolated `latency` before its end (closed_loop)."""

    def __init__(self, design, mocap):
        self.beat, self.mocap, self.period = BeatMap(design), mocap, design.period
        self.pos = [design.model.state.index(n) for n in POSITION]

    def __call__(self, s, v):
        self.beat(s, v)
        return position_before_end(self.beat.sim.beat_states[:, self.pos], self.period,
                                    self.mocap.latency)


def test_mocap_reading_model_is_the_closed_loops_reading_to_first_order(design):
    """The motion-capture rows of the measurement model (the position `latency` before the end
    of wingbeat k as y0 + C s_k + D v_k, through the map) against the reading the closed loop
    takes from the Simulator, as changes from the orbit's reading: within 0.1 of the capture
    noise (10 um) from starts of a few degrees, cm/s and mm (measured up to 7 um, the
    second-order terms: e.g. 5 cm/s forward at 2 deg of pitch climbs 8 um in 5 ms)."""
    mocap = MotionCapture()
    meas = measurement_model(design, design.states, mocap)
    assert meas.names == ["mocap_x", "mocap_y", "mocap_z"]
    reading = MocapReading(design, mocap)
    on_orbit = reading(np.zeros(len(design.states)), np.zeros(len(design.axes)))
    for values, v in [({"roll": math.radians(2), "pitch": math.radians(-2), "vx": 0.05,
                        "x": 1e-3}, np.zeros(6)),
                      ({"wy": 1.0, "z": -2e-3}, 0.3 * AXIS_SIZE),
                      ({"roll": math.radians(5), "pitch": math.radians(5)}, np.zeros(6)),
                      ({"vx": 0.1, "vy": -0.1, "vz": 0.1}, np.zeros(6))]:
        s = deviation(design, **values)
        np.testing.assert_allclose(meas.C @ s + meas.D @ v, reading(s, v) - on_orbit, rtol=0,
                                   atol=0.1 * mocap.noise, err_msg=str(values))


def test_mocap_reading_model_on_the_orbit_is_the_orbits_reading(design):
    """On the orbit the model's reading y0 is the reading the closed loop takes, within 2 % of
    the capture noise. Guards the zero of the reading: extrapolating back from the orbit's
    velocity at phase 0 (the peak of its fore-aft ripple, mean zero) put it 22 um off."""
    mocap = MotionCapture()
    meas = measurement_model(design, design.states, mocap)
    on_orbit = MocapReading(design, mocap)(np.zeros(len(design.states)),
                                           np.zeros(len(design.axes)))
    np.testing.assert_allclose(meas.y0, on_orbit, rtol=0, atol=0.02 * mocap.noise)


@pytest.fixture(scope="module")
def onboard_loop(blowfly, sensed):
    """The onboard LQR loop on the sensed design, without noise, flown on the nonlinear plant
    (CasADi's VM, no compile)."""
    sc = Scenario(controller="lqr", feedback="onboard", duration=0.4, noise_scale=0.0,
                  compiled=False)
    return ClosedLoop(blowfly, sc, design=sensed)


def test_onboard_loop_without_noise_is_deterministic_and_its_filter_converges(onboard_loop):
    """noise_scale 0: two flights from the same loop (and another seed) are the same run,
    bit for bit; the filter, fed by the nonlinear plant's sensors (the linear design's
    readings are exact to first order), converges: the roll and pitch estimation error falls
    from 5 deg to below 0.2 deg within 100 ms; the attitude recovers within 100 ms (measured
    60 ms) and the velocity too within 0.4 s (253 ms: the heave velocity, which none of these
    sensors reads, is the slow part of the estimate)."""
    a = onboard_loop.fly()
    onboard_loop.scenario.seed = 7
    try:
        b = onboard_loop.fly()
    finally:
        onboard_loop.scenario.seed = 0
    np.testing.assert_array_equal(a.log.x, b.log.x)
    np.testing.assert_array_equal(a.log.estimate, b.log.estimate)
    np.testing.assert_array_equal(a.log.readings, b.log.readings)
    lg, d = a.log, a.design
    att = [d.states.index("roll"), d.states.index("pitch")]
    err = np.abs(lg.estimate[:, att] - lg.truth[:, att]).max(axis=1)
    assert err[0] == pytest.approx(math.radians(5))
    k = int(round(0.1 / d.period))
    assert np.max(err[k:]) < math.radians(0.2)
    assert a.summary["attitude_recovery_time_s"] <= 0.1
    assert a.summary["recovered"] and not a.diverged


def test_onboard_noise_follows_the_seed(onboard_loop):
    """With noise, the same seed gives the same run and another seed another one."""
    loop = onboard_loop
    loop.scenario.noise_scale = 1.0
    try:
        runs = []
        for seed in (3, 3, 4):
            loop.scenario.seed = seed
            runs.append(loop.fly())
    finally:
        loop.scenario.noise_scale, loop.scenario.seed = 0.0, 0
    np.testing.assert_array_equal(runs[0].log.readings, runs[1].log.readings)
    np.testing.assert_array_equal(runs[0].log.x, runs[1].log.x)
    assert np.max(np.abs(runs[0].log.readings - runs[2].log.readings)) > 0
    assert np.max(np.abs(runs[0].log.x[-1] - runs[2].log.x[-1])) > 0


# --------------------------------------------------------------------------------------------
# MPC


@pytest.fixture(scope="module")
def mpc(design):
    return LinearMPC(design, position=True, input_weight=3.0)


LARGE_STARTS = [
    {"roll": math.radians(15), "pitch": math.radians(15), "x": 5e-3},
    {"wx": 3.0, "vy": 0.1},
    {"pitch": math.radians(20)},
    {"roll": math.radians(-20)},
    {"z": -5e-3},
]


def predicted(mpc, s):
    """The MPC problem's predicted commands (N, 6) and errors (N+1, n) of the LQR from s."""
    lqr = mpc.lqr
    e = s[mpc.idx]
    V, E = [], [e]
    for _ in range(mpc.N):
        V.append(-lqr.K @ E[-1])
        E.append(lqr.closed_loop_design @ E[-1])
    return np.array(V), np.array(E)


def limits_hold(mpc, s, V, margin):
    """Does the command sequence V from s keep the control ranges, the stroke reach and the
    torque (at the MPC's phases of its first torque_steps wingbeats) within margin?"""
    d = mpc.design
    lo, hi = control_bounds(d.insect)
    smax = d.insect.limits.stroke_max
    tq = d.torque
    keep = phase_rows(tq.n_phase, 16)
    v_prev = s[d.index([f"{a}_previous" for a in d.axes])]
    for j, v in enumerate(V):
        z = d.command(v)
        if np.any(z < lo) or np.any(z > hi) or np.any(stroke_extents(z) > smax):
            return False
        u = tq.u0 + tq.Tv @ v + tq.Tp @ (v_prev if j == 0 else V[j - 1])
        if j < 2 and np.max(np.abs(u[keep])) > margin * tq.limit:
            return False
    return True


def test_mpc_osqp_path_matches_cvxpy(design, mpc):
    """From several starts where limits are active, the OSQP path (canonical data taken once,
    bounds updated per solve) and cvxpy's own solve of the stated problem with Clarabel give
    the same first command, within 1 % of each axis's size (the OSQP tolerance: measured up
    to 0.2 %)."""
    for values in LARGE_STARTS:
        s = deviation(design, **values)
        mpc.reset()
        v = mpc.step(s)
        reference = mpc.solve_cvxpy(s, margin=mpc.stats[-1]["torque_margin"])
        np.testing.assert_allclose(v / AXIS_SIZE, reference / AXIS_SIZE, rtol=0,
                                   atol=1e-2, err_msg=str(values))
    mpc.reset()


def test_mpc_with_tight_tolerances_solves_the_same_problem_as_cvxpy(design):
    """With OSQP's tolerances at 1e-7 and polishing the two paths agree to 1e-6 of each axis
    size: the OSQP data is the cvxpy problem's, not an approximation of it."""
    tight = LinearMPC(design, position=True, input_weight=3.0, osqp_settings={
        "eps_abs": 1e-7, "eps_rel": 1e-7, "polishing": True, "max_iter": 100000})
    for values in LARGE_STARTS[:2] + [{"roll": math.radians(0.5)}]:
        s = deviation(design, **values)
        tight.reset()
        v = tight.step(s)
        reference = tight.solve_cvxpy(s, margin=tight.stats[-1]["torque_margin"])
        np.testing.assert_allclose(v / AXIS_SIZE, reference / AXIS_SIZE, rtol=0,
                                   atol=1e-6, err_msg=str(values))


def test_mpc_is_the_lqr_where_no_limit_is_active(design, mpc):
    """From small starts the LQR's own predicted commands keep every limit (checked here from
    the design's torque model and the control ranges; the torque peaks at 0.88 and 0.91 of
    the limit against the margin 0.95), so the MPC's first command is the LQR's."""
    for values in ({"roll": math.radians(0.5)},
                   {"roll": math.radians(1), "pitch": math.radians(-1), "x": 1e-3}):
        s = deviation(design, **values)
        V, _ = predicted(mpc, s)
        assert limits_hold(mpc, s, V, mpc.torque_margin)
        mpc.reset()
        v = mpc.step(s)
        np.testing.assert_allclose(v / AXIS_SIZE, mpc.lqr.step(s) / AXIS_SIZE, rtol=0,
                                   atol=1e-6)
        assert not mpc.stats[-1]["active"]
    mpc.reset()


def test_mpc_keeps_the_predicted_torque_inside_the_margin(design, mpc):
    """From 15 deg of roll and pitch and 5 mm: the LQR's first command would need more than
    the limit (the torque model predicts 1.9 x), so the limit is active; the MPC's first
    command keeps the predicted torque at its phases within margin x limit (to OSQP's
    tolerance) without slack, and differs from the LQR's."""
    s = deviation(design, **LARGE_STARTS[0])
    tq = design.torque
    keep = phase_rows(tq.n_phase, 16)
    v_lqr = mpc.lqr.step(s)
    assert np.max(np.abs(tq.u0 + tq.Tv @ v_lqr)) > 1.5 * tq.limit
    mpc.reset()
    v = mpc.step(s)
    u = tq.u0 + tq.Tv @ v  # the previous command is the orbit's
    assert np.max(np.abs(u[keep])) <= mpc.torque_margin * tq.limit * (1 + 1e-3)
    assert np.max(np.abs(u[keep])) >= mpc.torque_margin * tq.limit * (1 - 1e-2)  # active
    assert mpc.stats[-1]["slack_Nm"] < 1e-4 * tq.limit
    assert np.max(np.abs(v - v_lqr) / AXIS_SIZE) > 1.0
    mpc.reset()


def test_mpc_predicted_torque_stays_within_the_limit_at_every_modelled_phase(design, mpc):
    """From 15+15 deg + 5 mm the first command's predicted torque stays within the limit at
    every one of the torque model's 32 phases, not only at those the QP constrains. Guards
    a sparser constraint: at 16 phases the torque between them reached 1.014 x the limit."""
    s = deviation(design, **LARGE_STARTS[0])
    tq = design.torque
    mpc.reset()
    v = mpc.step(s)
    mpc.reset()
    assert np.max(np.abs(tq.u0 + tq.Tv @ v)) <= tq.limit


def generator_peak_torque(design, v, v_previous, n_phase: int = 256) -> float:
    """The wing-trajectory generator's peak commanded torque over a wingbeat for the command
    v after v_previous, from the plant's own torque Function at n_phase phases (not through
    the design's 32-phase torque model)."""
    plant = design.model
    u = plant.command(design.command(v), design.command(v_previous), 0.0)
    T = design.period
    return max(float(np.abs(plant.torque_function(u, plant.p0, j * T / n_phase).full()).max())
               for j in range(n_phase))


def test_mpc_exact_torque_check_keeps_a_large_start_inside_the_limit(design):
    """From 30 deg of roll and pitch the linear torque model (linearised at the orbit) is too
    optimistic for the second wingbeat, whose command follows a large first one: the plain
    QP's command needs more than the limit from the generator (10.5 of 10 uN m in a flight).
    With the exact check the re-solved command stays inside it at 256 phases, and the check
    lowered the torque rows' bound to get there."""
    start = deviation(design, roll=math.radians(30), pitch=math.radians(30))
    previous = design.index([f"{a}_previous" for a in design.axes])
    limit = design.torque.limit
    peaks = {}
    for name, target in (("plain", None), ("checked", 0.98)):
        mpc = LinearMPC(design, position=True, input_weight=3.0, torque_target=target)
        v1 = mpc.step(start)
        s = start.copy()
        s[previous] = v1  # the body still at the start: the first command barely acts on it
        v2 = mpc.step(s)
        peaks[name] = generator_peak_torque(design, v2, v1)
        stats = mpc.stats[-1]
    assert peaks["plain"] > limit
    assert peaks["checked"] <= limit
    assert stats["torque_rounds"] > 1 and stats["torque_margin"] < 0.95


def test_mpc_solves_starts_one_after_another_with_a_reset_between(design):
    """One controller, reset before each of five unrelated starts (as ClosedLoop.fly does):
    every solve succeeds. Guards OSQP state surviving reset(): with the rho adapted on
    earlier solves left in place the fifth raised MPCError after 20000 iterations."""
    controller = LinearMPC(design, position=True, input_weight=3.0)
    for values in [{"roll": math.radians(0.5)},
                   {"roll": math.radians(1), "pitch": math.radians(-1), "x": 1e-3},
                   *LARGE_STARTS[:2],
                   {"pitch": math.radians(-20), "z": -5e-3}]:
        controller.reset()
        controller.step(deviation(design, **values))
