"""`vifs fly` for people: the summary as text, and the figures of a closed-loop flight.

Figures (matplotlib Agg canvas, like analysis.plots):
- flight.png: roll, pitch and yaw, and position, over time (every integrator step, with the
  wingbeat boundaries the recovery is judged at), the tolerances shaded;
- path.png: the 3-D path of the centre of mass, start and set point marked, equal scales;
- commands.png: the commanded control axes per wingbeat, and the actuator torques against the
  limit as each wingbeat's largest and smallest value (commanded by the generator, and
  applied after the thorax's saturation);
- estimates.png: the Kalman filter's estimates against the truth (wingbeat boundaries; the
  estimate is the prediction the command used).
"""

from __future__ import annotations

import math

import numpy as np

from ocp.design import AXES
from ocp.exact_plan import sqp_outcome
from vifs_sym.body import BODY

from .closed_loop import ATTITUDE_TOL, POSITION_TOL, STATE_SI, VELOCITY_TOL, FlightResult
from .controllers import CONTROLLERS
from .plots import LEFT, RIGHT, figure


def _signed(v: float, fmt: str = "+g") -> str:
    """v with its sign, but never "-0": a value that rounds to zero reads +0."""
    text = f"{v:{fmt}}"
    return text.replace("-", "+", 1) if float(text) == 0 else text


def _when(t: float | None, tracking: bool) -> str:
    """When a tolerance was reached for good: 'after 453 ms', 'from the start' where it held
    at every wingbeat boundary, 'not by the end'."""
    if t is None:
        return "not by the end"
    if t == 0:
        return "throughout" if tracking else "from the start"
    return f"after {t * 1e3:.0f} ms"


# how a mismatch's names read (closed_loop.MISMATCH_KEYS: relative changes)
_MISMATCH_LABELS = {"mass": "mass", "inertia": "inertia",
                    "quality_factor": "thorax quality factor", "resonance": "thorax resonance"}


def _mismatch_text(mismatch: dict) -> str:
    return ", ".join(f"{_MISMATCH_LABELS.get(k, k)} {_signed(v * 100, '+.3g')} %"
                     for k, v in mismatch.items())


def _recovered_line(s: dict, sc, T: float) -> str:
    """Whether it recovered, what that means, and where the position was left out of it."""
    tracking = "plan" in s
    criteria = (f"attitude < {math.degrees(ATTITUDE_TOL):g} deg and velocity < "
                f"{VELOCITY_TOL * 100:g} cm/s " + ("of the plan " if tracking else "")
                + "at every wingbeat boundary to the end")
    label = "on the plan" if tracking else "recovered"
    rec = s["recovery_time_s"]
    if rec is None:
        return f"{label}: no ({criteria}: not reached)"
    when = _when(rec, tracking) + (f" ({rec / T:.0f} wingbeats)" if rec > 0 else "")
    line = f"{label}: yes, {when}: {criteria}"
    off = s["final_position_error_m"]
    if off > POSITION_TOL:
        line += (f"; the position is not part of it ({off * 1e3:.1f} mm off at the end"
                 + (": nothing onboard measures it)" if sc.feedback == "onboard" else ")"))
    return line


def _why_not(s: dict, sc) -> list[str]:
    """Where the attitude came back but the velocity did not: which component, and why."""
    if s["recovered"] or s["attitude_recovery_time_s"] is None:
        return []
    dv = s["final_velocity_deviation_m_s"]
    worst = max(dv, key=lambda k: abs(dv[k]))
    line = (f"  the velocity is {s['final_velocity_error_m_s'] * 100:.2f} cm/s off at the end, "
            f"mostly {worst} ({dv[worst] * 100:+.2f} cm/s)")
    if sc.feedback == "onboard" and worst == "vz":
        line += ": nothing onboard measures vertical speed, and the heave mode is barely damped"
    return [line]


