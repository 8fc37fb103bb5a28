"""Maneuvers of the averaged model from hover to hover (ocp.maneuver, ocp.maneuver_search),
verified (ocp.maneuver_verify) and played on the full model (ocp.maneuver_playback).

Independent checks: the end state against the requested target; every wingbeat's actuator input
recomputed over 512 phases by the prescribed model's inverse dynamics (vifs_sym.averaging
.phase_samples), not by the optimiser's samples; the stroke range from the kinematic parameters;
the per-wingbeat inputs re-simulated on the averaged model with three times the quadrature order
by the compiled RK4 integrator; the full flapping model replaying the periodic hover orbit
exactly when the maneuver is "stay"; the averaged and full models agreeing on a climb, where
averaging is accurate (longitudinal dynamics, docs/stability.md). Solve times and iterations are
printed (pytest -s), never asserted.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import vifs_sym as vs
from ocp.maneuver import TORQUE_OUTPUTS, Maneuver, ManeuverError, ManeuverProblem
from ocp.maneuver_playback import playback
from ocp.maneuver_search import minimum_time
from ocp.maneuver_verify import verify
from vifs_sym.body import BODY
from vifs_sym.kinematics import kinematics_layout

KIN = kinematics_layout()


@pytest.fixture(scope="module")
def problem(blowfly, trim):
    return ManeuverProblem(blowfly, trim.u, trim.x)


@pytest.fixture(scope="module")
def hop(problem, blowfly):
    """Three wing lengths (33 mm) sideways in 40 wingbeats, minimum effort, verified."""
    res = problem.solve(Maneuver.standard("hop", blowfly), 40)
    verify(problem, res)
    return res


@pytest.fixture(scope="module")
def climb(problem, blowfly):
    """One wing length (11 mm) up in minimum time."""
    return minimum_time(problem, Maneuver.standard("climb", blowfly, blowfly.wing.length),
                        n_guess=10)


def _report(name, res):
    print(f"\n{name}: {res.n_beats} wingbeats, {len(res.solves)} NLPs, {res.iterations} "
          f"iterations, {res.solve_time:.2f} s")


def _independent_peak_torque(model, res, k, limit, n=512):
    """max |u_*| / limit over n phases of wingbeat k, by the prescribed model's inverse
    dynamics at the body state the trajectory has at each phase."""
    t = (k + np.arange(n) / n) / res.frequency
    X = res.state_at(t)
    y = model.function.map(n).call({"x": X.T, "u": np.tile(res.u[k][:, None], (1, n)),
                                    "p": np.tile(model.p0[:, None], (1, n)),
                                    "t": t[None, :]})["y"].full()
    return float(np.max(np.abs(model.output.get(y.T, TORQUE_OUTPUTS)))) / limit


def _check_inside_limits(problem, res, ins):
    model = vs.FlightModel(ins, drive="prescribed")
    lo, hi = model.input_bounds()
    assert np.all(res.u >= lo - 1e-6) and np.all(res.u <= hi + 1e-6)
    a = KIN.get(res.u, ["amplitude_left", "amplitude_right"])
    o = KIN.get(res.u, ["offset_left", "offset_right"])
    assert np.max(a / 2 + np.abs(o)) <= ins.limits.stroke_max + 1e-9
    peaks = [_independent_peak_torque(model, res, k, ins.actuator.torque_limit)
             for k in range(res.n_beats)]
    print(f"peak input / limit over the wingbeats: {max(peaks):.4f}")
    assert max(peaks) <= 1.0


def test_hop_reaches_the_target_inside_the_limits(problem, hop, blowfly, trim):
    """Hover to hover 33 mm to the left: the end state is the target at rest (constraint
    residuals at the solver tolerance), every wingbeat's kinematics are inside the mechanical
    ranges and need less than the torque limit at every one of 512 phases."""
    _report("hop 33 mm in 40 wingbeats", hop)
    target = Maneuver.standard("hop", blowfly).end_state(trim.x)
    assert BODY.get(target, "y") == pytest.approx(3 * blowfly.wing.length)
    np.testing.assert_allclose(hop.x[-1], target, atol=1e-9)
    np.testing.assert_allclose(hop.x[0], trim.x, atol=1e-12)
    assert hop.residuals["max_violation"] < 1e-6
    assert hop.verification["inside_torque_limit"] and hop.verification["inside_stroke_limit"]
    _check_inside_limits(problem, hop, blowfly)
    # a sideways hop needs roll (to tilt the lift) and nothing longitudinal of size
    assert np.max(np.abs(BODY.get(hop.x, "roll"))) > math.radians(5)
    assert np.max(np.abs(BODY.get(hop.x, "x"))) < 0.02 * BODY.get(hop.x[-1], "y")


def test_hop_survives_resimulation_with_finer_quadrature(hop, blowfly):
    """The per-wingbeat inputs re-simulated by the RK4 Simulator on the averaged model with
    512 quadrature phases end within 1 % of the hop distance and 0.3 deg of the optimum
    (see the printout). The NLP evaluates 16 phases and corrects them towards 512 at its own
    solution (the quadrature of a moving body converges slowly, see ocp/maneuver.py)."""
    v = hop.verification
    print(f"\nhop re-simulated: end off by {v['resim_final_position_error_m'] * 1e3:.3g} mm, "
          f"{math.degrees(v['resim_final_attitude_error_rad']):.3g} deg")
    assert "512 phases" in v["resimulation"]
    assert hop.solves[-1]["corrections"] >= 1
    assert v["resim_final_position_error_m"] < 0.01 * 3 * blowfly.wing.length
    assert v["resim_final_attitude_error_rad"] < math.radians(0.3)


def test_correction_rounds_resolve_one_nlp(problem, hop):
    """The corrections change only the NLP's parameters (the quadrature bias) and bounds (the
    torque samples'): every round re-solves the NLP made for the first one, with the cold
    solver's and one warm-start solver, however many rounds there are."""
    s = hop.solves[-1]
    assert s["corrections"] >= 1
    oc = problem.transcription(40, "effort")
    assert oc.transcriptions == 1 and oc.solver_builds == s["solver_builds"] == 2
    assert np.any(oc.p_point != 0)  # the last round's quadrature bias is in it


