"""Figures of a simulated run, drawn with matplotlib's Agg canvas.

The figures are built on `matplotlib.figure.Figure` with an explicit Agg canvas rather than through
pyplot, so drawing them neither needs a display nor changes the backend of a session that
imports this module. Each function returns the Figure; `analysis.io.save_figure` writes it.
"""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

LEFT, RIGHT = "tab:blue", "tab:orange"


def figure(height: float, width: float = 7.0) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def wingbeat_figure(result, species: str, n_beats: int = 2) -> Figure:
    """Reference Fig. 7 over the last `n_beats` wingbeats of a run: stroke (solid) and rotation
    (dashed) angles, then lift, then drag of both wings."""
    S = result.steps_per_beat
    n = min(n_beats, result.y.shape[0] // S)
    sl = slice(result.y.shape[0] - n * S, result.y.shape[0])
    t_ms = result.t[:-1][sl] * 1e3  # outputs are sampled at the start of each step
    o = {name: result.o(name)[sl] for name in
         ("stroke_l", "rotation_l", "stroke_r", "rotation_r", "lift_l", "lift_r",
          "drag_l", "drag_r")}
    fig = figure(7.0, 8.5)
    ax_q, ax_l, ax_d = fig.subplots(3, 1, sharex=True)
    # the right wing is drawn thinner on top, so that two coincident traces both stay visible
    for side, color, lw in (("l", LEFT, 2.6), ("r", RIGHT, 1.2)):
        wing = "left" if side == "l" else "right"
        ax_q.plot(t_ms, np.degrees(o[f"stroke_{side}"]), color=color, lw=lw,
                  label=f"stroke, {wing}")
        ax_q.plot(t_ms, np.degrees(o[f"rotation_{side}"]), color=color, lw=lw, ls="--",
                  label=f"rotation, {wing}")
        ax_l.plot(t_ms, o[f"lift_{side}"] * 1e3, color=color, lw=lw, label=f"{wing} wing")
        ax_d.plot(t_ms, o[f"drag_{side}"] * 1e3, color=color, lw=lw, label=f"{wing} wing")
    ax_q.set_ylabel("angle (deg)")
    ax_l.set_ylabel("lift (mN)")
    ax_d.set_ylabel("drag (mN)")
    ax_d.set_xlabel("time (ms); dotted: rear stroke reversal")
    beats = result.y.shape[0] // S
    starts = result.t[[(beats - n + k) * S for k in range(n + 1)]] * 1e3
    for ax in (ax_q, ax_l, ax_d):
        ax.grid(True, alpha=0.3)
        ax.axhline(0.0, color="0.5", lw=0.6)
        for t0 in starts:  # wingbeat boundaries: the rear stroke reversal, tau = 0
            ax.axvline(t0, color="0.4", lw=0.8, ls=":")
        # outside the axes, so the legend never hides a trace
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    ax_d.set_xlim(starts[0], starts[-1])
    fig.suptitle(f"{species}: wing angles and aerodynamic forces, wingbeats "
                 f"{beats - n + 1}-{beats} of {beats} at {result.frequency:g} Hz")
    return fig


def _rotation(roll, pitch, yaw) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), body to inertial, for arrays of angles: (n, 3, 3)."""
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))
    return np.stack([
        np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
        np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
        np.stack([-sp, cp * sr, cp * cr], -1)], -2)


def inertial_velocity(result) -> np.ndarray:
    """(n, 3) velocity in the inertial frame (m/s) from the body-frame velocity of a run."""
    R = _rotation(result.s("roll"), result.s("pitch"), result.s("yaw"))
    vb = np.stack([result.s(n) for n in ("vx", "vy", "vz")], -1)
    return np.einsum("nij,nj->ni", R, vb)


XYZ_COLORS = (("x", "tab:red"), ("y", "tab:green"), ("z", "tab:blue"))


def trajectory_figure(result, species: str) -> Figure:
    """The body over the whole run: horizontal position and the change of height (mm), each
    on its own scale (the height, ~100 mm, would flatten a drift of a few mm), the inertial
    velocity (mm/s) and the attitude (deg)."""
    t_ms = result.t * 1e3
    fig = figure(8.5)
    ax_p, ax_z, ax_v, ax_a = fig.subplots(4, 1, sharex=True)
    for name, color in XYZ_COLORS[:2]:
        ax_p.plot(t_ms, (result.s(name) - result.s(name)[0]) * 1e3, color=color,
                  label=f"{name} - {result.s(name)[0] * 1e3:.3g} mm")
    z = result.s("z")
    ax_z.plot(t_ms, (z - z[0]) * 1e3, color="tab:blue", label=f"z - {z[0] * 1e3:.4g} mm")
    v = inertial_velocity(result)
    for k, (name, color) in enumerate(XYZ_COLORS):
        ax_v.plot(t_ms, v[:, k] * 1e3, color=color, label=f"v{name}")
    for name, color in (("roll", "tab:red"), ("pitch", "tab:green"), ("yaw", "tab:blue")):
        ax_a.plot(t_ms, np.degrees(result.s(name)), color=color, label=name)
    ax_p.set_ylabel("horizontal\nposition (mm)\nfrom the start")
    ax_z.set_ylabel("height change\n(mm), z up")
    ax_v.set_ylabel("velocity (mm/s)\ninertial")
    ax_a.set_ylabel("attitude (deg)\n+pitch = nose down")
    ax_a.set_xlabel("time (ms)")
    for ax in (ax_p, ax_z, ax_v, ax_a):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    fig.suptitle(f"{species}: open-loop flight from rest, wing kinematics held fixed")
    return fig


def eigenvalue_figure(species: str, groups: dict[str, np.ndarray], floquet=None,
                      frequency: float | None = None) -> Figure:
    """Eigenvalues of the averaged model (one marker per subsystem) and, if given, the Floquet
    exponents log(mu)/T of the full periodic model, in the complex plane (1/s)."""
    fig = figure(5.0, 6.5)
    ax = fig.subplots()
    markers = iter("osd^v")
    for name, lam in groups.items():
        ax.plot(lam.real, lam.imag, next(markers), ms=8, mfc="none", label=f"averaged: {name}")
    if floquet is not None and frequency is not None:
        mu = np.asarray(floquet.multipliers)
        exps = np.log(mu.astype(complex)) * frequency
        ax.plot(exps.real, exps.imag, "x", color="k", ms=7, label="Floquet: log(mu)/T")
    ax.axvline(0.0, color="0.4", lw=0.8)
    ax.axhline(0.0, color="0.4", lw=0.8)
    ax.set_xlabel("real part (1/s); right of 0: unstable")
    ax.set_ylabel("imaginary part (rad/s)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    ax.set_title(f"{species}: modes of hover")
    return fig


def _scaled_name(name: str, scale: float) -> str:
    """A state's tick label with the scale its component was divided by."""
    if name.startswith("v"):
        return f"{name}\n/ {scale:.3g} m/s"
    if name.startswith("w"):
        return f"{name}\n/ {scale:.3g} 1/s"
    if name in ("x", "y", "z"):
        return f"{name}\n/ {scale * 1e3:.3g} mm"
    return f"{name}\n(rad)" if scale == 1.0 else f"{name}\n/ {scale:.3g}"


