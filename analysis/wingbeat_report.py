"""The optimal hovering wingbeat study for people: a text report and a figure.

`run_wingbeat_study(insect, objective, n_intervals, ...)` runs ocp.wingbeat.run_wingbeat_study
with the preset's hover trim (ocp.trim.hover_trim: the kinematics closest to the nominal
that balance the vehicle) as a third wingbeat, measured by the same simulations; `format_wingbeat`
turns the WingbeatReport into text, `wingbeat_figure` draws the free optimum beside the best
kinematics-family trim over one wingbeat (Agg canvas, like analysis.plots). Every number shown
under "measured by simulation" comes from re-simulating the optimum, not from the NLP.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.figure import Figure

import vifs_sym as vs
from ocp import wingbeat as wb

from .plots import _figure

FREE, KIN, TRIM = "tab:blue", "tab:orange", "0.45"
OBJECTIVE_TEXT = {
    "positive_power": "mean positive actuator power",
    "aero_power": "mean aerodynamic power",
    "input_energy": "mean (u/u_max)^2 of the actuator inputs",
}


def run_wingbeat_study(insect: vs.Insect, objective: str = "positive_power",
                       n_intervals: int = 40, with_trim: bool = True,
                       **options) -> wb.WingbeatReport:
    """ocp.wingbeat.run_wingbeat_study, with the hover trim as the reference wingbeat (skipped,
    not fatal, when the vehicle has no trim: the free problem then says why)."""
    reference = None
    if with_trim:
        from ocp.trim import TrimError, hover_trim

        try:
            tr = hover_trim(insect)
            reference = ("hover trim", tr.u, tr.x)
        except TrimError:
            reference = None
    return wb.run_wingbeat_study(insect, objective, n_intervals, reference=reference,
                                 **options)


def _measure_text(objective: str, v: wb.Verification) -> str:
    if objective == "input_energy":
        return f"{v.input_energy:.4g}"
    return f"{v.measure(objective) * 1e3:.4g} mW"


def _active_text(sol: wb.WingbeatSolution) -> str:
    at = {c: f for c, f in sol.torque_active.items() if f > 0}
    if not at:
        return f"no (peak {np.abs(sol.u).max() / sol.torque_limit:.1%} of the limit)"
    return "yes: " + ", ".join(f"u_{c} {f:.0%} of the wingbeat" for c, f in at.items())


def format_wingbeat(report: wb.WingbeatReport) -> str:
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

    row("mean positive actuator power (mW)", lambda v: f"{v.positive_power * 1e3:.4g}")
    row("mean net actuator power (mW)", lambda v: f"{v.actuator_power * 1e3:.4g}")
    row("mean aerodynamic power (mW)", lambda v: f"{v.aero_power * 1e3:.4g}")
    row("mean (u/u_max)^2", lambda v: f"{v.input_energy:.4g}")
    row("peak |u| / limit", lambda v: f"{v.peak_torque / v.torque_limit:.4f}")
    row("mean vertical force / weight - 1", lambda v: f"{v.lift_error:+.2e}")
    row("max |other mean force, torque| (*)",
        lambda v: f"{np.max(np.abs(np.delete(v.mean_wrench, 2))):.2e}")
    row("periodicity error after 1 beat (deg)",
        lambda v: "-" if v.periodicity_error is None else
        f"{math.degrees(v.periodicity_error):.2e}")
    lines.append("  (*) forces / weight, torques / (weight * wing length); first wingbeat of "
                 f"{fv.n_beats}, {fv.steps_per_beat} RK4 steps per wingbeat")
    nlp = fr.nlp
    lines += [
        f"  the NLP's own values for the free motion: positive power "
        f"{nlp['positive_power'] * 1e3:.4g} mW, aerodynamic {nlp['aero_power'] * 1e3:.4g} mW, "
        f"cost {fr.cost:.6g} (x P_ref = {fr.power_scale * 1e3:.3g} mW; smoothing eps "
        f"{fr.eps * 1e6:.3g} uW)",
        f"  kinematic optimum in the prescribed model: positive power "
        f"{kn.verification.positive_power * 1e3:.4g} mW, peak |u| "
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


def wingbeat_figure(report: wb.WingbeatReport) -> Figure:
    """One wingbeat of the free optimum (solid) beside the kinematic optimum (dashed), left
    wing, from the verification simulations: stroke, rotation, angle of attack, actuator inputs
    (with the torque limit) and lift and drag."""
    fr, kn = report.free, report.kinematic
    runs = [("free optimum", FREE, "-", fr.verification.traces),
            ("kinematic optimum", KIN, "--", kn.verification.traces)]
    fig = _figure(10.0, 8.5)
    axes = fig.subplots(5, 1, sharex=True)
    ax_s, ax_r, ax_a, ax_u, ax_f = axes
    lim = report.torque_limit * 1e6
    for label, color, ls, tr in runs:
        ph = np.arange(len(tr["t_s"])) / len(tr["t_s"])  # outputs at the step starts
        ax_s.plot(ph, np.degrees(tr["stroke_l"]), color=color, ls=ls, label=label)
        ax_r.plot(ph, np.degrees(tr["rotation_l"]), color=color, ls=ls, label=label)
        ax_a.plot(ph, np.degrees(tr["aoa_l"]), color=color, ls=ls, label=label)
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
