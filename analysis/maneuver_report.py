"""The maneuver study for people: hover trim, optimal maneuver, open-loop playback, text, figure.

`run_maneuver_study(insect, kind, ...)` computes the hover trim (ocp.trim.hover_trim) and the
full model's periodic hover orbit (ocp.trim.periodic_orbit), solves the maneuver on the
averaged model (ocp.maneuver; ocp.maneuver_search for minimum time, unless n_beats is given),
verifies it outside the optimiser (ocp.maneuver_verify), and plays its per-wingbeat kinematics
open loop on the full flapping model from the orbit's state at phase 0, with the orbit's own
hover kinematics as the baseline (ocp.maneuver_playback). `format_maneuver` turns the
ManeuverReport into text, `maneuver_figure` draws the averaged optimum beside the full-model
playback (Agg canvas, like analysis.plots).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from matplotlib.figure import Figure

import vifs_sym as vs
from ocp.maneuver import Maneuver, ManeuverProblem, ManeuverResult
from ocp.maneuver_playback import Playback, playback
from ocp.maneuver_search import minimum_time
from ocp.maneuver_verify import verify
from vifs_sym.body import BODY
from vifs_sym.controls import CONTROL_PARAMS, control_layout

from .plots import LEFT, RIGHT, figure

# starting horizons (wingbeats) of the minimum-time search for the standard sizes: a 90 deg
# cone turn fits in 40 at minimum effort, the hop of 33 mm in 30, the climb of 33 mm in 20
N_GUESS = {"yaw": 40, "hop": 30, "climb": 20, "saccade": 40}


@dataclass
class ManeuverReport:
    insect: str
    kind: str
    trim: dict
    orbit: dict | None
    result: ManeuverResult
    playback: Playback
    options: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"insect": self.insect, "kind": self.kind, "trim": self.trim,
                "periodic_orbit": self.orbit, "options": self.options,
                "maneuver": self.result.to_dict(), "playback": self.playback.to_dict()}


def run_maneuver_study(insect: vs.Insect | str, kind: str, size: float | None = None,
                       n_beats: int | None = None, n_guess: int | None = None,
                       orbit: bool = True, steps_per_beat: int = 40, progress=None,
                       **problem_options) -> ManeuverReport:
    """kind: yaw | hop | climb | saccade (ocp.maneuver.Maneuver.standard; size in rad or m
    overrides the default 90 deg or three wing lengths). n_beats None: minimum time.
    problem_options go to ocp.maneuver.ManeuverProblem (n_phase, torque_phases, max_tilt,
    max_turn_per_beat, ...).
    progress: called as progress(IPOPT iterations so far, None, what runs now), after every
    IPOPT iteration and at each stage. Raises ocp.trim.TrimError (no hover) or
    ocp.maneuver.ManeuverError (no maneuver)."""
    from ocp.trim import hover_trim, periodic_orbit

    def stage(note: str, problem=None):
        if progress is not None:
            progress(0 if problem is None else problem.iterations_run, None, note)

    ins = vs.Insect.preset(insect) if isinstance(insect, str) else insect
    stage("hover trim")
    tr = hover_trim(ins)
    problem = ManeuverProblem(ins, tr.u, tr.x, progress=progress, **problem_options)
    man = Maneuver.standard(kind, ins, size)
    if n_beats is None:
        res = minimum_time(problem, man, n_guess=n_guess or N_GUESS[kind])
    else:
        res = problem.solve(man, n_beats)
        stage("verification", problem)
        verify(problem, res)
    stage("periodic hover orbit of the full model", problem)
    orb = periodic_orbit(ins, tr, steps_per_beat=steps_per_beat) if orbit else None
    stage("open-loop playback on the full model", problem)
    pb = playback(problem, res, x0=None if orb is None else orb.x0,
                  u_hover_full=None if orb is None else orb.u, steps_per_beat=steps_per_beat)
    opts = {"n_phase": problem.n_phase, "torque_phases": problem.torque_phases,
            "degree": problem.degree, "max_tilt_rad": problem.max_tilt,
            "max_rate_rad_per_s": problem.max_rate, "size": size, "n_beats": n_beats}
    return ManeuverReport(insect=ins.name, kind=kind, trim=tr.to_dict(),
                          orbit=None if orb is None else {
                              "x0": orb.x0.tolist(), "u": orb.u.tolist(),
                              "periodicity_residual": orb.residual},
                          result=res, playback=pb, options=opts)


def _mm(v: float) -> str:
    return f"{v * 1e3:.3g} mm"


def _deg(v: float) -> str:
    return f"{math.degrees(v):.3g} deg"


def _deviation_text(d: dict) -> str:
    return (f"position {_mm(d['position_m'])}, attitude {_deg(d['attitude_rad'])}, "
            f"velocity {d['velocity_m_per_s'] * 1e3:.3g} mm/s, "
            f"rate {d['rate_rad_per_s']:.3g} rad/s")


def format_maneuver(report: ManeuverReport) -> str:
    r, pb = report.result, report.playback
    v = r.verification
    lim = r.torque_limit * 1e6
    lines = [f"{report.insect}: {r.maneuver.describe()}, hover to hover, "
             f"{'minimum time' if r.minimum_time and 'n_beats' in r.minimum_time else 'fixed time'}"
             f" (averaged model, control parameters held per wingbeat)"]
    lines.append(f"  wingbeats             {r.n_beats} ({r.duration * 1e3:.4g} ms at "
                 f"{r.frequency:g} Hz)")
    mt = r.minimum_time or {}
    if "n_beats" in mt:
        if mt["time_problem_converged"]:
            lines.append(f"  minimum time          T* = {mt['minimum_time_beats']:.3f} wingbeats "
                         f"({mt['control_intervals']} control intervals, free horizon); "
                         f"one wingbeat less: {mt['one_wingbeat_less']}")
        else:
            lines.append(f"  minimum time          the free-horizon problem did not converge "
                         f"(upper bound from it: {mt['time_upper_bound_beats']:.3g} wingbeats); "
                         f"{r.n_beats} is the fewest wingbeats with a solution found, one less: "
                         f"{mt['one_wingbeat_less']}")
    lines.append(f"  optimiser             {len(r.solves)} NLP(s), {r.iterations} IPOPT "
                 f"iterations, {r.solve_time:.3g} s; max constraint residual "
                 f"{r.residuals['max_violation']:.2g}")
    if v:
        lines.append(f"  inside the limits     peak input {v['max_peak_torque_ratio'] * lim:.3g} "
                     f"uN m over 256 phases per wingbeat (limit {lim:.3g}): "
                     f"{'yes' if v['inside_torque_limit'] else 'NO'}; stroke reach "
                     f"{_deg(v['max_stroke_rad'])} (limit {_deg(v['stroke_max_rad'])}); "
                     f"parameters in range: {'yes' if v['inside_parameter_bounds'] else 'NO'}")
        lines.append(f"  averaged re-simulated ({v['resimulation']}): end off by "
                     f"{_mm(v['resim_final_position_error_m'])}, "
                     f"{_deg(v['resim_final_attitude_error_rad'])}")
        lines.append(f"  body rotation         up to {v['max_body_rotation_per_beat_rad']:.3g} "
                     "rad per wingbeat")
    start = "the periodic hover orbit" if report.orbit else "the averaged hover state"
    lines.append(f"  full flapping model, open loop from {start} "
                 f"({pb.steps_per_beat} RK4 steps per wingbeat); its deviation from the "
                 "averaged prediction:")
    lines.append(f"    at the end           {_deviation_text(pb.final_deviation)}")
    lines.append(f"    last wingbeat mean   {_deviation_text(pb.final_beat_mean_deviation)}")
    over = pb.peak_torque_ratio_per_beat > 1.0
    if over.any():
        lines.append(f"    peak input           {pb.peak_torque_ratio * lim:.3g} uN m: OVER the "
                     f"{lim:.3g} uN m limit by {(pb.peak_torque_ratio - 1) * 100:.2g} % in "
                     f"{int(over.sum())} of {over.size} wingbeats (the full model needs more "
                     "input for these wing motions than the averaged one; a real thorax would "
                     "saturate there)")
    else:
        lines.append(f"    peak input           {pb.peak_torque_ratio * lim:.3g} uN m (limit "
                     f"{lim:.3g} uN m): inside")
    lines.append("  (hover is open-loop unstable; the averaged model's lateral modes are the "
                 "poor ones: docs/stability.md)")
    return "\n".join(lines)


def maneuver_figure(report: ManeuverReport) -> Figure:
    """Position and attitude of the averaged optimum (dashed) and the full-model playback
    (solid), and the per-wingbeat control parameters with the peak actuator input."""
    r, pb = report.result, report.playback
    t_ms = pb.t * 1e3
    fig = figure(9.5, 9.0)
    ax_p, ax_a, ax_z, ax_t = fig.subplots(4, 1, sharex=True)
    colors = ("tab:red", "tab:green", "tab:blue")
    for name, c in zip(("x", "y", "z"), colors, strict=True):
        ax_p.plot(t_ms, BODY.get(pb.x_full, name) * 1e3, color=c, lw=1.4, label=name)
        ax_p.plot(t_ms, BODY.get(pb.x_avg, name) * 1e3, color=c, lw=1.2, ls="--")
    for name, c in zip(("roll", "pitch", "yaw"), colors, strict=True):
        ax_a.plot(t_ms, np.degrees(BODY.get(pb.x_full, name)), color=c, lw=1.4, label=name)
        ax_a.plot(t_ms, np.degrees(BODY.get(pb.x_avg, name)), color=c, lw=1.2, ls="--")
    edges = r.t * 1e3
    pcolors = ("tab:purple", "tab:brown", "tab:olive", "tab:cyan")
    controls = control_layout()
    for name, c in zip(CONTROL_PARAMS, pcolors, strict=True):
        for wing, ls, lw in (("left", "-", 1.8), ("right", "--", 1.1)):
            vals = np.degrees(controls.get(r.z, f"{name}_{wing}"))
            # baseline=None: the steps alone, not closed down to zero at both ends
            ax_z.stairs(vals, edges, color=c, ls=ls, lw=lw, baseline=None,
                        label=name if wing == "left" else None)
    per_beat = np.array(r.verification.get("peak_torque_ratio_along_trajectory", r.torque_ratio))
    lim = r.torque_limit * 1e6
    ax_t.stairs(per_beat * lim, edges, color=LEFT, lw=1.6, baseline=None,
                label="averaged optimum\n(256 phases)")
    ax_t.stairs(pb.peak_torque_ratio_per_beat * lim, edges, color=RIGHT, lw=1.2,
                baseline=None, label=f"full model\n({pb.steps_per_beat} steps/beat)")
    ax_t.axhline(lim, color="k", lw=1.0, ls=":", label="torque limit")
    ax_p.set_ylabel("position (mm)\ninertial, z up")
    ax_a.set_ylabel("attitude (deg)\n+pitch = nose down")
    ax_z.set_ylabel("control\nparameters (deg)")
    ax_t.set_ylabel("peak actuator\ninput (uN m)")
    ax_t.set_xlabel("time (ms); controls change at wingbeat boundaries")
    ax_p.set_title("solid: full model, open loop; dashed: averaged optimum", fontsize="small",
                   loc="left")
    ax_z.set_title("solid: left wing; dashed: right wing", fontsize="small", loc="left")
    for ax in (ax_p, ax_a, ax_z, ax_t):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="x-small")
    fig.suptitle(f"{report.insect}: {r.maneuver.describe()} in {r.n_beats} wingbeats\n"
                 "averaged optimum and its open-loop playback on the full flapping model",
                 fontsize="medium")
    return fig