def _tracking_lines(s: dict) -> list[str]:
    """The report's lines on tracking a planned maneuver (closed_loop.tracking_errors)."""
    t, plan = s["tracking"], s["plan"]
    lost = plan["projection_lost"]
    pc, fc = t["planned_change"], t["flown_change"]
    change = ", ".join(f"{k[1:-2] if k != 'dyaw_rad' else 'yaw'} "
                       + (f"{math.degrees(fc[k]):+.1f}/{math.degrees(pc[k]):+.1f} deg"
                          if k == "dyaw_rad" else f"{fc[k] * 1e3:+.2f}/{pc[k] * 1e3:+.2f} mm")
                       for k in pc if abs(pc[k]) > 1e-9 or abs(fc[k]) > (
                           math.radians(0.1) if k == "dyaw_rad" else 1e-4))
    out = [f"tracking      {plan['kind']} plan of {plan['n_beats']} wingbeats: position RMS "
           f"{t['position_rms_m'] * 1e3:.2f} mm, max {t['position_max_m'] * 1e3:.2f} mm; "
           f"attitude RMS {t['attitude_rms_deg']:.2f} deg, max {t['attitude_max_deg']:.2f} deg "
           "(against the plan, at the wingbeat boundaries)",
           f"              flown/planned: {change or 'no change'}"]
    if lost.get("max_rad"):
        name, worst = max(lost["max_rad"].items(), key=lambda kv: kv[1])
        acc = lost.get("acceleration_max", {})
        out.append(f"              the plan projected onto the 6 control axes "
                   f"({lost.get('projection', 'parameters')}): its parameters off the plan's "
                   f"by up to {math.degrees(worst):.2f} deg ({name})"
                   + (f", its accelerations by up to {acc['linear_m_s2']:.3g} m/s2 and "
                      f"{acc['angular_rad_s2']:.3g} rad/s2" if acc else ""))
    if plan.get("model") == "exact" and plan.get("check"):
        st, sim = plan["solve"], plan["check"]["simulator"]
        how = sqp_outcome(st["converged"], st["stationary"])
        out.append(f"              the plan solved on the exact one-wingbeat map near the "
                   f"planner's ({plan['n_plan']} + {plan['n_beats'] - plan['n_plan']} hover "
                   f"wingbeats, {plan['check']['solve_s']:.1f} s, SQP {how}): flown open loop "
                   f"it ends {sim['end']['position_m'] * 1e3:.2g} mm from the planned end, "
                   f"peak torque {sim['peak_torque_Nm'] * 1e6:.2f} of "
                   f"{sim['torque_limit_Nm'] * 1e6:g} uN m")
        need = plan["torque_margin"] + st["slack_max"]
        if need > 1 or sim["peak_torque_Nm"] > sim["torque_limit_Nm"]:
            out.append(f"              WARNING: this plan needs up to {need * 100:.0f} % of "
                       f"the torque limit (its rows allow {plan['torque_margin'] * 100:.0f} "
                       "%): not flyable inside the limit in these wingbeats (try more: "
                       "--maneuver-beats)")
        elif st["slack_max"] > 0:
            out.append(f"              note: this plan needs up to {need * 100:.0f} % of the "
                       f"torque limit, more than its rows' {plan['torque_margin'] * 100:.0f} "
                       "%: inside the limit, with little left for feedback (more wingbeats "
                       "leave more: --maneuver-beats)")
    return out


