"""Fixed-step integration, the Simulator and C code generation (integrators.py).

Checked against: the interpreted CasADi Function (the compiled C must give the same numbers), the
convergence order of each Runge-Kutta method on the full model (error against a fine-step
reference as the step halves), the documented input shapes and error messages, the open-loop
instability of hover (the blowfly pitches over), and the Simulator's use of the on-disk compile
cache (the cache itself: test_cache.py). The wingbeat loop
of run() and step() is checked against CasADi's own accumulation of the wingbeat (a mapaccum over
the whole run, evaluated on DM), and the joint CSE of the step against the step and the outputs
evaluated separately.
"""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest

import vifs_sym as vs
from vifs_sym import cache, integrators
from vifs_sym.integrators import SimulationError, Simulator, explicit_rk_step

U_ACT = np.array([8e-6, 2e-6, 8e-6, 2e-6])  # a constant actuator input inside the 10 uN m limit


@pytest.fixture(scope="module")
def models(blowfly):
    return {"prescribed": vs.FlightModel(blowfly, drive="prescribed"),
            "actuator": vs.FlightModel(blowfly, drive="actuator")}


def _inputs(drive):
    return None if drive == "prescribed" else U_ACT


# ----------------------------------------------------------------------------------------------
# Compiled C against CasADi's virtual machine


@pytest.mark.parametrize("drive", ["prescribed", "actuator"])
def test_compiled_and_interpreted_runs_agree(models, drive):
    """The generated, gcc-compiled wingbeat gives the interpreted Function's states and outputs
    to round-off, for both drives."""
    m = models[drive]
    compiled = Simulator(m, steps_per_beat=40)
    if not compiled.compiled:
        pytest.skip("no working C compiler here")
    a = compiled.run(5, u=_inputs(drive))
    b = Simulator(m, steps_per_beat=40, compiled=False).run(5, u=_inputs(drive))
    np.testing.assert_array_equal(a.t, b.t)
    for got, ref in ((a.x, b.x), (a.y, b.y)):
        scale = np.abs(ref).max(axis=0)
        assert np.all(np.abs(got - ref) <= 1e-10 * scale)
    assert np.abs(b.x - b.x[0]).max() > 0  # something happened


# ----------------------------------------------------------------------------------------------
# Convergence order


@pytest.fixture(scope="module")
def smooth_models(blowfly):
    """The full model (all aerodynamic terms, body-velocity and body-rotation feedback, both
    drives) with smooth aerodynamics at the scale of the steps: the robofly coefficients (the
    deng2003 C_T has a kink in its second derivative at 45 deg) and smoothing_speed = 1 m/s (at
    1 cm/s the sgn/abs smoothing acts within ~2 us of each stroke reversal, 1/3000 of a beat,
    unresolved by any practical step, so the order shows only past S ~ 10^4)."""
    ins = (blowfly.replace("aero.coefficients", "dickinson1999")
           .replace("aero.smoothing_speed_m_s", 1.0))
    out = {}
    for drive in ("prescribed", "actuator"):
        m = vs.FlightModel(ins, drive=drive)
        ref = Simulator(m, steps_per_beat=2560, compiled=False).run(4, u=_inputs(drive))
        out[drive] = (m, ref)
    return out


def _errors(model, ref, method, steps):
    """Max over the states that move of |x(end) - x_ref(end)| / max_t |x_ref|."""
    scale = np.abs(ref.x).max(axis=0)
    keep = scale > 0
    errs = []
    for S in steps:
        x = Simulator(model, S, method=method, compiled=False).run(
            4, u=_inputs(model.drive)).x[-1]
        errs.append(np.max(np.abs(x - ref.x[-1])[keep] / scale[keep]))
    return np.array(errs)