def test_warm_resolve_after_a_change_of_size_and_of_a_limit(problem, hop, blowfly, trim):
    """The design loop: the 33 mm hop re-solved warm (its primal-dual optimum and corrections)
    for 30 mm finds the optimum a cold solve of the 30 mm hop finds; a tighter tilt limit is
    data of the same NLP (no new transcription) and holds in the re-solved maneuver."""
    small = Maneuver.standard("hop", blowfly, 0.030)
    warm = problem.solve(small, 40, warm=hop)
    cold = problem.solve(small, 40)
    _report("hop 30 mm, warm from 33 mm", warm)
    _report("hop 30 mm, cold", cold)
    np.testing.assert_allclose(warm.x[-1], small.end_state(trim.x), atol=1e-9)
    assert warm.cost == pytest.approx(cold.cost, rel=1e-3)
    np.testing.assert_allclose(warm.z, cold.z, atol=2e-3)
    tilt = np.abs(BODY.get(hop.x, "roll") - BODY.get(trim.x, "roll")).max()
    before, problem.max_tilt = problem.max_tilt, 0.8 * tilt
    try:
        tight = problem.solve(Maneuver.standard("hop", blowfly), 40, warm=hop)
        assert problem.transcription(40, "effort").transcriptions == 1
        roll = np.abs(BODY.get(tight.xc.reshape(-1, BODY.size), "roll")
                      - BODY.get(trim.x, "roll"))
        assert roll.max() <= 0.8 * tilt + 1e-7
        assert roll.max() >= 0.8 * tilt - 1e-4  # it binds
    finally:
        problem.max_tilt = before
    with pytest.raises(ValueError, match="effort problem in 40 wingbeats"):
        problem.solve(small, 41, warm=hop)