def format_flight(r: FlightResult) -> str:
    s, sc = r.summary, r.scenario
    T = r.design.period
    start = ", ".join(f"{k} {_signed(math.degrees(v))} deg" if k in ("roll", "pitch", "yaw")
                      else f"{k} {_signed(v * 1e3)} mm" if k in ("x", "y", "z")
                      else f"{k} {_signed(v)}" for k, v in sc.start.items()) or "on the orbit"
    lines = [
        f"{r.insect}: closed-loop "
        + (f"tracking of a planned {s['plan']['kind']}" if "plan" in s else "hover recovery")
        + f", {CONTROLLERS[sc.controller].label} designed on the "
        f"{'one-wingbeat map' if sc.design == 'wingbeat' else 'averaged model'}, feedback "
        f"{sc.feedback}",
        f"full flapping model with actuators and the wing-trajectory generator, "
        f"{sc.steps_per_beat} RK4 steps per wingbeat; start: {start}"
        + (f"; gust {sc.gust.speed:g} m/s" if sc.gust else "")
        + (f"; mismatch: {_mismatch_text(sc.mismatch)}" if sc.mismatch else ""),
        "",
    ]
    if r.diverged:
        lines += [f"DIVERGED after {s['beats']} wingbeats: {r.diverged}", ""]
    tracking = "plan" in s
    lines += [
        _recovered_line(s, sc, T),
        *_why_not(s, sc),
        f"attitude alone within {math.degrees(ATTITUDE_TOL):g} deg: "
        f"{_when(s['attitude_recovery_time_s'], tracking)}"
        + ("" if tracking else " (flies: about 30 ms)"),
        f"position within {POSITION_TOL * 1e3:g} mm of the "
        + ("plan" if tracking else "set point") + ": "
        f"{_when(s['position_recovery_time_s'], tracking)}"
        + (" (nothing onboard measures position)" if sc.feedback == "onboard" else ""),
        f"final error   attitude {s['final_attitude_error_deg']:.2f} deg, velocity "
        f"{s['final_velocity_error_m_s'] * 100:.2f} cm/s, position "
        f"{s['final_position_error_m'] * 1e3:.2f} mm",
        f"peak error    attitude {s['peak_attitude_error_deg']:.2f} deg, velocity "
        f"{s['peak_velocity_error_m_s'] * 100:.2f} cm/s, position "
        f"{s['peak_position_error_m'] * 1e3:.2f} mm",
        f"torque        peak commanded {s['peak_torque_commanded_Nm'] * 1e6:.3g} uN m of "
        f"{s['torque_limit_Nm'] * 1e6:g} (applied {s['peak_torque_applied_Nm'] * 1e6:.3g}); "
        f"saturated {s['saturated_time_s'] * 1e3:.1f} ms; {s['clipped_commands']} commands "
        "clipped to the kinematic ranges",
        f"power         mean actuator power {s['mean_power_W'] * 1e3:.3g} mW",
    ]
    if "tracking" in s:
        lines += _tracking_lines(s)
    if s["estimation_rms"]:
        e = s["estimation_rms"]
        shown = {"rad": (math.degrees(1), ".2f", "deg"), "m_s": (100, ".2f", "cm/s"),
                 "rad_s": (1, ".3f", "rad/s"), "m": (1e3, ".2f", "mm")}
        parts = [f"{n} {e[f'{n}_{u}'] * k:{fmt}} {unit}"
                 for u, (k, fmt, unit) in shown.items()
                 for n, unit_of_n in STATE_SI.items() if unit_of_n == u and f"{n}_{u}" in e]
        lines.append("estimation    RMS error " + ", ".join(parts))
    med, p99 = s["controller_median_s"], s["controller_p99_s"]
    if med is None or not math.isfinite(med):  # the compiled loop: inside the C, not timed
        ctl = "controller    compiled into the loop with its filter (not timed apart)"
    else:
        ctl = (f"controller    median {med * 1e6:.0f} us, 99th percentile {p99 * 1e6:.0f} us "
               "a wingbeat")
    if "mpc_iterations_median" in s:
        qp = CONTROLLERS[sc.controller].solver
        ctl += f" ({qp} median {s['mpc_iterations_median']:.0f} iterations)"
    lines += [ctl, f"speed         {s['real_time_factor']:.1f}x real time "
                   f"({s['wall_s']:.2f} s for {s['simulated_s']:.2f} s)"]
    return "\n".join(lines)


def flight_figure(r: FlightResult):
    lg, T = r.log, r.design.period
    fig = figure(7.0, 8.5)
    ax_a, ax_p = fig.subplots(2, 1, sharex=True)
    t = lg.t_fine * 1e3
    orbit = r.design.x_orbit
    names = ("roll", "pitch", "yaw")
    for n, c in zip(names, (LEFT, RIGHT, "tab:green"), strict=True):
        ax_a.plot(t, np.degrees(lg.x_fine[:, BODY.index(n)]), color=c, lw=0.8, label=n)
        ax_a.plot(lg.t * 1e3, np.degrees(lg.x[:, lg.state_names.index(n)]), "o", ms=2, color=c)
    ax_a.axhspan(-math.degrees(ATTITUDE_TOL), math.degrees(ATTITUDE_TOL), color="0.9",
                 label=f"roll, pitch within {math.degrees(ATTITUDE_TOL):g} deg\n(recovered: "
                       f"and velocity\n< {VELOCITY_TOL * 100:g} cm/s to the end)")
    ax_a.set_ylabel("attitude (deg)\n+pitch = nose down")
    for n, c in zip(("x", "y", "z"), (LEFT, RIGHT, "tab:green"), strict=True):
        ax_p.plot(t, (lg.x_fine[:, BODY.index(n)] - orbit[lg.state_names.index(n)]) * 1e3,
                  color=c, lw=0.8,
                  label=f"{n} - set point")
    ax_p.axhspan(-POSITION_TOL * 1e3, POSITION_TOL * 1e3, color="0.9",
                 label=f"within {POSITION_TOL * 1e3:g} mm")
    ax_p.set_ylabel("position (mm)")
    ax_p.set_xlabel("time (ms); dots: wingbeat boundaries, where recovery is judged")
    for ax in (ax_a, ax_p):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    fig.suptitle(f"{r.insect}: {CONTROLLERS[r.scenario.controller].label}, feedback "
                 f"{r.scenario.feedback}, {len(lg.v)} wingbeats of {T * 1e3:.2f} ms")
    return fig