@pytest.mark.parametrize("drive, method, order", [
    ("prescribed", "rk4", 4), ("actuator", "rk4", 4),
    ("prescribed", "midpoint", 2), ("actuator", "midpoint", 2),
    ("prescribed", "euler", 1),
])
def test_convergence_order(smooth_models, drive, method, order):
    """Over 4 wingbeats from rest, halving the step (40, 80, 160 per beat) divides the error by
    2^order: RK4 fourth order, midpoint second, Euler first. (Euler on the lightly damped
    thorax needs steps far below 1/160 beat to reach its asymptotic regime; not tested.)"""
    model, ref = smooth_models[drive]
    errs = _errors(model, ref, method, (40, 80, 160))
    observed = np.log2(errs[:-1] / errs[1:])
    # measured: rk4 4.03, 3.98 / 4.13, 4.07; midpoint 2.10, 2.05 / 2.02, 2.03; euler 1.00, 1.00
    assert np.all(np.abs(observed - order) < 0.3), observed
    assert errs[-1] < {4: 1e-7, 2: 1e-3, 1: 0.05}[order]


def test_rk4_on_the_nominal_model_converges_at_least_second_order(models):
    """On the nominal model (deng2003 coefficients, 1 cm/s smoothing) the kinks above cap the
    observed order at practical steps; the error still falls at least like h^2 from 40 to 160
    steps per beat and is below 1e-4 of each state's range at 80 (the default is 40)."""
    m = models["prescribed"]
    ref = Simulator(m, steps_per_beat=2560, compiled=False).run(4)
    errs = _errors(m, ref, "rk4", (40, 80, 160))
    # measured 3.3e-4, 8.9e-5, 7.1e-6: average order 2.8
    assert errs[0] / errs[-1] > 16
    assert errs[1] < 1e-4


# ----------------------------------------------------------------------------------------------
# Inputs, shapes and errors


def test_run_shapes_and_time_grid(models):
    """t has N+1 entries 1/(f S) apart from t0, x (N+1, nx) starts at x0, y (N, ny) holds the
    outputs at t[:-1]."""
    m = models["prescribed"]
    S, n, t0 = 8, 3, 0.25
    r = Simulator(m, S, compiled=False).run(n, t0=t0)
    N = n * S
    assert r.t.shape == (N + 1,) and r.x.shape == (N + 1, m.nx) and r.y.shape == (N, m.output.size)
    f = m.insect.kinematics.frequency
    np.testing.assert_allclose(np.diff(r.t), 1 / (f * S), rtol=1e-12)
    assert r.t[0] == t0 and r.t[-1] == pytest.approx(t0 + n / f, rel=1e-14)
    np.testing.assert_array_equal(r.x[0], m.x0)
    # y[k] is the model's output at (x[k], t[k])
    for k in (0, 5, N - 1):
        np.testing.assert_allclose(r.y[k], m.evaluate(x=r.x[k], t=r.t[k])["y"], rtol=1e-12,
                                   atol=1e-300)
    assert r.beat_means()["force_z"] > 0


def test_inputs_as_one_vector_per_wingbeat_and_per_step(models):
    """u may be one vector (held), one per wingbeat (n_beats, nu) or one per step (N, nu): the
    three forms of the same input give the same run, and a per-wingbeat input is held over its
    own wingbeat (two one-beat runs chained through x and t0 reproduce it)."""
    m = models["prescribed"]
    S, n = 8, 3
    sim = Simulator(m, S, compiled=False)
    u = m.u0
    a = sim.run(n, u=u)
    b = sim.run(n, u=np.tile(u, (n, 1)))
    c = sim.run(n, u=np.tile(u, (n * S, 1)))
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.x, c.x)
    # a larger stroke amplitude in the second beat only
    U = np.tile(u, (2, 1))
    U[1, m.input.index("amplitude_left")] *= 1.1
    U[1, m.input.index("amplitude_right")] *= 1.1
    whole = sim.run(2, u=U)
    first = sim.run(1, u=U[0])
    second = sim.run(1, x0=first.x[-1], u=U[1], t0=first.t[-1])
    np.testing.assert_allclose(whole.x[S:], second.x, rtol=1e-12, atol=1e-15)
    assert not np.allclose(whole.x[-1], a.x[2 * S])
    # per step, with the actuator drive: one torque per step
    ma = models["actuator"]
    sa = Simulator(ma, S, compiled=False)
    Ustep = np.zeros((2 * S, 4))
    Ustep[::2] = U_ACT  # on every other step
    per_step = sa.run(2, u=Ustep)
    assert per_step.y[0, ma.output.index("u_stroke_l")] == U_ACT[0]
    assert per_step.y[1, ma.output.index("u_stroke_l")] == 0.0


