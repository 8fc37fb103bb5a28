"""Closed-loop flight (analysis.closed_loop) and `vifs fly`, against independent references:

- the truth-feedback LQR recovers 5+5 deg inside the torque limit (read from the per-step
  log, not the summary);
- the loop flies what it logs: the logged commands replayed through a separate Simulator give
  the logged states;
- the design model predicts the nonlinear closed loop: from a small start the flight follows
  (Phi - Gamma K)^k s0, with an error that shrinks with the start as a linearisation's must;
- the orbit is an equilibrium of the loop: from it nothing moves until a gust arrives;
- the motion-capture interpolation is exact for a linear motion;
- `vifs fly --json --out`: one JSON document with the summary, the files the help lists; bad
  option values exit 2 with one line naming the option, before any design work.

The design without sensors is built once for the module (~5-10 s); `vifs fly` builds its own.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from analysis import closed_loop
from analysis.cli import build_parser, main
from analysis.closed_loop import ClosedLoop, Scenario
from ocp.design import design_model
from ocp.kalman import position_before_end
from ocp.lqr import state_scales
from vifs_sym.environment import DiscreteGust
from vifs_sym.integrators import Simulator

BODY_STATES = ["x", "y", "z", "roll", "pitch", "yaw", "vx", "vy", "vz", "wx", "wy", "wz"]


@pytest.fixture(scope="module")
def design(blowfly):
    return design_model(blowfly)


@pytest.fixture(scope="module")
def truth_lqr(blowfly, design):
    """The truth-feedback LQR loop (input weight 30), from 5 deg of roll and pitch, 0.3 s."""
    loop = ClosedLoop(blowfly, Scenario(controller="lqr", feedback="truth", duration=0.3),
                      design=design)
    return loop, loop.fly()


def test_truth_lqr_recovers_five_plus_five_degrees_inside_the_torque_limit(blowfly,
                                                                          truth_lqr):
    """From the per-wingbeat and per-step logs: roll and pitch within 2 deg of the orbit from
    100 ms on (measured 40 ms) and within 1.5 deg at the end; the body velocity within 2 cm/s
    at the end; every commanded torque sample below the limit (measured 9.91 of 10 uN m),
    so the thorax applies exactly what the generator commands."""
    loop, r = truth_lqr
    lg, d = r.log, loop.design
    assert not r.diverged and len(lg.v) == 45
    st = d.model.state
    dev = lg.x - d.x_orbit
    attitude = np.abs(st.get(dev, ["roll", "pitch"])).max(axis=1)
    assert attitude[0] == pytest.approx(math.radians(5))
    k = int(round(0.1 / d.period))
    assert np.max(attitude[k:]) < math.radians(2)
    assert attitude[-1] < math.radians(1.5)
    assert np.linalg.norm(st.get(dev[-1], "velocity")) < 0.02
    limit = blowfly.actuator.torque_limit
    assert np.max(np.abs(lg.torque_fine)) < limit
    np.testing.assert_array_equal(lg.applied_fine, lg.torque_fine)
    assert lg.torque_fine.shape == (45 * d.steps_per_beat, 4)
    assert r.summary["recovered"] and r.summary["saturated_time_s"] == 0.0
    assert r.summary["peak_torque_commanded_Nm"] == pytest.approx(np.max(np.abs(lg.torque_fine)))


def test_the_loop_flies_the_commands_it_logs(truth_lqr):
    """The logged commands z_k, each after z_{k-1} (the orbit's before the first) and started
    at k T, replayed through a separate Simulator (CasADi's VM instead of the compiled
    wingbeat) from the logged start, give the logged wingbeat-boundary states to round-off.
    Guards the command, previous command and beat-start wiring of the loop."""
    loop, r = truth_lqr
    d, lg = loop.design, r.log
    sim = Simulator(loop.plant, d.steps_per_beat, compiled=False)
    x, z_prev = lg.x[0], d.z_orbit
    for k, z in enumerate(lg.z):
        x = sim.step(x, loop.plant.command(z, z_prev, k * d.period), t0=k * d.period)
        z_prev = z
        np.testing.assert_allclose(x, lg.x[k + 1], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(lg.z, [d.command(v) for v in lg.v], rtol=0, atol=1e-15)


def linear_prediction_error(loop, design, degrees):
    """Fly the LQR loop from `degrees` of roll and pitch; the largest gap between the flown
    body deviations and the design model's closed loop (Phi - Gamma K)^k s0, and the largest
    predicted deviation, each in units of the states' typical sizes."""
    loop.scenario.start = {"roll": math.radians(degrees), "pitch": math.radians(degrees)}
    lg = loop.fly().log
    K = np.zeros((len(design.axes), len(design.states)))
    K[:, loop.controller.idx] = loop.controller.K
    A = design.Phi - design.Gamma @ K
    body = design.index(BODY_STATES)
    scale = state_scales(design, design.states)[body]
    s, gap, size = lg.truth[0].copy(), 0.0, 0.0
    for truth in lg.truth:
        gap = max(gap, np.max(np.abs(truth[body] - s[body]) / scale))
        size = max(size, np.max(np.abs(s[body]) / scale))
        s = A @ s
    return gap, size


def test_small_starts_follow_the_design_models_closed_loop(blowfly, design):
    """The nonlinear closed loop from 0.5 deg of roll and pitch stays within 1.5 % of the
    largest deviation from the linear prediction of the design model (measured 0.5 %); from
    2 deg the relative gap is about 4 times as large (the second-order terms of a correct
    linearisation: a wrong Phi or Gamma would leave a gap that does not shrink)."""
    loop = ClosedLoop(blowfly, Scenario(controller="lqr", feedback="truth", duration=0.2),
                      design=design)
    gap_small, size_small = linear_prediction_error(loop, design, 0.5)
    gap_large, size_large = linear_prediction_error(loop, design, 2.0)
    small, large = gap_small / size_small, gap_large / size_large
    assert small < 0.015
    assert 2.5 < large / small < 6.0


def test_the_orbit_is_an_equilibrium_of_the_loop_until_a_gust(blowfly, design):
    """Started on the orbit with a 0.3 m/s sideways gust from 0.1 s for 50 ms: up to the
    gust's start every body state stays on the orbit to round-off (the controller commands
    nothing where nothing deviates); the gust then moves the body, and the loop recovers by
    0.4 s inside the torque limit."""
    loop = ClosedLoop(blowfly, Scenario(controller="lqr", feedback="truth", duration=0.4,
                                        start={}, gust=DiscreteGust()), design=design)
    r = loop.fly()
    d, lg = loop.design, r.log
    body = d.index(BODY_STATES)
    dev = np.abs(lg.truth[:, body]).max(axis=1)
    k = int(round(0.1 / d.period))
    assert np.max(dev[:k + 1]) < 1e-10
    assert np.max(np.abs(lg.v[:k])) < 1e-10
    assert np.max(dev[k + 1:]) > 0.1
    assert r.summary["recovered"]
    assert r.summary["peak_torque_commanded_Nm"] < blowfly.actuator.torque_limit


@pytest.mark.parametrize("latency_steps", [0.0, 3.0, 12.4, 39.5])
def test_mocap_interpolation_is_exact_for_a_linear_motion(latency_steps):
    """A body moving at constant velocity: the interpolated position `latency` before the end
    of the wingbeat is a + b (T - latency), also at a step boundary and at zero latency."""
    T, S = 1 / 150, 40
    a, b = np.array([1e-3, -2e-3, 0.1]), np.array([0.3, -0.2, 0.05])
    t = np.linspace(0, T, S + 1)
    P = a + np.outer(t, b)
    latency = latency_steps * T / S
    np.testing.assert_allclose(position_before_end(P, T, latency), a + b * (T - latency),
                               rtol=1e-13, atol=1e-17)


# --------------------------------------------------------------------------------------------
# vifs fly


def _out_files_in_help() -> list[str]:
    """The files the description of `vifs fly` says --out DIR writes."""
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    text = " ".join(sub.choices["fly"].description.split())
    listed = re.search(r"--out DIR writes (.*?)\. ", text).group(1)
    return re.findall(r"[\w-]+\.\w+", listed)


def test_fly_json_and_out(capsys, tmp_path):
    """`vifs fly --feedback truth --duration 0.2 --json --out DIR`: stdout is one JSON
    document with the scenario and the summary (30 wingbeats; the traces agree with it), and
    DIR holds the files the help lists (estimates.png only with an estimator, which truth
    feedback does not have)."""
    code = main(["fly", "--feedback", "truth", "--duration", "0.2", "--json",
                 "--out", str(tmp_path)])
    out, err = capsys.readouterr()
    assert code == 0, err
    record = json.loads(out)
    s = record["summary"]
    assert record["scenario"]["feedback"] == "truth" and record["scenario"]["duration_s"] == 0.2
    assert s["beats"] == 30 and s["simulated_s"] == pytest.approx(0.2)
    assert s["torque_limit_Nm"] == pytest.approx(10e-6)
    tr = record["traces"]
    assert len(tr["t_s"]) == 31 and len(tr["v_rad"]) == 30
    assert max(tr["torque_commanded_peak_Nm"]) == pytest.approx(s["peak_torque_commanded_Nm"])
    listed = _out_files_in_help()
    assert "flight.json" in listed and "flight.npz" in listed
    expected = sorted(f for f in listed if f != "estimates.png")
    assert sorted(p.name for p in tmp_path.iterdir()) == expected
    assert json.loads((tmp_path / "flight.json").read_text())["summary"] == s
    with np.load(tmp_path / "flight.npz") as data:
        assert data["x"].shape[0] == 31 and data["v"].shape == (30, 6)
        np.testing.assert_allclose(data["x"][:, :12], tr["x_si"])


@pytest.fixture
def no_design(monkeypatch):
    """Any design work fails loudly: bad input must be refused before it starts."""
    def refuse(*args, **kwargs):
        raise AssertionError("the design started")
    monkeypatch.setattr(closed_loop, "design_model", refuse)


@pytest.mark.parametrize("option, value", [
    ("--start", "roll=abc"), ("--start", "spin=3"), ("--start", "roll"),
    ("--start", "roll=inf"),
    ("--gust", "speed=fast"), ("--gust", "direction=w"), ("--gust", "duration=0"),
    ("--gust", "height=3"),
    ("--mismatch", "0.7"), ("--mismatch", "mass=abc"), ("--mismatch", "weight=0.1"),
    ("--mismatch", "mass=-0.5"),
    ("--duration", "0"), ("--duration", "-1"), ("--duration", "nan"), ("--duration", "abc"),
    ("--duration", "inf"),
])
def test_fly_bad_values_exit_2_naming_the_option(capsys, no_design, option, value):
    code = main(["fly", "--feedback", "truth", option, value, "--json"])
    out, err = capsys.readouterr()
    assert code == 2, err
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("vifs: error: "), err
    assert option in lines[0]


def test_fly_refuses_an_unrealisable_mismatch_before_the_design(capsys, no_design):
    """--mismatch resonance=0.1 makes a vehicle the preset check refuses (Q = 3 caps the
    stroke reach): exit 2 naming --mismatch before any design work. Guards the refusal
    coming after the 12-30 s design, with a line that did not name the option."""
    code = main(["fly", "--feedback", "truth", "--mismatch", "resonance=0.1", "--json"])
    out, err = capsys.readouterr()
    assert code == 2 and out == "", err
    assert "--mismatch" in err and "the design started" not in err