def mode_shapes_figure(species: str, modes: dict[str, list], states: dict[str, list],
                       scales: dict[str, np.ndarray], A: dict[str, np.ndarray]) -> Figure:
    """|eigenvector| of every mode in scaled units (velocities / (L f), rates / f, angles in
    rad; each tick says its scale), one panel per subsystem, each mode normalised to its
    largest component."""
    fig = figure(3.2 * len(modes) + 0.4, 7.5)
    axes = np.atleast_1d(fig.subplots(len(modes), 1))
    for ax, (name, ms) in zip(axes, modes.items(), strict=True):
        lam, vec = np.linalg.eig(A[name])
        names = states[name]
        width = 0.8 / max(len(ms), 1)
        for k, m in enumerate(ms):
            i = int(np.argmin(np.abs(lam - m.eigenvalue)))
            v = np.abs(vec[:, i]) / scales[name]
            v = v / v.max()
            label = f"{m.eigenvalue.real:.3g}{m.eigenvalue.imag:+.3g}j"
            ax.bar(np.arange(len(names)) + (k - (len(ms) - 1) / 2) * width, v, width,
                   label=label)
        ax.set_xticks(range(len(names)), [_scaled_name(n, float(c)) for n, c in
                                          zip(names, scales[name], strict=True)])
        ax.set_ylabel("|component| / largest,\nin scaled units")
        ax.set_title(f"{name} modes (eigenvalue, 1/s)", fontsize="medium")
        ax.legend(fontsize="x-small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(f"{species}: mode shapes at hover; scaled units: angles in rad, velocities "
                 "over L f, rates over f\n(L wing length, f wingbeat frequency)",
                 fontsize="medium")
    return fig


