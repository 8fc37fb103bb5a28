"""Controllers by name (analysis.controllers): a controller added with one registry entry flies
from `vifs fly --controller`, the CLI offers exactly the registry's names, and the loop takes a
controller or an estimator object of one's own."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from analysis.cli import build_parser, main
from analysis.closed_loop import ClosedLoop, ManeuverSpec, Scenario, loop_design
from analysis.controllers import CONTROLLERS, ControllerSpec, compiles_end_to_end
from ocp.control_interface import Controller, Estimator
from ocp.kalman import KalmanFilter


class ZeroCommand(Controller):
    """Holds the hover orbit's command: v = 0 whatever the estimate. Counts its calls."""

    name = "zero"

    def __init__(self, design):
        self.n_axes = len(design.axes)
        self.steps = 0
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def step(self, estimate, reference=None):
        self.steps += 1
        return np.zeros(self.n_axes)


def _fly_choices() -> list[str]:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    fly = sub.choices["fly"]
    return list(next(a for a in fly._actions if a.dest == "controller").choices)


def test_the_cli_offers_the_registry_s_controllers():
    assert _fly_choices() == list(CONTROLLERS)


def test_a_registered_controller_flies_from_the_cli(monkeypatch, capsys, blowfly):
    built = []

    def build(design, scenario, plan):
        built.append(ZeroCommand(design))
        return built[-1]

    monkeypatch.setitem(CONTROLLERS, "zero", ControllerSpec(
        build=build, input_weight=1.0, label="ZERO", help="holds the hover command"))
    assert "zero" in _fly_choices()
    assert main(["fly", "--controller", "zero", "--feedback", "truth", "--duration", "0.1",
                 "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    beats = round(0.1 * blowfly.kinematics.frequency)
    assert len(built) == 1 and built[0].resets == 1
    assert built[0].steps == beats == rec["summary"]["beats"]  # once per wingbeat
    assert rec["scenario"]["controller"] == "zero" and not rec["summary"]["diverged"]
    # the loop flew the toy's commands, not a controller of its own (the start is tilted:
    # any feedback would command something)
    assert np.array_equal(rec["traces"]["v_rad"], np.zeros((beats, 6)))


def test_an_unknown_controller_is_refused_with_the_registry_s_names():
    with pytest.raises(ValueError, match=r"controller = 'pid'; expected one of \('lqr'"):
        Scenario(controller="pid").check()


def test_only_the_lqr_without_a_maneuver_compiles_end_to_end():
    assert compiles_end_to_end(Scenario(controller="lqr"))
    assert not compiles_end_to_end(Scenario(controller="lqr", maneuver=ManeuverSpec()))
    assert not any(compiles_end_to_end(Scenario(controller=c)) for c in ("mpc", "nmpc"))


class Recorded(Estimator):
    """The Kalman filter, handed in from outside, its updates counted."""

    def __init__(self, kf: KalmanFilter):
        self.kf, self.states, self.measurement = kf, kf.states, kf.measurement
        self.updates = 0

    def reset(self):
        self.kf.reset()

    def full(self):
        return self.kf.full()

    def update(self, y, v, predicted=None):
        self.updates += 1
        return self.kf.update(y, v, predicted)


def test_the_loop_takes_an_estimator_object(blowfly):
    sc = Scenario(controller="lqr", feedback="onboard", duration=0.1)
    design = loop_design(blowfly, sc)
    own = Recorded(KalmanFilter.build(design))
    r = ClosedLoop(blowfly, sc, design=design, estimator=own).fly()
    ref = ClosedLoop(blowfly, sc, design=design).fly()
    assert own.updates == r.summary["beats"] == round(0.1 * blowfly.kinematics.frequency)
    np.testing.assert_array_equal(r.log.x, ref.log.x)  # the same filter: the same flight
    np.testing.assert_array_equal(r.log.estimate, ref.log.estimate)
    with pytest.raises(ValueError, match="feedback 'truth' has no readings"):
        ClosedLoop(blowfly, Scenario(feedback="truth"), design=design, estimator=own)