def test_minimum_time_climb(problem, climb, blowfly):
    """Minimum time: the free-time problem converges to T*, the maneuver is flown in
    n = ceil(T*) whole wingbeats (n - 1 < T* is too short for the averaged model), and the
    minimum-effort maneuver at n reaches the target inside every limit."""
    _report("climb 11 mm, minimum time", climb)
    mt = climb.minimum_time
    print("T* =", mt["minimum_time_beats"], "wingbeats; flown in", mt["n_beats"])
    assert mt["time_problem_converged"]
    assert climb.n_beats == mt["n_beats"] == math.ceil(mt["minimum_time_beats"] - 1e-6)
    target = Maneuver.standard("climb", blowfly, blowfly.wing.length).end_state(problem.x_hover)
    np.testing.assert_allclose(climb.x[-1], target, atol=1e-9)
    _check_inside_limits(problem, climb, blowfly)
    # a straight climb stays mirror-symmetric: no roll, yaw or sideways motion
    assert np.max(np.abs(BODY.get(climb.x, ["y", "roll", "yaw"]))) < 1e-8


def test_yaw_turn_by_coning(problem, blowfly):
    """A 30 deg turn in 30 wingbeats: the heading changes by 30 deg and the body comes back
    level, at rest, at its start; on the way it rolls and pitches (the cone that turns it,
    see ocp/maneuver.py), inside every limit."""
    res = problem.solve(Maneuver.standard("yaw", blowfly, math.radians(30)), 30)
    verify(problem, res)
    _report("yaw 30 deg in 30 wingbeats", res)
    yaw = BODY.get(res.x, "yaw")
    assert yaw[-1] - yaw[0] == pytest.approx(math.radians(30), abs=1e-9)
    back = ["position", "roll", "pitch"]  # where it started, level
    np.testing.assert_allclose(BODY.get(res.x[-1], back), BODY.get(problem.x_hover, back),
                               atol=1e-9)
    assert np.max(np.abs(BODY.get(res.x, "roll"))) > math.radians(5)
    pitch = BODY.get(res.x, "pitch") - BODY.get(problem.x_hover, "pitch")
    assert np.max(np.abs(pitch)) > math.radians(5)
    _check_inside_limits(problem, res, blowfly)
    v = res.verification
    print("resimulated final attitude error", v["resim_final_attitude_error_rad"])
    assert v["resim_final_attitude_error_rad"] < math.radians(1)


def test_saccade_target(blowfly, trim):
    """The saccade: three wing lengths forward in the start's heading and a 90 deg turn to the
    left, hover to hover (solved in benchmarks/optimal_control.py: a minimum-time saccade is
    ~1-2 min, too long for a test)."""
    man = Maneuver.standard("saccade", blowfly)
    end = man.end_state(trim.x)
    assert BODY.get(end, "x") == pytest.approx(3 * blowfly.wing.length)
    assert BODY.get(end, "yaw") - BODY.get(trim.x, "yaw") == pytest.approx(math.pi / 2)
    assert np.all(BODY.get(end, ["vx", "vy", "vz", "wx", "wy", "wz"]) == 0)
    assert man.describe() == "saccade (x +33 mm, yaw +90 deg)"


def test_infeasible_requests_name_the_constraint(problem, blowfly, trim):
    """A 90 deg turn in one wingbeat breaks the body-rate bound; a hover kinematics that needs
    more than the torque limit cannot start; a climb in one wingbeat fewer than T* = 9.9
    (test_minimum_time_climb) breaks the torque limit, and the message says how much it would
    need."""
    with pytest.raises(ManeuverError, match="body rates"):
        problem.solve(Maneuver.standard("yaw", blowfly), 1)
    wide = trim.u.copy()
    # a hover stroke this wide needs ~14 uN m at the thorax
    KIN.set(wide, ["amplitude_left", "amplitude_right"], math.radians(130))
    with pytest.raises(ManeuverError, match="actuator torque limit.*hover"):
        ManeuverProblem(blowfly, wide, trim.x).solve(Maneuver.standard("climb", blowfly), 20)
    with pytest.raises(ManeuverError, match="torque limit; it needs at least") as e:
        problem.solve(Maneuver.standard("climb", blowfly, blowfly.wing.length), 9)
    print("\n", e.value)


