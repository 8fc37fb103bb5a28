"""The optimal hovering wingbeat (ocp.wingbeat: free motion, ocp.wingbeat_kinematic: the kinematics
family, ocp.wingbeat_verify: re-simulation) and its study and report (analysis.wingbeat_report).

Independent checks: every optimum is replayed in the compiled RK4 Simulator (a different
discretisation from the collocation) and must hover there (mean lift = weight, other wrench
components zero, periodic wing motion, inputs within the limit); the energy balance of the
replayed thorax over one wingbeat (actuator work = aerodynamic work + structural damping
dissipation + change of stored energy, a conservation law the optimiser never sees); the free
optimum against the best wingbeat of the kinematics family, which is a subset of the free motions;
a mirror-symmetric vehicle's general optimum against the mirror-symmetric one; a second solve at
twice the intervals; the maximum-lift diagnostic of an infeasible request against a feasible solve
just below it; the motion descriptors against the closed forms of kinematics.py.
"""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest

import vifs_sym as vs
from analysis.wingbeat_report import format_wingbeat, run_wingbeat_study, wingbeat_figure
from ocp.collocation import OCPError
from ocp.wingbeat import WingbeatProblem
from ocp.wingbeat_hover import WRENCH, WingbeatInfeasible
from ocp.wingbeat_kinematic import KinematicProblem
from ocp.wingbeat_verify import Verification, measure_kinematics, verify_free, verify_kinematic
from vifs_sym.integrators import Simulator

# Discretisation error allowed between the collocation (40 intervals, Radau 3) and the RK4
# replay: measured 6e-5 (lift), 2.5e-5 (other wrench), 1.2e-4 rad (periodicity) for positive
# power, up to 1e-3 / 3e-3 rad for the smoother objectives, whose error is dominated by the
# eps-sharp corner of the aerodynamic forces at stroke reversal.
LIFT_TOL = 5e-3
WRENCH_TOL = 5e-3
PERIODIC_TOL = 1e-2  # rad (rates / 2 pi f)
ANGLES = ["stroke_l", "rotation_l", "stroke_r", "rotation_r"]  # the thorax's q, per wing
RATES = ["stroke_rate_l", "rotation_rate_l", "stroke_rate_r", "rotation_rate_r"]


@pytest.fixture(scope="module")
def report(blowfly):
    return run_wingbeat_study(blowfly, "positive_power", 40)


@pytest.fixture(scope="module")
def kin_shapes(blowfly):
    """The best wingbeat of the kinematics family with the stroke and rotation shapes free too."""
    k = KinematicProblem(blowfly, "positive_power", shapes=True).solve()
    verify_kinematic(k, steps_per_beat=160)
    return k


def _assert_hovers(v: Verification):
    assert abs(v.lift_error) < LIFT_TOL, v.mean_wrench
    others = WRENCH.get(v.mean_wrench, ["force_x", "force_y", "torque_x", "torque_y", "torque_z"])
    assert np.max(np.abs(others)) < WRENCH_TOL, v.mean_wrench
    if v.periodicity_error is not None:
        assert v.periodicity_error < PERIODIC_TOL
        assert v.drift_last_beat < v.periodicity_error  # the replay settles on the orbit
    assert v.peak_torque <= v.torque_limit * (1 + 1e-6)


def test_free_optimum_hovers_when_its_inputs_are_replayed(report, blowfly):
    """The optimal inputs, replayed in the saturating actuator model by RK4 from x(0), lift
    the weight and balance the other five wrench components over the first and the last of
    three wingbeats, and the wing motion repeats after one wingbeat; the stroke stays in its
    mechanical range and the simulated positive power matches the NLP's to 0.1 %."""
    v = report.free.verification
    _assert_hovers(v)
    assert abs(WRENCH.get(v.mean_wrench_last, "force_z") - 1) < LIFT_TOL
    stroke = np.r_[v.traces["stroke_l"], v.traces["stroke_r"]]
    assert np.abs(stroke).max() <= blowfly.limits.stroke_max + 1e-6
    assert v.positive_power == pytest.approx(report.free.nlp["positive_power"], rel=1e-3)
    assert report.free.stats["return_status"] == "Solve_Succeeded"