def bode_figure(title: str, bode, pairs: list[tuple[int, int]] | None = None,
                unit: tuple[float, str] = (1.0, "1 output unit per input unit"),
                inputs_note: str | None = None) -> Figure:
    """Magnitude (dB) and phase (deg) of selected (output, input) entries of a Bode. unit:
    (factor on the response, what 0 dB then is), e.g. (deg per uN m from rad per N m, "1 deg
    per uN m"). Curves are drawn wide under narrow, dashed ones, so that coinciding ones stay
    visible, and phases that coincide are said to."""
    n_out, n_in = bode.response.shape[1:]
    pairs = pairs or [(i, j) for i in range(n_out) for j in range(n_in)]
    fig = figure(6.5, 8.0)
    ax_m, ax_p = fig.subplots(2, 1, sharex=True)
    scale, ref = unit
    mag = 20 * np.log10(np.maximum(np.abs(bode.response) * scale, 1e-300))
    ph = bode.phase_deg()
    styles = [{"lw": 3.6, "alpha": 0.55}, {"lw": 2.2, "ls": "--"}, {"lw": 1.4, "ls": "-."},
              {"lw": 1.0, "ls": ":"}]
    for k, (i, j) in enumerate(pairs):
        label = f"{bode.inputs[j]} -> {bode.outputs[i]}"
        st = styles[k % len(styles)]
        ax_m.semilogx(bode.freqs_hz, mag[:, i, j], label=label, **st)
        ax_p.semilogx(bode.freqs_hz, ph[:, i, j], label=label, **st)
    phases = np.array([ph[:, i, j] for i, j in pairs])
    if len(pairs) > 1 and np.ptp(phases, axis=0).max() < 1.0:
        ax_p.set_title("the phases of all pairs coincide (within 1 deg)", fontsize="small",
                       loc="left")
    ax_m.set_ylabel("magnitude (dB)")
    ax_m.set_title(f"magnitude in dB re {ref} (0 dB)", fontsize="small", loc="left")
    ax_p.set_ylabel("phase (deg)")
    ax_p.set_xlabel("frequency (Hz)")
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize="x-small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.suptitle(title + ("" if inputs_note is None else "\n" + inputs_note),
                 fontsize="medium")
    return fig


def beat_mean(t: np.ndarray, x: np.ndarray, period: float) -> np.ndarray:
    """The mean of x over the wingbeat before each time (trapezoids on the samples; NaN for
    the first wingbeat, which has no full wingbeat before it): what a beat-averaging sensor
    such as the halteres' demodulation can at best report."""
    c = np.concatenate([[0.0], np.cumsum(0.5 * (x[1:] + x[:-1]) * np.diff(t))])
    out = np.full(x.shape, np.nan)
    ok = t >= t[0] + period * (1 - 1e-9)
    back = np.interp(t[ok] - period, t, c)
    out[ok] = (c[ok] - back) / period
    return out