def test_bad_shapes_name_the_expected_shape(models):
    """Wrong sizes raise ValueError saying what was expected."""
    m = models["prescribed"]
    sim = Simulator(m, 8, compiled=False)
    with pytest.raises(ValueError, match=r"u has 5 entries; expected 20"):
        sim.run(3, u=np.zeros(5))
    for shape in ((2, 20), (20, 3), (23, 20), (3, 20, 1)):
        with pytest.raises(ValueError, match=re.escape(
                "expected (20,), (3, 20) per wingbeat or (24, 20) per step")):
            sim.run(3, u=np.zeros(shape))
    with pytest.raises(ValueError, match=r"x0 has 3 entries; expected 12"):
        sim.run(3, x0=np.zeros(3))
    with pytest.raises(ValueError, match=rf"p has 2 entries; expected {m.param.size}"):
        sim.run(3, p=np.zeros(2))
    with pytest.raises(ValueError, match=r"n_beats = 0; expected >= 1"):
        sim.run(0)
    with pytest.raises(ValueError, match=r"steps_per_beat = 0; expected >= 1"):
        Simulator(m, 0)
    with pytest.raises(ValueError, match=r"method = 'rk5'; expected one of"):
        Simulator(m, 8, method="rk5")
    ma = models["actuator"]
    with pytest.raises(ValueError, match=r"expected \(4,\), \(2, 4\) per wingbeat or \(16, 4\)"):
        Simulator(ma, 8, compiled=False).run(2, u=np.zeros((8, 4)))


# ----------------------------------------------------------------------------------------------
# The step Function, one wingbeat at a time, runs of any length


@pytest.mark.parametrize("drive", ["prescribed", "actuator"])
def test_joint_cse_of_step_and_outputs_changes_no_number(models, drive):
    """The Simulator's step Function (one CSE over x_next and y) gives bitwise the RK4 step and
    the model outputs evaluated as separate Functions, at random states and times, with fewer
    operations than the two together."""
    m = models[drive]
    sim = Simulator(m, 8, compiled=False)
    rk4 = explicit_rk_step(m.dynamics)
    rng = np.random.default_rng(1)
    h = 1 / (m.insect.kinematics.frequency * 40)
    u = m.u0 if drive == "prescribed" else U_ACT
    for _ in range(20):
        x = m.x0 + 0.2 * rng.standard_normal(m.nx)
        t = rng.uniform(0, 0.01)
        x_next, y = sim.step_function(x, u, m.p0, t, h)
        np.testing.assert_array_equal(np.array(x_next), np.array(rk4(x, u, m.p0, t, h)))
        np.testing.assert_array_equal(np.array(y), np.array(m.y_function(x, u, m.p0, t)))
    separate = rk4.n_instructions() + m.y_function.n_instructions()
    assert sim.step_function.n_instructions() < separate


def _accumulated(sim, n, x0, U, t0=0.0):
    """n wingbeats as one call of CasADi's mapaccum of the wingbeat on DM (the accumulation the
    Simulator used before it looped over wingbeats): (X (N+1, nx), Y (N, ny))."""
    m, S = sim.model, sim.steps_per_beat
    h = 1.0 / (m.p0[m.param.index("frequency")] * S)
    T0 = t0 + h * S * np.arange(n)
    _, X, Y = sim.beat.mapaccum(n)(x0, U.T, np.tile(m.p0[:, None], n), T0[None, :],
                                   np.full((1, n), h))
    return np.vstack([x0[None, :], np.array(X).T]), np.array(Y).T