def path_figure(r: FlightResult):
    lg = r.log
    fig = figure(6.0, 7.0)
    ax = fig.add_subplot(projection="3d")
    P = lg.x_fine[:, BODY.indices("position")] * 1e3
    ax.plot(P[:, 0], P[:, 1], P[:, 2], lw=0.8, color=LEFT)
    ax.scatter(*P[0], color="tab:red", label="start")
    ref = r.design.model.state.get(r.design.x_orbit, "position") * 1e3
    ax.scatter(*ref, color="k", marker="x", label="set point")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.legend(fontsize="small")
    ax.set_aspect("equal")  # a mm is a mm along every axis
    sc = r.scenario
    ax.set_title(f"{r.insect}: path of the centre of mass\n"
                 f"{CONTROLLERS[sc.controller].label}, feedback "
                 f"{sc.feedback} (equal scales)", fontsize="medium")
    return fig


def commands_figure(r: FlightResult):
    lg, T = r.log, r.design.period
    fig = figure(7.5, 8.5)
    ax_v, ax_t = fig.subplots(2, 1, sharex=True)
    tb = (np.arange(len(lg.v)) + 0.5) * T * 1e3
    for j, a in enumerate(AXES):
        ax_v.step(tb, np.degrees(lg.v[:, j]), where="mid", lw=1.0, label=a.replace("_", " "))
    ax_v.set_ylabel("control axis (deg)\nfrom the hover orbit")
    lim = r.summary["torque_limit_Nm"] * 1e6
    labels = ("stroke, left", "rotation, left", "stroke, right", "rotation, right")
    colors = (LEFT, "tab:cyan", RIGHT, "tab:red")
    # a wingbeat's torque swings between its extremes: 150 wingbeats of waveforms drawn in
    # full are one solid band, so each wingbeat shows as its largest and smallest value
    beats = len(lg.v)
    per_beat = lg.applied_fine[:beats * (len(lg.applied_fine) // beats)].reshape(
        beats, -1, 4) * 1e6
    commanded = lg.torque_fine[:per_beat.shape[0] * per_beat.shape[1]].reshape(
        per_beat.shape) * 1e6
    for c in range(4):
        for k, env in enumerate((per_beat[:, :, c].max(axis=1), per_beat[:, :, c].min(axis=1))):
            ax_t.step(tb, env, where="mid", lw=1.0, color=colors[c],
                      label=labels[c] if k == 0 else None)
        for env in (commanded[:, :, c].max(axis=1), commanded[:, :, c].min(axis=1)):
            ax_t.step(tb, env, where="mid", lw=0.6, ls=":", color=colors[c])
    for sign in (1, -1):
        ax_t.axhline(sign * lim, color="k", ls="--", lw=0.8)
    top = 1.12 * max(lim, np.abs(per_beat).max(), np.abs(commanded).max())
    ax_t.set_ylim(-top, top)  # the limit lines inside the frame
    ax_t.set_ylabel("actuator input (uN m): each wingbeat's\nlargest and smallest value; "
                    "dotted: commanded")
    ax_t.set_xlabel(f"time (ms); dashed: the {lim:g} uN m limit")
    for ax in (ax_v, ax_t):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    fig.suptitle(f"{r.insect}: commanded kinematics and actuator torques")
    return fig


def estimates_figure(r: FlightResult):
    lg = r.log
    names = [n for n in ("roll", "pitch", "yaw", "vx", "vy", "vz", "wx", "wy", "wz")
             if n in lg.estimate_names]
    fig = figure(8.0, 8.5)
    axes = fig.subplots(3, 3, sharex=True).ravel()
    t = lg.t[:-1] * 1e3
    for ax, n in zip(axes, names, strict=False):
        i = lg.estimate_names.index(n)
        k, unit = ((180 / math.pi, "deg") if n in ("roll", "pitch", "yaw") else
                   (100.0, "cm/s") if n.startswith("v") else (1.0, "rad/s"))
        ax.plot(t, lg.truth[:, i] * k, color="k", lw=1.0, label="truth")
        ax.plot(t, lg.estimate[:, i] * k, color=RIGHT, lw=1.0, ls="--", label="estimate")
        ax.set_title(f"{n} ({unit})", fontsize="small")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize="x-small")
    for ax in axes[6:]:
        ax.set_xlabel("time (ms)")
    fig.suptitle(f"{r.insect}: Kalman filter estimates against the truth (deviations from the "
                 "orbit at the wingbeat boundaries)", fontsize="medium")
    return fig
