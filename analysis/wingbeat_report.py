"""The optimal hovering wingbeat study: the free optimum beside the best kinematics-family trim
and the preset's hover trim, its refinement, a text report and a figure.

`run_wingbeat_study(insect, objective, n_intervals, ...)` solves the free-motion problem
(ocp.wingbeat), the kinematics-family problem (ocp.wingbeat_kinematic) and measures the hover
trim (ocp.trim.hover_trim: the kinematics closest to the nominal that balance the vehicle) by
the same simulations (ocp.wingbeat_verify); with refine, it solves the free problem again at
twice the intervals (`refinement_study`). `format_wingbeat` turns the WingbeatReport into text,
`wingbeat_figure` draws the free optimum beside the best kinematics-family trim over one
wingbeat (Agg canvas, like analysis.plots). Every number shown under "measured by simulation"
comes from re-simulating the optimum, not from the NLP.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from matplotlib.figure import Figure

import vifs_sym as vs
from ocp.wingbeat import WingbeatProblem, WingbeatSolution
from ocp.wingbeat_hover import (
    BESIDES_LIFT,
    ROTATION_ANGLES,
    STROKE_ANGLES,
    WRENCH,
    check_objective,
)
from ocp.wingbeat_kinematic import KinematicProblem, KinematicSolution
from ocp.wingbeat_verify import Verification, measure_kinematics, verify_free, verify_kinematic
from vifs_sym.kinematics import kinematics_layout

from .plots import figure
from .units import prefixed, quantity

FREE, KIN, TRIM = "tab:blue", "tab:orange", "0.45"
AOA_MIN_SPEED = 0.05  # fraction of the peak stroke rate below which the AoA is not drawn
OBJECTIVE_TEXT = {
    "positive_power": "mean positive actuator power",
    "aero_power": "mean aerodynamic power",
    "input_energy": "input energy (the sum over the 4 actuator inputs of mean (u/u_max)^2)",
}


@dataclass
class Refinement:
    n_intervals: tuple[int, int]
    cost: tuple[float, float]
    positive_power: tuple[float, float]  # W, simulated
    measured: tuple[float, float]  # the objective's quantity, simulated
    max_stroke_difference: float  # rad, over the wingbeat (both wings)
    max_rotation_difference: float  # rad
    iterations: tuple[int, int]
    wall_s: tuple[float, float]

    @property
    def cost_change(self) -> float:
        return (self.cost[1] - self.cost[0]) / abs(self.cost[0])

    @property
    def measured_change(self) -> float:
        return (self.measured[1] - self.measured[0]) / abs(self.measured[0])

    def to_dict(self) -> dict:
        return {"n_intervals": list(self.n_intervals), "cost": list(self.cost),
                "cost_change_fraction": self.cost_change,
                "positive_power_W": list(self.positive_power),
                "measured_objective": list(self.measured),
                "measured_change_fraction": self.measured_change,
                "max_stroke_difference_deg": math.degrees(self.max_stroke_difference),
                "max_rotation_difference_deg": math.degrees(self.max_rotation_difference),
                "iterations": list(self.iterations), "wall_s": list(self.wall_s)}


def refinement_study(sol: WingbeatSolution, n_beats: int = 2, steps_per_interval: int = 4,
                     interpolated_guess: bool = False) -> tuple[Refinement, WingbeatSolution]:
    """Solve again with twice the intervals, verify both by simulation, and compare costs,
    simulated objective and the wing trajectories. The fine problem starts from the same
    nominal-kinematics guess as the coarse one: started from the coarse optimum interpolated
    (interpolated_guess), IPOPT's default barrier start pushes the iterates away from it and
    may end in a neighbouring local optimum (blowfly, positive power, N = 40 -> 80: cost
    1e-4 higher, stroke 2.3 deg away), which would measure IPOPT rather than the refinement."""
    p = sol.problem
    fine_p = WingbeatProblem(p.insect, p.objective, 2 * p.N, p.degree, p.scheme, p.symmetric)
    fine = fine_p.solve(fine_p.guess_from_solution(sol) if interpolated_guess else None)
    for s in (sol, fine):
        if s.verification is None:
            verify_free(s, n_beats, steps_per_interval)
    phase = np.linspace(0, 1, 8 * fine_p.N, endpoint=False)
    ds = np.abs(p.wing_states_at(sol, phase) - fine_p.wing_states_at(fine, phase))
    return Refinement(
        n_intervals=(p.N, fine_p.N), cost=(sol.cost, fine.cost),
        positive_power=(sol.verification.positive_power, fine.verification.positive_power),
        measured=(sol.verification.measure(p.objective), fine.verification.measure(p.objective)),
        max_stroke_difference=float(p.wings.get(ds, STROKE_ANGLES).max()),
        max_rotation_difference=float(p.wings.get(ds, ROTATION_ANGLES).max()),
        iterations=(sol.stats["iterations"], fine.stats["iterations"]),
        wall_s=(sol.stats["total_s"], fine.stats["total_s"])), fine


@dataclass
class WingbeatReport:
    """The study of one vehicle and objective: the free optimum, the best kinematics-family
    trim, optionally a reference trim (the hover trim) measured the same way, the refinement,
    and the solve times."""

    insect: str
    objective: str
    weight: float
    mass: float
    torque_limit: float
    free: WingbeatSolution
    kinematic: KinematicSolution
    refinement: Refinement | None
    timings: dict
    reference: dict | None = None  # {"name", "u", "x_body", "prescribed", "replay"}

    @property
    def savings(self) -> float:
        """1 - free / kinematic of the objective's quantity, both measured by the same
        simulation (the actuator replay; > 0: the free motion needs less)."""
        ref = self.kinematic.actuator_replay or self.kinematic.verification
        return 1.0 - self.free.verification.measure(self.objective) / ref.measure(self.objective)

    @property
    def positive_power_savings(self) -> float:
        """The same for the mean positive actuator power, whatever the objective."""
        ref = self.kinematic.actuator_replay or self.kinematic.verification
        return 1.0 - self.free.verification.positive_power / ref.positive_power

    def to_dict(self) -> dict:
        ref = None
        if self.reference is not None:
            r = self.reference
            ref = {"name": r["name"], "kinematics": kinematics_layout().to_dict(r["u"]),
                   "x_body": list(map(float, r["x_body"])),
                   "prescribed": r["prescribed"].to_dict(),
                   "replay": None if r["replay"] is None else r["replay"].to_dict()}
        return {"insect": self.insect, "objective": self.objective, "weight_N": self.weight,
                "mass_kg": self.mass, "torque_limit_N_m": self.torque_limit,
                "savings_fraction": self.savings,
                "positive_power_savings_fraction": self.positive_power_savings,
                "free": self.free.to_dict(), "kinematic": self.kinematic.to_dict(),
                "reference": ref,
                "refinement": None if self.refinement is None else self.refinement.to_dict(),
                "timings": self.timings}


def _hover_trim_reference(insect: vs.Insect):
    """("hover trim", kinematics, body state) of the preset's hover trim, or None when the
    vehicle has none (the free problem then says why it cannot hover)."""
    from ocp.trim import TrimError, hover_trim

    try:
        tr = hover_trim(insect)
    except TrimError:
        return None
    return "hover trim", tr.u, tr.x


def run_wingbeat_study(insect: vs.Insect, objective: str = "positive_power",
                       n_intervals: int = 40, with_trim: bool = True, degree: int = 3,
                       scheme: str = "radau", symmetric: bool = False, shapes: bool = False,
                       refine: bool = True, n_beats: int = 3, steps_per_interval: int = 4,
                       measure_warm: bool = True, progress=None) -> WingbeatReport:
    """The optimal free hovering wingbeat and the best kinematics-family trim, both verified
    by simulation; with_trim, the hover trim measured beside them (skipped, not fatal, when
    the vehicle has no trim); with refine, the free optimum again at 2 n_intervals; with
    measure_warm, a warm-started re-solve of the free problem for a 1 % heavier vehicle (for
    its timing). progress: called as progress(steps done, steps, the step now running)."""
    check_objective(objective)
    steps = ["hover trim"] * with_trim + ["free optimum"] + ["warm re-solve"] * measure_warm + [
        "verification", "kinematics family", "its verification"] + [
        "hover trim measured"] * with_trim + ["refinement"] * refine
    done = iter(range(len(steps) + 1))

    def step():
        k = next(done)
        if progress is not None:
            progress(k, len(steps), steps[k] if k < len(steps) else "done")

    if with_trim:
        step()
    reference = _hover_trim_reference(insect) if with_trim else None
    step()
    timings = {}
    t0 = time.perf_counter()
    prob = WingbeatProblem(insect, objective, n_intervals, degree, scheme, symmetric)
    free = prob.solve()
    timings["free_cold_s"] = time.perf_counter() - t0
    timings["free_cold_solve_s"] = free.stats["wall_s"]
    timings["free_cold_iterations"] = free.stats["iterations"]
    if measure_warm:
        step()
        t1 = time.perf_counter()
        heavier = insect.replace("body.mass_mg", insect.body.mass * 1e6 * 1.01)
        hp = WingbeatProblem(heavier, objective, n_intervals, degree, scheme, symmetric)
        warm = hp.solve(warm=free)
        timings["free_warm_s"] = time.perf_counter() - t1
        timings["free_warm_solve_s"] = warm.stats["wall_s"]
        timings["free_warm_iterations"] = warm.stats["iterations"]
        timings["free_warm_request"] = "the same vehicle 1 % heavier, from the optimum"
    step()
    t1 = time.perf_counter()
    verify_free(free, n_beats, steps_per_interval)
    timings["free_verification_s"] = time.perf_counter() - t1
    step()
    t1 = time.perf_counter()
    kin = KinematicProblem(insect, objective, shapes=shapes).solve()
    timings["kinematic_s"] = time.perf_counter() - t1
    timings["kinematic_iterations"] = kin.stats["iterations"]
    S = n_intervals * steps_per_interval
    step()
    verify_kinematic(kin, steps_per_beat=S, n_beats=n_beats)
    ref = None
    if with_trim:
        step()
    if reference is not None:
        name, u_ref, x_ref = reference
        presc, rep = measure_kinematics(insect, u_ref, x_ref, S, True, n_beats)
        ref = {"name": name, "u": np.asarray(u_ref, float), "x_body": np.asarray(x_ref, float),
               "prescribed": presc, "replay": rep}
    refinement = None
    if refine:
        step()
        t1 = time.perf_counter()
        refinement, _ = refinement_study(free, min(n_beats, 2), steps_per_interval)
        timings["refinement_s"] = time.perf_counter() - t1
    timings["total_s"] = time.perf_counter() - t0
    step()
    return WingbeatReport(insect=insect.name, objective=objective, weight=insect.weight,
                          mass=insect.body.mass, torque_limit=insect.actuator.torque_limit,
                          free=free, kinematic=kin, refinement=refinement, timings=timings,
                          reference=ref)


def _measure_text(objective: str, v: Verification) -> str:
    if objective == "input_energy":
        return f"{v.input_energy:.4g}"
    return quantity(v.measure(objective), "W")


N_INPUTS = 4  # actuator inputs: stroke and rotation of each wing (Verification.input_energy)


def _active_text(sol: WingbeatSolution) -> str:
    at = {c: f for c, f in sol.torque_active.items() if f > 0}
    if not at:
        return f"no (peak {np.abs(sol.u).max() / sol.torque_limit:.1%} of the limit)"
    return "yes: " + ", ".join(f"u_{c} {f:.0%} of the wingbeat" for c, f in at.items())


def format_wingbeat(report: WingbeatReport) -> str:
    """The report as text: powers and savings, torque-limit activity, how the motion differs,
    verification errors, refinement and solve times."""
    fr, kn = report.free, report.kinematic
    fv, kv = fr.verification, kn.actuator_replay or kn.verification
    cols = [("free motion", fv), ("kinematic optimum", kv)]
    if report.reference is not None:
        cols.append((report.reference["name"], report.reference["replay"]
                     or report.reference["prescribed"]))
    obj = report.objective
    lines = [
        f"{report.insect}: optimal hovering wingbeat, minimising the {OBJECTIVE_TEXT[obj]}",
        f"weight {report.weight * 1e3:.4g} mN ({report.mass * 1e6:.4g} mg), torque limit "
        f"{report.torque_limit * 1e6:g} uN m; free motion: {fr.n_intervals} intervals, "
        f"{fr.scheme} degree {fr.degree}, "
        f"{'mirror-symmetric' if fr.symmetric else 'both wings free'}; kinematic optimum: "
        f"{', '.join(sorted({n.rsplit('_', 1)[0] for n in kn.free_parameters}))} per wing",
        "",
        f"saving: the free motion needs {report.savings:.2%} less {OBJECTIVE_TEXT[obj]} than "
        f"the best kinematics-family trim ({_measure_text(obj, fv)} against "
        f"{_measure_text(obj, kv)})" if report.savings >= 0 else
        f"WARNING: the free motion needs {-report.savings:.2%} MORE {OBJECTIVE_TEXT[obj]} than "
        f"the kinematic optimum ({_measure_text(obj, fv)} against {_measure_text(obj, kv)})",
        f"torque limit active: free motion {_active_text(fr)}; kinematic optimum "
        f"{'yes' if kn.torque_limit_active else 'no'} (peak "
        f"{kn.peak_torque / kn.torque_limit:.1%} of the limit)",
        "",
        "measured by simulation (per wingbeat)" + "".join(f"{n:>20s}" for n, _ in cols),
    ]

    def row(label, fn):
        lines.append(f"  {label:36s}" + "".join(f"{fn(v):>20s}" for _, v in cols))

    def power_row(label, get):  # one prefix per row, chosen from its values (mW, uW, ...)
        unit, k = prefixed([get(v) for _, v in cols], "W")
        row(f"{label} ({unit})", lambda v: f"{get(v) * k:.4g}")

    power_row("mean positive actuator power", lambda v: v.positive_power)
    power_row("mean net actuator power", lambda v: v.actuator_power)
    power_row("mean aerodynamic power", lambda v: v.aero_power)
    # per input, so that it compares with the peak below (the objective sums the 4 inputs)
    row("rms |u| / limit (each of 4 inputs)",
        lambda v: f"{math.sqrt(v.input_energy / N_INPUTS):.4f}")
    row("peak |u| / limit", lambda v: f"{v.peak_torque / v.torque_limit:.4f}")
    row("mean vertical force / weight - 1", lambda v: f"{v.lift_error:+.2e}")
    row("max |other mean force, torque| (*)",
        lambda v: f"{np.max(np.abs(WRENCH.get(v.mean_wrench, BESIDES_LIFT))):.2e}")
    row("periodicity error after 1 beat (deg)",
        lambda v: "-" if v.periodicity_error is None else
        f"{math.degrees(v.periodicity_error):.2e}")
    lines.append("  (*) forces / weight, torques / (weight * wing length); first wingbeat of "
                 f"{fv.n_beats}, {fv.steps_per_beat} RK4 steps per wingbeat")
    nlp = fr.nlp
    lines += [
        f"  the NLP's own values for the free motion: positive power "
        f"{quantity(nlp['positive_power'], 'W')}, aerodynamic "
        f"{quantity(nlp['aero_power'], 'W')}, cost {fr.cost:.6g} (x P_ref = "
        f"{quantity(fr.power_scale, 'W', 3)}; smoothing eps {quantity(fr.eps, 'W', 3)})",
        f"  kinematic optimum in the prescribed model: positive power "
        f"{quantity(kn.verification.positive_power, 'W')}, peak |u| "
        f"{kn.verification.peak_torque / kn.torque_limit:.4f} of the limit; body pitch "
        f"{math.degrees(kn.pitch):+.2g} deg from the hover attitude",
        "",
        "wing motion (left wing, from the simulations)" + "".join(f"{n:>20s}" for n, _ in cols),
    ]

    def mrow(label, key, fmt, scale=1.0):
        def cell(v):
            x = v.motion["l"][key]
            return "-" if x is None else format(x * scale, fmt)
        row(label, cell)

    mrow("stroke amplitude (deg, peak to peak)", "stroke_amplitude_deg", ".1f")
    mrow("stroke offset (deg)", "stroke_offset_deg", "+.2f")
    mrow("downstroke fraction of the beat", "downstroke_fraction", ".3f")
    mrow("stroke triangularity (sine .64)", "stroke_triangularity", ".3f")
    mrow("rotation amplitude (deg)", "rotation_amplitude_deg", ".1f")
    mrow("rotation squareness (sine .64)", "rotation_squareness", ".3f")
    mrow("angle of attack mid-downstroke (deg)", "aoa_mid_downstroke_deg", ".1f")
    mrow("angle of attack mid-upstroke (deg)", "aoa_mid_upstroke_deg", ".1f")
    mrow("angle of attack, phi'^2-weighted (deg)", "aoa_weighted_mean_deg", ".1f")
    mrow("rotation advance, rear reversal (%)", "rotation_advance_rear", "+.2f", 100)
    mrow("rotation advance, front reversal (%)", "rotation_advance_front", "+.2f", 100)
    lines.append("  triangularity = mean|phi'|/max|phi'| (1: triangle wave); squareness = "
                 "mean|psi|/max|psi| (1: square wave); advance > 0: the wing flips before the "
                 "stroke reverses, in % of the wingbeat")
    ref = report.refinement
    if ref is not None:
        lines += ["", f"refinement {ref.n_intervals[0]} -> {ref.n_intervals[1]} intervals: cost "
                  f"{ref.cost_change:+.2e} (relative), simulated {OBJECTIVE_TEXT[obj]} "
                  f"{ref.measured_change:+.2e}, largest difference of the stroke "
                  f"{math.degrees(ref.max_stroke_difference):.3f} deg and of the rotation "
                  f"{math.degrees(ref.max_rotation_difference):.3f} deg"]
    t = report.timings
    lines += ["", f"solve times: free motion cold {t['free_cold_s']:.2f} s "
              f"({t['free_cold_iterations']} IPOPT iterations, build included)"
              + (f", warm {t['free_warm_s']:.2f} s ({t['free_warm_iterations']} iterations; "
                 f"{t['free_warm_request']})" if "free_warm_s" in t else "")
              + f"; kinematic optimum {t['kinematic_s']:.2f} s ({t['kinematic_iterations']} "
              f"iterations); whole study {t['total_s']:.2f} s"]
    return "\n".join(lines)


def wingbeat_figure(report: WingbeatReport) -> Figure:
    """One wingbeat of the free optimum (solid) beside the kinematic optimum (dashed), left
    wing, from the verification simulations: stroke, rotation, angle of attack, actuator inputs
    (with the torque limit) and lift and drag."""
    fr, kn = report.free, report.kinematic
    runs = [("free optimum", FREE, "-", fr.verification.traces),
            ("kinematic optimum", KIN, "--", kn.verification.traces)]
    fig = figure(10.0, 8.5)
    axes = fig.subplots(5, 1, sharex=True)
    ax_s, ax_r, ax_a, ax_u, ax_f = axes
    lim = report.torque_limit * 1e6
    for label, color, ls, tr in runs:
        ph = np.arange(len(tr["t_s"])) / len(tr["t_s"])  # outputs at the step starts
        ax_s.plot(ph, np.degrees(tr["stroke_l"]), color=color, ls=ls, label=label)
        ax_r.plot(ph, np.degrees(tr["rotation_l"]), color=color, ls=ls, label=label)
        # at stroke reversal the wing hardly moves and the angle of attack is undefined (the
        # model's smoothed value there is a placeholder, ~45 deg): not drawn
        rate = np.abs(tr["stroke_rate_l"])
        aoa = np.where(rate >= AOA_MIN_SPEED * rate.max(), np.degrees(tr["aoa_l"]), np.nan)
        ax_a.plot(ph, aoa, color=color, ls=ls, label=label)
        ax_u.step(ph, tr["u_stroke_l"] * 1e6, where="post", color=color, ls=ls,
                  label=f"stroke input, {label}")
        ax_u.step(ph, tr["u_rotation_l"] * 1e6, where="post", color=color, ls=ls, lw=0.8,
                  alpha=0.7, label=f"rotation input, {label}")
        ax_f.plot(ph, tr["lift_l"] * 1e3, color=color, ls=ls, label=f"lift, {label}")
        ax_f.plot(ph, tr["drag_l"] * 1e3, color=color, ls=ls, lw=0.8, alpha=0.7,
                  label=f"drag, {label}")
    for y in (-lim, lim):
        ax_u.axhline(y, color="k", lw=0.8, ls=":")
    ax_s.set_ylabel("stroke (deg)")
    ax_r.set_ylabel("rotation (deg)")
    ax_a.set_ylabel("angle of\nattack (deg)")
    ax_a.set_title(f"angle of attack, not drawn where the stroke speed is under "
                   f"{AOA_MIN_SPEED:.0%} of its peak (stroke reversal: no defined flow "
                   "direction)", fontsize="small", loc="left")
    ax_u.set_ylabel("input (uN m)\ndotted: limit")
    ax_f.set_ylabel("force (mN)")
    ax_f.set_xlabel("phase (wingbeats); 0 = rear stroke reversal")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="x-small")
    ax_f.set_xlim(0.0, 1.0)
    obj = report.objective
    fig.suptitle(f"{report.insect}: optimal hovering wingbeat (left wing), minimising the "
                 f"{OBJECTIVE_TEXT[obj]}\nfree: {_measure_text(obj, fr.verification)}, "
                 f"kinematic: {_measure_text(obj, kn.actuator_replay or kn.verification)} "
                 f"(saving {report.savings:.1%})", fontsize="medium")
    return fig
