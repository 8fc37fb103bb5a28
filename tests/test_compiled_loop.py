"""The compiled LQR loop (analysis.compiled_loop) against the Python loop it replaces
(analysis.closed_loop.ClosedLoop.fly): the same flight to round-off, wingbeat by wingbeat.

The two share the plant's step function, the design and the gains, but compute every wingbeat's
readings, filter and command separately (C against NumPy), so they can differ only by the
order of floating-point operations. Round-off (1e-16 relative) grows through a stable closed
loop by a few orders over a short run: 1e-13 - 1e-11 of each quantity's own scale were measured
on the runs below, so the tolerance 1e-9 of that scale leaves room, while any modelling
difference (a term missing, a wrong index, a command one wingbeat late) moves the trajectory
by 1e-6 and more. The starts excite every body state, so no compared column is pure round-off.
Runs of 15 wingbeats in chunks of 4 cross chunk boundaries and drop a surplus wingbeat.

A loop that does not recover (saturating, tumbling) amplifies any difference without bound:
there the two runs part after a while as two Python runs do whose start differs by 1e-12;
such runs are not compared beyond their first wingbeats.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from analysis.closed_loop import ClosedLoop, Scenario
from analysis.compiled_loop import CompiledLoop
from ocp.control_interface import Controller

RTOL = 1e-9
LOGGED = ("x", "estimate", "truth", "v", "z", "torque_commanded", "torque_applied", "power",
          "readings", "x_fine", "torque_fine", "applied_fine")
EXACT = ("t", "t_fine", "saturated", "clipped")
# wall-clock entries of the summary (the compiled loop does not time its controller apart)
TIMING = ("wall_s", "real_time_factor", "controller_median_s", "controller_p99_s")


@pytest.fixture(scope="module")
def truth_loop(blowfly):
    return ClosedLoop(blowfly, Scenario(controller="lqr", feedback="truth", duration=0.1))


@pytest.fixture(scope="module")
def onboard_loop(blowfly):
    return ClosedLoop(blowfly, Scenario(controller="lqr", feedback="onboard", duration=0.1))


def assert_same_array(name, compiled, python, atol=0.0):
    assert compiled.shape == python.shape, name
    if name in EXACT:
        np.testing.assert_array_equal(compiled, python, err_msg=name)
        return
    if not python.size:
        return
    a, b = compiled.reshape(len(compiled), -1), python.reshape(len(python), -1)
    scale = np.abs(b).max(axis=0)
    assert np.all(np.abs(a - b) <= RTOL * scale + atol), (
        f"{name}: largest difference {np.abs(a - b).max():.3g} (column scale "
        f"{scale[np.argmax(np.abs(a - b).max(axis=0))]:.3g})")


def assert_same_summary(compiled: dict, python: dict, path=""):
    assert compiled.keys() == python.keys(), path
    for k, b in python.items():
        a = compiled[k]
        if k in TIMING:
            continue
        if k == "final_velocity_deviation_m_s":
            # the components of one vector (e.g. the final velocity): to the vector's scale,
            # as the trajectories are compared to their columns' (a symmetric run's vy is 1e-13)
            scale = max(abs(x) for x in b.values())
            for c, x in b.items():
                assert a[c] == pytest.approx(x, rel=0.0, abs=RTOL * scale), f"{path}{k}.{c}"
        elif isinstance(b, dict):
            assert_same_summary(a, b, f"{path}{k}.")
        elif isinstance(b, float):
            assert a == pytest.approx(b, rel=RTOL, abs=0.0), f"{path}{k}"
        else:
            assert a == b, f"{path}{k}"


def assert_same_flight(loop, chunk=4, atol=0.0):
    python = loop.fly()
    compiled = CompiledLoop(loop, chunk=chunk).fly()
    for name in LOGGED + EXACT:
        assert_same_array(name, getattr(compiled.log, name), getattr(python.log, name), atol)
    for name in ("state_names", "estimate_names", "reading_names", "body"):
        assert getattr(compiled.log, name) == getattr(python.log, name), name
    # the same time, step and reason; the last good state it quotes agrees to round-off, as
    # the states compared above (a lateral state's round-off can differ in its 3rd digit)
    assert (compiled.diverged is None) == (python.diverged is None)
    if python.diverged is not None:
        assert (compiled.diverged.split("; last good state")[0]
                == python.diverged.split("; last good state")[0])
    assert_same_summary(compiled.summary, python.summary)
    return compiled, python


def test_truth_feedback_same_flight(truth_loop):
    compiled, python = assert_same_flight(truth_loop)
    assert python.summary["beats"] == 15
    # it really flew: the 5 + 5 deg start is recovered in attitude within the run
    assert compiled.summary["attitude_recovery_time_s"] is not None
    assert np.all(np.isnan(compiled.log.controller_time))


def test_clipped_commands_same_flight(blowfly, truth_loop):
    """A start the LQR meets with commands outside the kinematic ranges (input weight 3 from
    15 + 15 deg and 5 mm): the clipping and the re-projection onto the axes run in both."""
    sc = Scenario(controller="lqr", feedback="truth", duration=0.1, input_weight=3.0,
                  start={"roll": math.radians(15), "pitch": math.radians(15), "x": 5e-3})
    compiled, python = assert_same_flight(ClosedLoop(blowfly, sc, design=truth_loop.design))
    assert python.summary["clipped_commands"] >= 5


def test_onboard_feedback_same_flight(onboard_loop):
    """The filter on the four onboard sensors, with the seeded noise of the Python loop."""
    compiled, python = assert_same_flight(onboard_loop)
    assert python.log.readings.shape == (15, 7)
    assert python.summary["estimation_rms"]


def test_mocap_feedback_same_flight(blowfly, onboard_loop):
    """Motion capture: the position sample interpolated between the integrator's steps."""
    sc = Scenario(controller="lqr", feedback="mocap", duration=0.1)
    loop = ClosedLoop(blowfly, sc, design=onboard_loop.design)
    compiled, python = assert_same_flight(loop, chunk=5)
    assert python.log.reading_names[-3:] == ["mocap_x", "mocap_y", "mocap_z"]