def test_runs_of_lengths_never_seen_match_the_accumulated_wingbeat(models):
    """Runs of 1, 3, 7 and 12 wingbeats (across the divergence-check chunks), each length new to
    the Simulator, give bitwise the states and outputs of CasADi's mapaccum of the wingbeat over
    the same length, with per-step actuator inputs; a shorter run is bitwise the start of a
    longer one."""
    m = models["actuator"]
    S = 8
    sim = Simulator(m, S, compiled=False)
    rng = np.random.default_rng(2)
    U = U_ACT * rng.uniform(0.5, 1.0, (12 * S, 4))
    runs = {}
    for n in (1, 3, 7, 12):
        r = sim.run(n, u=U[:n * S])
        X, Y = _accumulated(sim, n, m.x0, U[:n * S])
        np.testing.assert_array_equal(r.x, X)
        np.testing.assert_array_equal(r.y, Y)
        runs[n] = r
    for n in (1, 3, 7):
        np.testing.assert_array_equal(runs[12].x[:n * S + 1], runs[n].x)
    assert np.abs(runs[12].x[-1] - m.x0).max() > 0


@pytest.mark.parametrize("compiled", [False, True])
def test_step_advances_one_wingbeat_as_run_does(models, compiled):
    """step() from each wingbeat's start state and start time t0 + (h S) k, with that
    wingbeat's input, gives bitwise run()'s states (return value and beat_states) and outputs
    (beat_outputs) of that wingbeat, compiled or interpreted."""
    m = models["prescribed"]
    S, n = 8, 3
    sim = Simulator(m, S, compiled=compiled)
    if compiled and not sim.compiled:
        pytest.skip("no working C compiler here")
    U = np.tile(m.u0, (n, 1))
    U[:, m.input.index("amplitude_left")] *= [1.0, 1.1, 0.95]
    t0 = 0.01
    whole = sim.run(n, u=U, t0=t0)
    h = 1.0 / (m.insect.kinematics.frequency * S)
    x = whole.x[0]
    for k in range(n):
        x_end = sim.step(x, u=U[k], t0=t0 + h * S * k)
        np.testing.assert_array_equal(x_end, whole.x[(k + 1) * S])
        np.testing.assert_array_equal(sim.beat_states, whole.x[k * S:(k + 1) * S + 1])
        np.testing.assert_array_equal(sim.beat_outputs, whole.y[k * S:(k + 1) * S])
        x = x_end
    # the returned state is the caller's; the views of the buffers are read-only
    x_end[:] = 0.0
    assert np.array_equal(sim.beat_states[-1], whole.x[-1])
    with pytest.raises(ValueError, match="read-only"):
        sim.beat_states[0, 0] = 1.0


def test_step_input_held_or_per_step(models):
    """With the actuator drive, step's u is one torque vector held over the wingbeat or one per
    step (S, nu): the held vector and S copies of it give bitwise the same wingbeat; a torque on
    every other step shows in the outputs step by step, and matches run() with the same
    per-step input. Wrong shapes name the expected ones."""
    m = models["actuator"]
    S = 8
    sim = Simulator(m, S, compiled=False)
    held = sim.step(m.x0, u=U_ACT)
    states = sim.beat_states.copy()
    per_step = sim.step(m.x0, u=np.tile(U_ACT, (S, 1)))
    np.testing.assert_array_equal(held, per_step)
    np.testing.assert_array_equal(sim.beat_states, states)
    U = np.zeros((S, 4))
    U[::2] = U_ACT
    x_end = sim.step(m.x0, u=U)
    i = m.output.index("u_stroke_l")
    np.testing.assert_array_equal(sim.beat_outputs[:, i], U[:, 0])
    r = sim.run(1, u=U)
    np.testing.assert_array_equal(x_end, r.x[-1])
    assert not np.array_equal(x_end, held)
    with pytest.raises(ValueError, match=re.escape("expected (4,) held or (8, 4) per step")):
        sim.step(m.x0, u=np.zeros((S + 1, 4)))
    with pytest.raises(ValueError, match=re.escape(f"x has shape (3,); expected ({m.nx},)")):
        sim.step(np.zeros(3), u=U_ACT)
    expected_p = f"p has shape (2,); expected ({m.param.size},)"
    with pytest.raises(ValueError, match=re.escape(expected_p)):
        sim.step(m.x0, u=U_ACT, p=np.zeros(2))