def test_replayed_thorax_conserves_energy_over_a_wingbeat(report, blowfly):
    """Over the second wingbeat of a replay (own Simulator run, not the verification code): the
    actuators' work, exact for inputs constant over each step, equals the aerodynamic work plus
    the structural damping B0 q'^2 plus the change of the thorax's stored energy
    (K0 q^2 + M0 q'^2)/2, to 1e-4 of the work (measured 1.7e-5 at 160 steps per wingbeat)."""
    sol = report.free
    m = vs.FlightModel(blowfly, drive="actuator", body_fixed=True)
    th, k = m.thorax, 4
    S = sol.n_intervals * k
    U = m.input.set(np.zeros((2 * S, m.nu)), [f"u_{c}" for c in ANGLES],
                    np.tile(np.repeat(sol.u, k, axis=0), (2, 1)))
    x0 = m.state.set(m.x0.copy(), sol.problem.wings.names, sol.x[0])
    r = Simulator(m, steps_per_beat=S).run(2, x0=x0, u=U)
    q, dq = r.state.get(r.x, ANGLES), r.state.get(r.x, RATES)
    gen = np.c_[tuple(m.input.get(U, [f"u_stroke_{w}", f"u_rotation_{w}"]) @ th.T0.T
                      for w in "lr")][S:]  # (T0 u) per step
    work = np.sum(gen * np.diff(q[S:], axis=0))
    T = 1 / blowfly.kinematics.frequency
    h = T / S
    aero = np.sum(r.o("aero_power")[S:]) * h
    B = np.tile(np.diag(th.B0), 2)
    # trapezoidal rule over the steps of the smooth dissipation
    diss = np.sum(B * dq[S:] ** 2, axis=1)
    damping = np.sum((diss[:-1] + diss[1:]) / 2) * h
    K, M = np.tile(np.diag(th.K0), 2), np.tile(np.diag(th.M0), 2)
    E = 0.5 * (np.sum(K * q**2, axis=1) + np.sum(M * dq**2, axis=1))
    assert work == pytest.approx(aero + damping + E[-1] - E[S], rel=1e-4)
    assert work > 0 and damping > 0 and aero > 0


def test_free_optimum_needs_no_more_power_than_the_kinematic_optima(report, kin_shapes):
    """The kinematics family is a subset of the free motions, so the free optimum's positive
    power (simulated) is at most that of the best sinusoidal trim and of the best trim with
    free stroke and rotation shapes (both simulated the same way, by replaying their
    inverse-dynamics inputs through the thorax)."""
    free = report.free.verification.positive_power
    kin = report.kinematic.actuator_replay.positive_power
    assert free <= kin
    assert free <= kin_shapes.actuator_replay.positive_power
    assert report.savings == pytest.approx(1 - free / kin)
    assert report.savings > 0
    # the kinematic optima hover too, in the prescribed model and in the replay
    for v in (report.kinematic.verification, report.kinematic.actuator_replay,
              kin_shapes.verification, kin_shapes.actuator_replay):
        _assert_hovers(v)


def test_refinement_changes_the_optimum_little(report):
    """Doubling the intervals (40 -> 80) changes the cost by < 1e-3 (measured 1e-5), the
    simulated power by < 1e-3, and the stroke and rotation trajectories by < 1 deg (0.27)."""
    ref = report.refinement
    assert ref.n_intervals == (40, 80)
    assert abs(ref.cost_change) < 1e-3
    assert abs(ref.measured_change) < 1e-3
    assert math.degrees(ref.max_stroke_difference) < 1.0
    assert math.degrees(ref.max_rotation_difference) < 1.0


def test_warm_start_reaches_the_cold_optimum_in_fewer_iterations(report, blowfly):
    """A 1 % heavier vehicle, warm-started from the optimum, ends at the optimum that a cold
    solve finds (cost to 1e-6), in far fewer IPOPT iterations; it then hovers at its own
    weight in the replay."""
    heavier = blowfly.replace("body.mass_mg", 101.0)
    cold = WingbeatProblem(heavier).solve()
    warm = WingbeatProblem(heavier).solve(warm=report.free)
    assert warm.stats["warm_start"] and not cold.stats["warm_start"]
    assert warm.cost == pytest.approx(cold.cost, rel=1e-6)
    assert warm.stats["iterations"] < cold.stats["iterations"] / 3
    assert report.timings["free_warm_iterations"] < report.timings["free_cold_iterations"] / 3
    _assert_hovers(verify_free(warm))


def test_mirror_symmetric_problem_finds_the_general_optimum(report, blowfly):
    """The blowfly is left-right symmetric: the general (both wings free) optimum is mirror
    symmetric, and imposing the symmetry (half the variables) finds the same cost and motion."""
    sym = WingbeatProblem(blowfly, symmetric=True).solve()
    gen = report.free
    wings = gen.problem.wings
    assert sym.cost == pytest.approx(gen.cost, rel=1e-6)
    assert np.max(np.abs(wings.get(sym.x, ANGLES) - wings.get(gen.x, ANGLES))) < 1e-3  # rad
    assert np.max(np.abs(wings.get(gen.x, "wing_l") - wings.get(gen.x, "wing_r"))
                  / wings.get(gen.problem.D, "wing_l")) < 1e-3