def test_divergence_stops_at_the_same_wingbeat(blowfly, truth_loop):
    """A pitch-rate kick the loop cannot catch: the pitch reaches 90 deg in wingbeat 4, in the
    second chunk of 3; both runs stop there with the Simulator's message. The start must be
    symmetric (any roll makes the body tumble around the Euler singularity instead of through
    it), so the lateral states are zero but for round-off in both: atol says so, in SI units."""
    sc = Scenario(controller="lqr", feedback="truth", duration=0.1,
                  start={"pitch": math.radians(30), "wy": 50.0})
    compiled, python = assert_same_flight(ClosedLoop(blowfly, sc, design=truth_loop.design),
                                          chunk=3, atol=1e-12)
    assert python.diverged is not None and "pitch reached" in python.diverged
    assert python.summary["beats"] == 4


FIRST_WINGBEAT_DIVERGES = {"pitch": math.radians(70), "wy": 100.0}


def test_divergence_in_the_first_wingbeat(blowfly, truth_loop):
    sc = Scenario(controller="lqr", feedback="truth", duration=0.1, start=FIRST_WINGBEAT_DIVERGES)
    compiled = CompiledLoop(ClosedLoop(blowfly, sc, design=truth_loop.design)).fly()
    assert compiled.summary["beats"] == 0 and "pitch reached" in compiled.diverged
    assert compiled.log.x.shape == (1, truth_loop.plant.nx) and compiled.log.v.shape == (0, 6)


def test_python_loop_divergence_in_the_first_wingbeat(blowfly, truth_loop):
    sc = Scenario(controller="lqr", feedback="truth", duration=0.1, start=FIRST_WINGBEAT_DIVERGES)
    assert_same_flight(ClosedLoop(blowfly, sc, design=truth_loop.design), atol=1e-12)


def test_refuses_a_controller_that_is_not_an_lqr(truth_loop):
    other = copy.copy(truth_loop)
    other.controller = Controller()
    with pytest.raises(ValueError, match="takes an LQR"):
        CompiledLoop(other)