# ----------------------------------------------------------------------------------------------
# Divergence


def test_open_loop_hover_pitches_over_and_the_error_says_where(models):
    """Open-loop hover is unstable (the body pitches over within a few tenths of a second from
    rest): a 100-wingbeat run stops with SimulationError at the first step where the pitch
    reaches the ZYX singularity at 90 deg (within 1e-3 of cos = 0, or past it), giving its time,
    step and the last good state."""
    m = models["prescribed"]
    sim = Simulator(m, 40, compiled=False)
    with pytest.raises(SimulationError) as e:
        sim.run(100)
    msg = str(e.value)
    found = re.search(r"diverged at t = ([\d.]+) s \(step (\d+) of 4000\): pitch reached "
                      r"(-?[\d.]+) deg", msg)
    assert found, msg
    t_stop, step, pitch = float(found[1]), int(found[2]), float(found[3])
    assert 0.1 < t_stop < 0.5
    assert abs(pitch) > 89.9
    assert "last good state" in msg and "pitch=" in msg
    # the same run unchecked: the reported step is the first at or past 90 deg. (The pitch does
    # not stop at 90 deg: this symmetric motion, roll = yaw = 0, passes through the singularity
    # and later comes back towards it.)
    r = sim.run(100, check=False)
    first = int(np.argmax(np.cos(r.s("pitch")) < 1e-3))
    assert step == first, (step, first, np.degrees(r.s("pitch")[first]))
    assert r.t[step] == pytest.approx(t_stop, abs=1e-5)


def test_non_finite_state_is_reported(blowfly):
    """A huge unsaturated actuator input (1 N m, 10^5 x the limit) blows the state up within a
    few steps: SimulationError says when, and why (non-finite state, or the garbage pitch of the
    exploding state already past 90 deg), no later than the first non-finite step."""
    m = vs.FlightModel(blowfly, drive="actuator", saturate=False)
    sim = Simulator(m, 40, compiled=False)
    u = np.full(4, 1.0)
    with pytest.raises(SimulationError) as e:
        sim.run(5, u=u)
    found = re.search(r"diverged at t = ([\d.]+) s \(step (\d+) of 200\): "
                      r"(the state became non-finite|pitch reached)", str(e.value))
    assert found, str(e.value)
    r = sim.run(5, u=u, check=False)
    first_bad = int(np.argmax(~np.all(np.isfinite(r.x), axis=1)))
    assert 0 < first_bad < 10
    assert int(found[2]) <= first_bad
    # saturated (the default), the same input is clipped to the limit and the run is fine
    Simulator(vs.FlightModel(blowfly, drive="actuator"), 40, compiled=False).run(5, u=u)