@pytest.mark.parametrize("objective", ["aero_power", "input_energy"])
def test_other_objectives_hover_and_beat_the_kinematic_optimum(blowfly, objective):
    """Minimum aerodynamic power and minimum input energy: the replayed optimum hovers, and its
    simulated objective is at most the kinematic optimum's."""
    free = WingbeatProblem(blowfly, objective).solve()
    v = verify_free(free)
    _assert_hovers(v)
    kin = KinematicProblem(blowfly, objective).solve()
    verify_kinematic(kin, steps_per_beat=160)
    assert v.measure(objective) <= kin.actuator_replay.measure(objective)
    # both objectives are quantities the replay measures independently of the NLP
    nlp = free.cost_si
    assert v.measure(objective) == pytest.approx(nlp, rel=5e-3)


def test_too_heavy_vehicle_gets_a_message_naming_the_constraint(blowfly):
    """At 300 mg the blowfly cannot hover: a WingbeatInfeasible (an OCPError) says that the
    mean-wrench balance and the torque bounds cannot be met together and how much it can lift;
    a vehicle 3 % lighter than that maximum does hover (checked by replay)."""
    heavy = blowfly.replace("body.mass_mg", 300.0)
    with pytest.raises(WingbeatInfeasible) as e:
        WingbeatProblem(heavy).solve()
    msg = str(e.value)
    assert isinstance(e.value, OCPError)
    assert "cannot hover" in msg and "'means'" in msg and "torque" in msg
    f_max = e.value.max_lift_fraction
    assert 0.5 < f_max < 1.0
    ok = blowfly.replace("body.mass_mg", 0.97 * f_max * 300.0)
    _assert_hovers(verify_free(WingbeatProblem(ok).solve()))
    with pytest.raises(WingbeatInfeasible, match="kinematics of this family.*'means'"):
        KinematicProblem(heavy).solve()


def test_motion_descriptors_match_the_kinematics_closed_forms(blowfly):
    """For kinematics.py's family with a sinusoidal stroke (amplitude A) and rotation phase
    delta, the simulated motion has peak-to-peak stroke A, mean|phi'|/max|phi'| = 2/pi, the
    flip advanced by delta / 2 pi of the wingbeat at both reversals, and (delta = 0) the
    angle of attack at mid-stroke equals aoa_mid."""
    lay = vs.kinematics.kinematics_layout()
    for delta, check_aoa in ((0.0, True), (math.radians(12.0), False)):
        u = lay.from_dict({f"{n}_{w}": v for w in ("left", "right") for n, v in (
            ("amplitude", math.radians(100.0)), ("offset", 0.0), ("stroke_shape", 0.0),
            ("aoa_mid", math.radians(40.0)), ("rotation_shape", 1e-3),
            ("rotation_phase", delta))})
        v, _ = measure_kinematics(blowfly, u, steps_per_beat=160, replay=False)
        m = v.motion["l"]
        assert m["stroke_amplitude_deg"] == pytest.approx(100.0, abs=1e-9)
        assert m["stroke_triangularity"] == pytest.approx(2 / math.pi, abs=1e-3)
        assert m["rotation_squareness"] == pytest.approx(2 / math.pi, abs=1e-3)
        assert m["downstroke_fraction"] == pytest.approx(0.5, abs=1e-9)
        for key in ("rotation_advance_rear", "rotation_advance_front"):
            assert m[key] == pytest.approx(delta / (2 * math.pi), abs=1e-6)
        if check_aoa:
            # the aerodynamics smooths |u_n|, |u_c| with eps = 1 cm/s, which moves the angle of
            # attack by ~ (eps / U)^2 rad ~ 1e-4 deg at the mid-stroke speed U ~ 5 m/s
            assert m["aoa_mid_downstroke_deg"] == pytest.approx(40.0, abs=1e-3)
            assert m["aoa_mid_upstroke_deg"] == pytest.approx(40.0, abs=1e-3)
        assert v.motion["r"] == pytest.approx(m)


def test_report_text_figure_and_json(report):
    """The report serialises to JSON with SI unit keys, the text says the saving, the torque
    limit activity, how the motion differs and the solve times, and the figure draws."""
    d = json.loads(json.dumps(report.to_dict()))
    assert d["objective"] == "positive_power" and d["weight_N"] == pytest.approx(report.weight)
    assert d["free"]["verification"]["positive_power_W"] > 0
    assert d["reference"]["name"] == "hover trim"
    assert {"free_cold_s", "free_warm_s", "free_cold_iterations"} <= set(d["timings"])
    text = format_wingbeat(report)
    for phrase in ("less mean positive actuator power", "torque limit active",
                   "rotation advance", "stroke triangularity", "refinement 40 -> 80",
                   "solve times", "hover trim"):
        assert phrase in text
    fig = wingbeat_figure(report)
    assert len(fig.axes) == 5
    fig.savefig(io.BytesIO(), format="png", dpi=40)


def test_unknown_objective_is_refused(blowfly):
    with pytest.raises(ValueError, match="positive_power"):
        WingbeatProblem(blowfly, "speed")
