"""The nonlinear MPC (ocp.nmpc), the plan as a reference (ocp.tracking), and tracking in the
closed loop (analysis.closed_loop with Scenario.maneuver)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from analysis.closed_loop import ClosedLoop, ManeuverSpec, Scenario
from ocp.design import PREVIOUS, design_model
from ocp.lqr import LQR
from ocp.nmpc import NonlinearMPC, WingbeatPrediction
from ocp.tracking import Tracking, load_plan, plan_reference
from vifs_sym.integrators import Simulator

PLAN = Path(__file__).parent / "data" / "maneuver_climb_5mm_10.json"


@pytest.fixture(scope="module")
def design(blowfly):
    return design_model(blowfly)


@pytest.fixture(scope="module")
def nmpc(design):
    return NonlinearMPC(design, horizon=5)


def _start(design, roll_deg=0.0, pitch_deg=0.0):
    s = np.zeros(len(design.states))
    s[design.states.index("roll")] = math.radians(roll_deg)
    s[design.states.index("pitch")] = math.radians(pitch_deg)
    return s


def test_prediction_is_the_exact_map_and_its_jacobians_its_derivatives(design, nmpc):
    """The compiled, mapped prediction against the plant's own Simulator (an independent
    build of the same integrator) at perturbed nodes, and its chain-rule Jacobians against
    central differences of the map."""
    pr: WingbeatPrediction = nmpc.predictor
    rng = np.random.default_rng(1)
    N, nx = nmpc.N, pr.nx
    X = np.tile(nmpc.xi_orbit[:nx], (N, 1))
    X[:, 3:5] += rng.uniform(-0.2, 0.2, (N, 2))  # roll, pitch
    X[:, 9:12] += rng.uniform(-3, 3, (N, 3))  # body rates
    V, VP = rng.uniform(-0.03, 0.03, (N, 6)), rng.uniform(-0.03, 0.03, (N, 6))
    F = pr.values(X, V, VP)
    sim = Simulator(design.model, design.steps_per_beat)
    for j in range(N):
        u = design.model.command(design.command(V[j]), design.command(VP[j]), 0.0)
        end = sim.step(X[j], u)
        assert np.allclose(F[j], end, rtol=0, atol=1e-10 * (1 + np.abs(end).max()))
    Jx, Jv, Jp = pr.jacobians(X[:1], V[:1], VP[:1])
    h = 1e-6
    for col in (3, 4, 10, 12, 15):  # roll, pitch, wy, a stroke angle, a rotation rate
        e = np.zeros(nx)
        e[col] = h * max(1.0, abs(X[0, col]))
        fd = (pr.values(X + e, V, VP)[0] - pr.values(X - e, V, VP)[0]) / (2 * e[col])
        assert np.allclose(Jx[0][:, col], fd, rtol=1e-5, atol=1e-5 * np.abs(fd).max())
    for k in range(6):
        e = np.zeros(6)
        e[k] = h
        fd_v = (pr.values(X, V + e, VP)[0] - pr.values(X, V - e, VP)[0]) / (2 * h)
        fd_p = (pr.values(X, V, VP + e)[0] - pr.values(X, V, VP - e)[0]) / (2 * h)
        assert np.allclose(Jv[0][:, k], fd_v, rtol=1e-5, atol=1e-5 * np.abs(fd_v).max())
        assert np.allclose(Jp[0][:, k], fd_p, rtol=1e-5, atol=1e-5 * np.abs(fd_p).max())


def test_rti_converges_to_the_lqr_command_near_hover(design, nmpc):
    """At the orbit, with no constraint active, the QP of the exact linearisation is the LQR's
    problem over the horizon and the terminal cost is its cost-to-go: the first command is the
    LQR's (scipy's Riccati solution, an independent computation). From a small tilt the
    converged RTI differs from it by the nonlinearity only: quadratically in the tilt."""
    errors = []
    for tilt in (0.02, 0.2):
        nmpc.reset()
        s = _start(design, tilt, -tilt)
        v = nmpc.converge(s, iterations=6)
        assert nmpc.stats[-1]["slack_Nm"] < 1e-12
        lqr = -nmpc.lqr.K @ nmpc.lqr.error(s)
        errors.append(np.abs(v - lqr).max() / np.abs(lqr).max())
    assert errors[0] < 1e-2
    assert 5 < errors[1] / errors[0] < 20  # relative error ~ linear: absolute ~ quadratic
    nmpc.reset()


def test_torque_limit_held_in_flight_where_the_lqr_of_the_same_weights_breaks_it(blowfly,
                                                                                 design):
    sc = Scenario(controller="nmpc", feedback="truth", duration=0.04,
                  start={"roll": math.radians(10), "pitch": math.radians(10)})
    r = ClosedLoop(blowfly, sc, design=design).fly()
    lim = blowfly.actuator.torque_limit
    assert not r.diverged
    assert r.summary["peak_torque_commanded_Nm"] <= lim
    assert all(st["exact_torque_Nm"] <= lim for st in r.log.solver)
    lqr = ClosedLoop(blowfly, Scenario(controller="lqr", feedback="truth", duration=0.04,
                                       start=sc.start, input_weight=3.0),
                     design=design).fly()
    assert lqr.summary["peak_torque_commanded_Nm"] > lim


def test_plan_of_a_hover_is_zero_and_tracking_it_is_the_lqr(blowfly, design):
    """The reference of a plan that stays at the trim: no deviation beyond the orbit's own
    offset, no command; tracking it is the plain LQR."""
    trim = design.trim
    from ocp.maneuver import ManeuverProblem

    problem = ManeuverProblem(blowfly, trim.u, trim.x)
    n = 3
    plan = plan_reference(design, np.tile(trim.x, (n + 1, 1)),
                          np.tile(problem.z_hover, (n, 1)), trim.x, problem.z_hover,
                          averaged=problem.plant)
    assert np.abs(plan.v).max() < 1e-9 and np.abs(plan.s).max() < 1e-12
    assert plan.lost["max_rad"] == {}
    lqr = LQR(design, input_weight=30.0)
    s = _start(design, 1.0, 2.0)
    assert np.allclose(Tracking(lqr, plan).step(s), lqr.step(s))
    past = plan.state(n + 5)  # hover at the end state past the plan
    assert np.abs(past).max() < 1e-12 and np.abs(plan.command(n + 5)).max() == 0


def test_plan_reference_carries_the_planned_motion_and_names_what_the_axes_lose(blowfly,
                                                                                 design):
    rec = load_plan(PLAN)
    trim = design.trim
    from ocp.maneuver import ManeuverProblem

    problem = ManeuverProblem(blowfly, trim.u, trim.x)
    for projection in ("parameters", "acceleration"):
        plan = plan_reference(design, rec["x"], rec["z"], trim.x, problem.z_hover,
                              averaged=problem.plant, projection=projection)
        z = design.states.index("z")
        assert plan.s[-1, z] == pytest.approx(5e-3, abs=1e-9)  # the climb, at the end
        prev = design.index(PREVIOUS)
        assert np.allclose(plan.s[1:, prev], plan.v)
        lost = plan.lost["acceleration_max"]
        if projection == "parameters":
            # the axes have no collective angle of attack or rotation timing: only those are
            # lost, and with them ~2 m/s2 and ~6 rad/s2 of what the plan asked of the body
            assert set(plan.lost["max_rad"]) == {"aoa_mid_left", "aoa_mid_right",
                                                 "rotation_phase_left", "rotation_phase_right"}
            assert lost["linear_m_s2"] > 1.0 and lost["angular_rad_s2"] > 1.0
        else:  # the accelerations are kept (to ~1e-4 g), by other parameters (more amplitude)
            assert lost["linear_m_s2"] < 1e-2 and lost["angular_rad_s2"] < 1e-2
            assert plan.lost["max_rad"]["amplitude_left"] > 0.1


def test_nmpc_tracks_a_planned_climb_inside_the_torque_limit(blowfly, design):
    # the averaged plan projected onto the axes (the exact plan: tests/test_exact_plan.py)
    sc = Scenario(controller="nmpc", feedback="truth", duration=0.1, start={},
                  maneuver=ManeuverSpec(plan_file=str(PLAN), plan_model="averaged"))
    r = ClosedLoop(blowfly, sc, design=design).fly()
    s = r.summary
    assert not r.diverged
    assert s["peak_torque_commanded_Nm"] <= blowfly.actuator.torque_limit
    tr = s["tracking"]
    assert tr["plan_beats"] == 10
    # it climbs, held back by the torque limit: this plan leans on the collective angle of
    # attack the axes do not have (2 of the 5 mm in 15 wingbeats, measured)
    assert tr["flown_change"]["dz_m"] > 1.5e-3
    assert tr["attitude_max_deg"] < 2.0
    assert tr["position_max_m"] < 5e-3
    assert s["controller_median_s"] > 0 and s["plan"]["projection_lost"]["max_rad"]
    from analysis.flight_report import format_flight

    text = format_flight(r)
    assert "tracking of a planned climb" in text and "projected onto the 6 control axes" in text


def test_bad_options_are_refused_by_name(blowfly, design):
    with pytest.raises(ValueError, match="prediction"):
        NonlinearMPC(design, prediction="quadratic")
    with pytest.raises(ValueError, match="jacobian_nodes"):
        NonlinearMPC(design, horizon=3, jacobian_nodes=4)
    with pytest.raises(ValueError, match="linear MPC"):
        Scenario(controller="mpc", maneuver=ManeuverSpec()).check()
    with pytest.raises(ValueError, match="maneuver kind"):
        Scenario(controller="nmpc", maneuver=ManeuverSpec(kind="loop")).check()
    with pytest.raises(ValueError, match="cannot be read as JSON"):
        load_plan(Path(__file__))


def test_vifs_fly_refuses_bad_maneuver_options_in_one_line(capsys):
    from analysis.cli import main

    for argv, words in (
            (["fly", "--controller", "mpc", "--maneuver", "climb"], "linear MPC"),
            (["fly", "--controller", "nmpc", "--maneuver-beats", "10"], "need --maneuver"),
            (["fly", "--controller", "nmpc", "--plan", "/nonexistent/plan.json"],
             "is not a file"),
            (["fly", "--controller", "nmpc", "--design", "averaged"], "nmpc_prediction")):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0], err