def test_a_diverging_run_stops_at_the_first_check(blowfly, monkeypatch):
    """The exploding run above, asked for 1000 wingbeats, stops after the first divergence check
    instead of integrating garbage to the end: it evaluates CHECK_BEATS wingbeats, the error
    counts the steps of the whole run asked for, and its result holds the run up to the first
    bad step, bitwise the start of the unchecked run. step(check=True) raises the same way."""
    m = vs.FlightModel(blowfly, drive="actuator", saturate=False)
    sim = Simulator(m, 40, compiled=False)
    u = np.full(4, 1.0)
    evaluated = []
    bind = integrators.bind_buffer

    def counting_bind(*args):
        buf, evaluate = bind(*args)
        return buf, lambda: evaluated.append(1) or evaluate()

    monkeypatch.setattr(integrators, "bind_buffer", counting_bind)
    with pytest.raises(SimulationError, match=r"\(step (\d+) of 40000\)") as e:
        sim.run(1000, u=u)
    assert len(evaluated) == Simulator.CHECK_BEATS < 1000
    ref = sim.run(Simulator.CHECK_BEATS, u=u, check=False)
    reached = e.value.result
    k = reached.x.shape[0] - 1
    assert k == int(re.search(r"step (\d+)", str(e.value))[1])
    np.testing.assert_array_equal(reached.x, ref.x[:k + 1])
    np.testing.assert_array_equal(reached.t, ref.t[:k + 1])
    np.testing.assert_array_equal(reached.y, ref.y[:k])
    assert not np.isfinite(reached.x[-1]).all() or np.cos(reached.s("pitch")[-1]) < 1e-3
    assert np.isfinite(reached.x[:-1]).all()
    with pytest.raises(SimulationError, match=r"\(step (\d+) of 40\)") as e1:
        sim.step(m.x0, u=u, check=True)
    np.testing.assert_array_equal(e1.value.result.x, reached.x)


# ----------------------------------------------------------------------------------------------
# Compile cache


def test_compile_cache_writes_once_and_reuses(models, tmp_path, monkeypatch):
    """With VIFS_CACHE_DIR set, the first Simulator compiles one shared library there and
    records its digest (and leaves nothing else); a second identical Simulator loads the same
    file without rewriting it, and both give the interpreted results."""
    monkeypatch.setenv("VIFS_CACHE_DIR", str(tmp_path))
    m = models["prescribed"]
    first = Simulator(m, 8)
    if not first.compiled:
        pytest.skip("no working C compiler here")
    files = sorted(tmp_path.iterdir())
    assert [f.suffixes[-2:] for f in files] == [[".so"], [".so", ".sha256"]]
    stamp = files[0].stat().st_mtime_ns
    second = Simulator(m, 8)
    assert second.compiled
    assert sorted(tmp_path.iterdir()) == files and files[0].stat().st_mtime_ns == stamp
    ref = Simulator(m, 8, compiled=False).run(2)
    for sim in (first, second):
        np.testing.assert_allclose(sim.run(2).x, ref.x, rtol=1e-10, atol=1e-300)


def test_without_a_compiler_it_warns_once_and_interprets(models, tmp_path, monkeypatch):
    """With CC pointing to a missing compiler and an empty cache, the Simulator issues one
    RuntimeWarning, falls back to CasADi's virtual machine (same results) and writes nothing."""
    monkeypatch.setenv("VIFS_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setattr(cache, "_warned_no_compiler", False)
    m = models["prescribed"]
    with pytest.warns(RuntimeWarning, match="C compilation failed"):
        sim = Simulator(m, 8)
    assert not sim.compiled
    assert not list(tmp_path.glob("*.so"))
    ref = Simulator(m, 8, compiled=False).run(2)
    np.testing.assert_allclose(sim.run(2).x, ref.x, rtol=1e-10, atol=1e-300)
    # once per process: a second fallback is silent
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        assert not Simulator(models["actuator"], 8).compiled


def test_memory_available_under_an_address_space_limit():
    """With a finite RLIMIT_AS (ulimit -v) the available memory is capped by what is left of
    it: at most the limit, and more than nothing for a limit well above the process's size.
    In a subprocess, so the limit does not bind the test run."""
    import subprocess
    import sys

    code = ("import resource; from vifs_sym.integrators import memory_available; "
            "limit = 16 << 30; resource.setrlimit(resource.RLIMIT_AS, (limit, limit)); "
            "m = memory_available(); print(m); assert m is not None and 0 < m <= limit, m")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 0, run.stderr