TRUTH = {"lw": 3.0, "alpha": 0.35}  # the truth: a wide pale line under the reading


def _ocelli_panel(ax, result, s, environment):
    from vifs_sym.sensors.ocelli import ocelli_gain

    sky = None if environment is None else environment.sky
    k = ocelli_gain(s, sky, result.x[0, :3])  # reading per rad of roll (or pitch) at upright
    t_y, t_x = result.t[:-1] * 1e3, result.t * 1e3
    for out, state, color in (("y1", "roll", "tab:red"), ("y2", "pitch", "tab:green")):
        ax.plot(t_y, np.degrees(result.o(f"{s.name}_{out}") / k), color=color, lw=1.3,
                label=f"{out} / k_o ({state} estimate)")
        ax.plot(t_x, np.degrees(result.s(state)), color=color, **TRUTH, label=f"true {state}")
    ax.set_ylabel("ocelli (deg)")
    ax.set_title(f"ocelli: y1, y2 over their small-angle gain k_o = {k:.3g} per rad "
                 "(+pitch = nose down)", fontsize="small", loc="left")


def _compass_panel(ax, result, s, environment):
    from vifs_sym.sensors.compass import compass_gain

    k = compass_gain(s, None if environment is None else environment.magnetic)
    heading = np.degrees(np.arcsin(np.clip(result.o(s.name) / k, -1.0, 1.0)))
    yaw = np.degrees(result.s("yaw"))
    ax.plot(result.t[:-1] * 1e3, heading, color="tab:blue", lw=1.3,
            label="arcsin(y_c / k_c) (heading estimate)")
    ax.plot(result.t * 1e3, yaw, color="tab:blue", **TRUTH, label="true yaw")
    lo, hi = min(heading.min(), yaw.min()), max(heading.max(), yaw.max())
    if hi - lo < 2.0:  # a straight flight: show it on a scale of heading errors that matter
        mid = 0.5 * (hi + lo)
        ax.set_ylim(mid - 1.0, mid + 1.0)
    ax.set_ylabel("compass (deg)")
    ax.set_title(f"magnetic compass: y_c = k_c sin(heading), k_c = {k:.3g}; axis at least "
                 "+-1 deg", fontsize="small", loc="left")


def _halteres_panel(ax, result, s):
    """Beat-averaged readings against the beat-averaged truth, the pitch-rate bias calibrated
    out as the controller does (docs/design-notes.md): the halteres demodulate over one
    wingbeat, so the instantaneous rate, which ripples within a beat, is not what they see."""
    S, period = result.steps_per_beat, 1.0 / result.frequency
    t_y = result.t[:-1]
    n_beats = t_y.size // S
    calib = slice(S, 2 * S) if n_beats >= 2 else slice(0, t_y.size)
    for name, state, color in (("haltere_wx", "wx", "tab:red"), ("haltere_wy", "wy", "tab:green"),
                               ("haltere_wz", "wz", "tab:blue")):
        truth = beat_mean(result.t, result.s(state), period)
        reading = result.o(name)
        # the reading's offset from the truth over wingbeat 2 (the filter has settled, the body
        # is still near hover): the hover calibration of rate_bias
        bias = float(np.nanmean(reading[calib] - truth[:-1][calib])) if n_beats >= 2 else 0.0
        shown = np.where(t_y >= t_y[0] + period * (1 - 1e-9), reading - bias, np.nan)
        ax.plot(t_y * 1e3, shown, color=color, lw=1.3, label=f"{name} - ({bias:+.2f}) (bias)")
        ax.plot(result.t * 1e3, truth, color=color, **TRUTH,
                label=f"true {state}, mean over the last wingbeat")
    ax.set_ylabel("halteres (rad/s)")
    ax.set_title("halteres: rates against the true rates averaged over one wingbeat, bias "
                 "calibrated over wingbeat 2\n(the first wingbeat, the filters' start, not "
                 "drawn); body frame", fontsize="small", loc="left")