def test_playback_of_staying_replays_the_periodic_orbit(problem, blowfly, orbit):
    """A maneuver of zero displacement is hover: the same kinematics every wingbeat, the hover
    of the corrected (512-phase) averaged model, a hair from the 48-phase trim. Played on the
    full model from the periodic orbit with the orbit's kinematics it comes back to the orbit's
    state after each wingbeat, up to that hair grown by the unstable modes over 6 wingbeats."""
    stay = problem.solve(Maneuver("hop"), 6)
    np.testing.assert_allclose(stay.z, np.tile(stay.z[0], (6, 1)), atol=1e-8)
    np.testing.assert_allclose(stay.z[0], problem.z_hover, atol=1e-3)
    pb = playback(problem, stay, x0=orbit.x0, u_hover_full=orbit.u)
    ends = pb.x_full[::pb.steps_per_beat]
    print("\nstaying: z - z_trim", stay.z[0] - problem.z_hover,
          "\nmax |x - orbit| at the wingbeat ends", np.max(np.abs(ends - orbit.x0), axis=0))
    dx = ends - orbit.x0
    assert np.max(np.abs(BODY.get(dx, "position"))) < 1e-3 * blowfly.wing.length
    assert np.max(np.abs(BODY.get(dx, "attitude"))) < math.radians(0.05)


def test_playback_of_a_climb_follows_the_averaged_prediction(problem, climb, orbit, blowfly):
    """The minimum-time climb played open loop on the full flapping model: it climbs, in
    wingbeat means, to within half the climb height of the averaged prediction. Measured: 2.9 mm
    of 11 mm and 7 deg of pitch after 10 wingbeats. The agreement is loose because the climb
    rides the torque limit with its largest input changes, and the hover's pitch mode is
    unstable: whatever the averaging misses in pitch grows unopposed (no controller yet). The
    report carries the final and per-wingbeat deviations."""
    pb = playback(problem, climb, x0=orbit.x0, u_hover_full=orbit.u)
    d = pb.to_dict()
    json.dumps(d)
    print("\nclimb playback final deviation", d["final_deviation"])
    print("climb playback last wingbeat-mean deviation", d["final_beat_mean_deviation"])
    assert len(d["beat_mean_deviation"]["position_m"]) == climb.n_beats
    assert pb.final_beat_mean_deviation["position_m"] < 0.5 * blowfly.wing.length
    assert BODY.get(pb.beat_mean_full[-1], "z") > 0.5 * blowfly.wing.length
    assert pb.peak_torque_ratio > 0.8


def test_hop_playback_reports_the_drift(problem, hop, orbit):
    """The hop played open loop: the deviation is reported for every group and grows over the
    maneuver (the lateral dynamics of hover are unstable, and the averaged model's lateral modes
    are the poor ones)."""
    pb = playback(problem, hop, x0=orbit.x0, u_hover_full=orbit.u)
    dev = pb.beat_mean_deviation["position_m"]
    print("\nhop playback final deviation", pb.final_deviation)
    assert set(pb.final_deviation) == {"position_m", "attitude_rad", "velocity_m_per_s",
                                       "rate_rad_per_s"}
    assert np.all(np.isfinite(dev)) and dev[-1] > dev[0]


def test_study_report_and_figure(blowfly):
    """analysis.maneuver_report: the study (trim, orbit, solve, playback) gives a JSON-able
    report, a text summary and a four-panel figure."""
    from analysis.maneuver_report import format_maneuver, maneuver_figure, run_maneuver_study

    rep = run_maneuver_study(blowfly, "hop", size=0.01, n_beats=20)
    json.dumps(rep.to_dict())
    text = format_maneuver(rep)
    print("\n" + text)
    assert "full flapping model" in text and "20 (" in text
    # the playback's numbers are deviations from the averaged prediction, and say so; a peak
    # input over the limit is flagged
    assert "deviation from the averaged prediction" in text
    assert ("OVER the" in text) == (rep.playback.peak_torque_ratio > 1.0)
    fig = maneuver_figure(rep)
    assert len(fig.axes) == 4
    fig.canvas.draw()
    width = fig.bbox.width
    for ax in fig.axes:  # the legends take well under 40 % of the width
        assert ax.get_legend().get_window_extent().width < 0.25 * width
    title = fig._suptitle.get_window_extent()
    assert title.x0 >= 0 and title.x1 <= width  # the title fits
