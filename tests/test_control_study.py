"""Which design model's LQR stabilises the full flapping model (analysis.control_study,
docs/control.md), on the blowfly.

The linear prediction is the spectral radius of Phi_w - Gamma_w K on the exact one-wingbeat
map; it is checked against the full nonlinear model (the compiled-free Simulator through
analysis.closed_loop, truth feedback): a 5 + 5 deg recovery inside the torque limit, and the
growth or decay of a tiny start wingbeat by wingbeat, which must follow the linear map's
closed loop (the map is the Jacobian of the same integrator, so in the linear regime the two
agree to the size of the neglected second-order terms).

Measured with `python -m analysis.control_study` (docs/control.md), input weight 30 unless
stated: blowfly radius on the exact map 0.9870 (wingbeat design) and 0.9869 (averaged); at
input weight 3, 0.9834 (wingbeat) and 1.567 (averaged: a lateral wx/wz oscillation). Drosophila:
0.9750 (wingbeat) and 1.0047 (averaged; > 1 at every input weight from 1 to 300); hawkmoth
0.782 and 3.29.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.closed_loop import ClosedLoop, Scenario
from analysis.control_study import exact_closed_loop, fly_check
from ocp.design import design_model
from ocp.lqr import LQR, state_scales
from vifs_sym import Insect


@pytest.fixture(scope="module")
def designs(blowfly):
    return {kind: design_model(blowfly, (), kind=kind) for kind in ("wingbeat", "averaged")}


@pytest.fixture(scope="module")
def drosophila():
    insect = Insect.preset("drosophila")
    return insect, {kind: design_model(insect, (), kind=kind)
                    for kind in ("wingbeat", "averaged")}


def radius(A) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def test_wingbeat_lqr_stabilises_the_exact_map_and_the_full_model(blowfly, designs):
    exact = designs["wingbeat"]
    lqr = LQR(exact, position=True, input_weight=30.0)
    rho = radius(exact_closed_loop(exact, lqr))
    assert rho < 1  # measured 0.9870 (the slow yaw / position modes)
    # the full model from 5 deg roll + 5 deg pitch: measured recovered in 127 ms (attitude in
    # 40 ms), peak commanded torque 9.91 of 10 uN m
    sc = Scenario(controller="lqr", design="wingbeat", feedback="truth", duration=0.5,
                  start={"roll": math.radians(5), "pitch": math.radians(5)},
                  input_weight=30.0, compiled=False)
    s = ClosedLoop(blowfly, sc, design=exact).fly().summary
    assert s["recovered"] and not s["diverged"]
    assert s["peak_torque_commanded_Nm"] <= s["torque_limit_Nm"]


def _tiny_start_growth(blowfly, design, exact, input_weight, beats=25):
    """The full model's deviation from the orbit, wingbeat by wingbeat, from a 1e-6 deg roll,
    against the exact map's closed-loop prediction (norms in Bryson units)."""
    lqr = LQR(design, position=True, input_weight=input_weight)
    A = exact_closed_loop(exact, lqr)
    f = blowfly.kinematics.frequency
    sc = Scenario(controller="lqr", design=design.kind, feedback="truth",
                  duration=beats / f, start={"roll": math.radians(1e-6)},
                  input_weight=input_weight, compiled=False)
    truth = ClosedLoop(blowfly, sc, design=design).fly().log.truth[:, lqr.idx]
    scale = state_scales(exact, lqr.weights.states)
    predicted = [truth[0]]
    for _ in range(len(truth) - 1):
        predicted.append(A @ predicted[-1])
    sim = np.linalg.norm(truth / scale, axis=1)
    lin = np.linalg.norm(np.array(predicted) / scale, axis=1)
    return radius(A), sim, lin


@pytest.mark.parametrize("kind", ["wingbeat", "averaged"])
def test_closed_loop_multipliers_predict_the_full_model(blowfly, designs, kind):
    """At input weight 3 the averaged design's gain destabilises the exact map (radius 1.567
    measured, a lateral oscillation of roll and yaw rate) while the wingbeat design's
    stabilises it (0.9834); the full nonlinear model follows either prediction."""
    rho, sim, lin = _tiny_start_growth(blowfly, designs[kind], designs["wingbeat"], 3.0)
    # measured: agree to 5e-7 (wingbeat) and 3e-6 (averaged, after a growth of 1e6)
    assert np.allclose(sim, lin, rtol=1e-4)
    if kind == "wingbeat":
        assert rho < 1
        assert sim[-1] < sim[0]
    else:
        assert rho > 1.2
        assert sim[-1] > 100 * sim[0]


def test_fly_check_reports_saturation(blowfly, designs):
    """The study's flight summary: at input weight 3 the wingbeat design recovers from 5 + 5 deg
    but asks the thorax for more than its limit (measured 12.1 of 10 uN m), so the weight search
    must not count it as inside."""
    c = fly_check(blowfly, designs["wingbeat"], 3.0, duration=0.5, compiled=False)
    assert c.recovered
    assert not c.inside_limit and not c.good
    assert c.saturated_time_s > 0


def test_averaged_lqr_destabilises_drosophila_at_every_input_weight(drosophila):
    """The averaged design believes its LQR stable (radius < 1 on itself) and the exact map
    says it is not, at every input weight of the study's search; the wingbeat design's is.
    Measured radii on the exact map, averaged design: 1.452, 1.346, 1.148, 1.0047, 1.0047,
    1.0047 for weights 1 ... 300; wingbeat design 0.974 - 0.986."""
    insect, ds = drosophila
    exact = ds["wingbeat"]
    for w in (1.0, 3.0, 10.0, 30.0, 100.0, 300.0):
        averaged = LQR(ds["averaged"], position=True, input_weight=w)
        assert averaged.spectral_radius < 1
        assert radius(exact_closed_loop(exact, averaged)) > 1
        assert radius(exact_closed_loop(exact, LQR(exact, position=True, input_weight=w))) < 1


def test_averaged_lqr_loses_drosophila_inside_the_torque_limit(drosophila):
    """The full model confirms it without saturation: from 5 + 5 deg under the averaged
    design's LQR (weight 30) the attitude error grows to 14.2 deg in 2 s (measured) while the
    commanded torque stays at 96 % of the limit, so the failure is the gain's, not the
    actuator's; the wingbeat design's LQR recovers (measured: in 106 ms, 97 % of the limit)."""
    insect, ds = drosophila
    bad = fly_check(insect, ds["averaged"], 30.0, duration=2.0, compiled=False)
    assert not bad.recovered and bad.diverged is None
    assert bad.final_attitude_error_deg > 10
    assert bad.inside_limit
    good = fly_check(insect, ds["wingbeat"], 30.0, duration=0.5, compiled=False)
    assert good.good