def sensors_figure(result, species: str, sensors, environment=None) -> Figure:
    """Every sensor's outputs over the run, one panel per sensor, against the body quantity
    each estimates in the same units (a wide pale line): ocelli as roll and pitch through
    their gain, the compass as a heading, the halteres beat-averaged against the beat-averaged
    true rates with their bias calibrated out; other sensors as they read. environment: the model's
    (its sky and magnetic field set the gains; default the standard ones)."""
    t_ms = result.t[:-1] * 1e3
    fig = figure(2.6 * len(sensors) + 0.6, 9.0)
    axes = np.atleast_1d(fig.subplots(len(sensors), 1, sharex=True))
    for ax, s in zip(axes, sensors, strict=True):
        kind = type(s).__name__
        if kind == "Ocelli":
            _ocelli_panel(ax, result, s, environment)
        elif kind == "Compass":
            _compass_panel(ax, result, s, environment)
        elif kind == "HalteresSensor":
            _halteres_panel(ax, result, s)
        elif kind == "OpticFlow":
            labels = {f"{s.name}": "EMD sum y_f (Eq. 27)",
                      f"{s.name}_leaky": "leaky-integrated y_f"}
            for n in s.primary_outputs():
                ax.plot(t_ms, result.o(n), lw=1.2, label=labels.get(n, n))
            ax.set_ylabel("optic flow\n(luminance^2)")
            ax.set_title("optic flow (ventral Reichardt array): not a velocity sensor; "
                         "answers texture motion", fontsize="small", loc="left")
        else:
            truth = s.estimated_states()
            for n in s.primary_outputs():
                line, = ax.plot(t_ms, result.o(n), lw=1.2, label=n)
                if n in truth:
                    ax.plot(result.t * 1e3, result.s(truth[n]), **TRUTH,
                            color=line.get_color(), label=f"true {truth[n]}")
            ax.set_ylabel(s.name)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="x-small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    axes[-1].set_xlabel("time (ms)")
    fig.suptitle(f"{species}: sensor outputs in open-loop flight (thin) against the truth "
                 "(wide, pale)")
    return fig


def power_curve_figure(species: str, points, torque_limited: bool) -> Figure:
    """Aerodynamic and actuator power (W/kg of body) and the body pitch over airspeed, of the
    forward-flight trims (ocp.trim.power_curve); speeds without a trim are marked on the axis."""
    fig = figure(5.0)
    ax, ax2 = fig.subplots(2, 1, sharex=True)
    ok = [p for p in points if p.trim is not None]
    speed = np.array([p.speed for p in ok])
    for key, label in (("aero_power", "aerodynamic"), ("actuator_power", "actuator input")):
        ax.plot(speed, [getattr(p.trim, key) / p.trim.mass for p in ok], "o-", label=label)
    failed = [p.speed for p in points if p.trim is None]
    if failed:
        ax.plot(failed, np.zeros(len(failed)), "x", color="tab:red", label="no trim")
    ax.set_ylabel("power (W/kg of body)")
    ax.set_ylim(bottom=0)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(f"{species}: level forward flight, least actuator power"
                 + ("" if torque_limited else " (thorax input unbounded)"), fontsize=10)
    from vifs_sym.body import BODY

    # the sign of the printed table and of the whole model: + is nose down
    ax2.plot(speed, [np.degrees(BODY.get(p.trim.x, "pitch")) for p in ok], "o-",
             color="tab:green")
    ax2.axhline(0.0, color="0.5", lw=0.8)
    ax2.set_ylabel("body pitch (deg)\n+ = nose down")
    ax2.set_xlabel("airspeed (m/s)")
    for a in (ax, ax2):
        a.grid(alpha=0.3)
    return fig
