"""The maneuver plan solved on the exact one-wingbeat map (ocp.exact_plan): flown open loop it
reaches its end, inside the torque limit; and the options that choose it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from analysis.closed_loop import ManeuverSpec, planned_maneuver
from ocp.design import design_model
from ocp.exact_plan import ExactPlan
from vifs_sym.body import BODY
from vifs_sym.generator import TORQUE_COMMAND
from vifs_sym.integrators import Simulator

PLAN = Path(__file__).parent / "data" / "maneuver_climb_5mm_30.json"


@pytest.fixture(scope="module")
def design(blowfly):
    return design_model(blowfly)


@pytest.fixture(scope="module")
def plan(blowfly, design):
    return planned_maneuver(blowfly, ManeuverSpec(plan_file=str(PLAN), plan_model="exact"),
                            design)


def test_exact_plan_flown_open_loop_reaches_the_planned_end_inside_the_torque_limit(design,
                                                                                  plan):
    """The plan's commands, flown wingbeat after wingbeat from the orbit on the plant's own
    Simulator (not the optimiser's mapped map), end where the planner's maneuver ends (5 mm
    up, at the orbit's phase-0 state: hover), and every command keeps the generator's torque
    inside the limit at every integration step (and inside the rows' 0.95 of it at the torque
    model's phases)."""
    assert isinstance(plan, ExactPlan) and plan.model == "exact"
    assert plan.stats.converged and plan.stats.slack_max == 0.0
    assert plan.n_plan == 30 and plan.n_beats == 33
    m, T = design.model, design.period
    sim = Simulator(m, design.steps_per_beat)
    cols = [m.output.index(c) for c in TORQUE_COMMAND]
    x, z_prev, peak = design.x_orbit.copy(), design.z_orbit.copy(), 0.0
    body = m.state.indices(BODY.names)
    xs = [x[body]]
    tq = design.torque
    for k, v in enumerate(plan.v):
        z, clipped = design.feasible_command(v)
        assert not clipped
        x = sim.step(x, m.command(z, z_prev, k * T), t0=k * T, check=True)
        peak = max(peak, float(np.abs(sim.beat_outputs[:, cols]).max()))
        vp = plan.v[k - 1] if k else np.zeros(6)
        assert np.abs(tq.exact(v, vp).full()).max() <= 0.95 * tq.limit * (1 + 1e-9)
        z_prev = z
        xs.append(x[body])
    assert peak <= tq.limit
    orbit = design.x_orbit[body]
    for k in (30, 33):  # the planned end, and after the hover wingbeats
        e = xs[k] - orbit
        assert abs(BODY.get(e, "z") - 5e-3) < 1e-9
        assert np.abs(BODY.get(e, ["x", "y"])).max() < 1e-9
        assert np.abs(BODY.get(e, "attitude")).max() < 1e-9
        assert np.abs(BODY.get(e, "velocity")).max() < 1e-9
        assert np.abs(BODY.get(e, "angular_velocity")).max() < 1e-8
    # the plan's own check says the same
    c = plan.check["simulator"]
    assert c["end"]["position_m"] < 1e-9 and c["peak_torque_Nm"] == pytest.approx(peak)
    assert plan.check["map"]["end"]["position_m"] < 1e-9


def test_plan_model_refused_in_one_line(capsys):
    from analysis.cli import main

    with pytest.raises(ValueError, match="plan_model = 'bogus'"):
        ManeuverSpec(plan_model="bogus").check()
    assert main(["fly", "--controller", "nmpc", "--maneuver", "climb",
                 "--plan-model", "bogus"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--plan-model" in err[0] and "bogus" in err[0], err


def test_lqr_flies_the_exact_plan_and_the_report_says_what_it_tracked(blowfly, design, plan):
    """With the true state the exact plan's feedforward is the flight: the LQR adds nothing."""
    from analysis.closed_loop import ClosedLoop, Scenario
    from analysis.flight_report import format_flight

    sc = Scenario(controller="lqr", feedback="truth", duration=0.1, start={},
                  maneuver=ManeuverSpec(plan_file=str(PLAN)))
    r = ClosedLoop(blowfly, sc, design=design, plan=plan).fly()
    tr = r.summary["tracking"]
    assert tr["position_max_m"] < 1e-8 and tr["attitude_max_deg"] < 1e-6
    assert r.summary["plan"]["model"] == "exact"
    text = format_flight(r)
    assert "solved on the exact one-wingbeat map" in text and "WARNING" not in text


def test_exact_plan_problem_refuses_bad_settings_by_name(design):
    from ocp.exact_plan import ExactPlanProblem

    with pytest.raises(ValueError, match="torque_margin = 1.5"):
        ExactPlanProblem(design, torque_margin=1.5)
    with pytest.raises(ValueError, match="slack_weights"):
        ExactPlanProblem(design, slack_weights=(0.0,))


def test_report_warns_only_where_the_plan_leaves_the_limit():
    """An exact plan over its rows' margin but inside the limit gets a note; one that needs
    more than the limit (by its slack or by the Simulator's peak) a warning."""
    from analysis.flight_report import _tracking_lines

    def lines(slack, peak):
        s = {"tracking": {"planned_change": {"dx_m": 0.01}, "flown_change": {"dx_m": 0.01},
                          "position_rms_m": 0.0, "position_max_m": 0.0,
                          "attitude_rms_deg": 0.0, "attitude_max_deg": 0.0},
             "plan": {"kind": "saccade", "n_beats": 103, "n_plan": 100, "model": "exact",
                      "projection_lost": {}, "torque_margin": 0.95,
                      "solve": {"converged": False, "stationary": False, "slack_max": slack},
                      "check": {"solve_s": 1.0, "simulator": {
                          "end": {"position_m": 0.0}, "peak_torque_Nm": peak,
                          "torque_limit_Nm": 1e-5}}}}
        return "\n".join(_tracking_lines(s))

    assert "WARNING" not in lines(0.03, 9.8e-6) and "note: this plan needs up to 98 %" in \
        lines(0.03, 9.8e-6)
    assert "WARNING: this plan needs up to 103 %" in lines(0.08, 9.9e-6)
    assert "WARNING" in lines(0.03, 1.01e-5)  # inside by its rows, over on the Simulator
    assert "needs up to" not in lines(0.0, 9.0e-6)
