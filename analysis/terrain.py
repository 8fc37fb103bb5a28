"""Terrain following by optic flow: the reference's Fig. 17 scenario (Sec. VII D).

Two ways to fly it:

- `run_terrain_flapping` (what `vifs terrain` does): the full flapping model with its actuators
  and the optic flow sensor in the compiled integrator, under an LQR on the exact one-wingbeat
  map that tracks the forward speed and the climb rate the rule below commands (see its
  docstring);
- `run_terrain`: a GUIDED (kinematic) body, its forward speed constant, its attitude level, its
  height following the commanded climb rate through a first-order response,

      x' = V,     z' = w,     tau_climb w' = w_cmd - w,

  which tests the sensor and the rule alone, on a body that does what a working controller
  makes the real one do (`vifs terrain --guided`).

The optic-flow sensor (vifs_sym.sensors.optic_flow, an array of Reichardt EMDs looking forward and
60 deg down, Eq. 25-27) sees the textured ground from the guided body's pose; its filter states are
integrated with the body's by RK4. The rule of the text, decided once per wingbeat (the control
rate of the loop) from the leaky accumulated flow signal:

    flow > upper threshold -> w_cmd = +climb_rate;  flow < lower -> w_cmd = -climb_rate;
    in between keep the last command (hysteresis; level flight until the first crossing).

Each wingbeat is one call of an RK4 mapaccum (C-compiled, or CasADi's VM), the rule runs in Python
between calls; the command is held over the beat. The rule is engaged after `t_engage`, once the
filters have settled (the high-pass of Eq. 25 needs a few tau_H).

Thresholds. By default they are calibrated rather than guessed: the mean leaky flow measured in
level flight over the same texture without the bump at the two heights of `band` (the upper
threshold at the lower height). This only works where the flow falls with height. A Reichardt
detector is not a velocity sensor: over a texture of fixed physical wavelengths lambda the
temporal frequency is V / lambda whatever the height, and the height only changes the angular
wavelength lambda sin^2(theta) / h. The flow falls with height only while the texture's angular
wavelengths are below ~5-7 inter-receptor angles; closer to the ground it falls again (about 6 cm
for the defaults here: the flow peaks at h ~ 6 cm, is about half of that at 12 cm, and near zero
at 18 cm). Below that height the rule would steer the insect into the ground, so the height band
and the bump are chosen to keep the clearance above it, and the calibration refuses a band where
the flow does not fall with height.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import casadi as ca
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from vifs_sym.environment import Bump, Environment, Ground
from vifs_sym.integrators import compile_function, explicit_rk_step
from vifs_sym.model import PARAMS, nominal_params
from vifs_sym.params import Insect
from vifs_sym.sensors.base import SensorContext
from vifs_sym.sensors.optic_flow import OpticFlow, OpticFlowParams

DEFAULT_BUMP = Bump(x=0.2, height=0.04, width=0.08)


def default_ground(bumps: tuple[Bump, ...] = (DEFAULT_BUMP,)) -> Ground:
    """Flat ground at z = 0 with a ridge across the path and stripes across the path (a 1-D
    texture of 6 gratings, wavelengths 5-20 mm): fine enough for 2 deg receptors at 6-18 cm
    height. Few gratings: the slow beats between neighbouring wavelengths are what makes the
    array sum ripple, and they grow as the gratings crowd together."""
    return Ground(level=0.0, bumps=tuple(bumps), contrast=0.5, n_gratings=6,
                  shortest_wavelength=5e-3, longest_wavelength=20e-3, texture_1d=True, seed=1)


def default_sensor_params() -> OpticFlowParams:
    """The sensor's fly defaults, with a 0.1 s leak to smooth the ripple of the array sum."""
    return OpticFlowParams(tau_leak=0.1)


@dataclass
class TerrainResult:
    """A terrain-following run: arrays sampled at the start of every wingbeat (t[i]; the
    clearance, and so min_clearance, too), plus the flow signals at every integration step
    (t_fine). command[i] is the climb rate commanded over the wingbeat starting at t[i]."""

    t: np.ndarray
    x: np.ndarray
    height: np.ndarray  # insect z (m)
    ground: np.ndarray  # ground height under the insect (m)
    clearance: np.ndarray  # height - ground
    flow: np.ndarray  # leaky accumulated flow, the thresholded signal
    command: np.ndarray  # commanded climb rate over the following wingbeat (m/s)
    t_fine: np.ndarray
    flow_fine: np.ndarray  # leaky flow, every step
    flow_raw_fine: np.ndarray  # y_f (Eq. 27), every step
    upper: float
    lower: float
    speed: float
    crashed: bool
    meta: dict = field(default_factory=dict)
    x_fine: np.ndarray | None = None  # x at t_fine (None: the guided body's x0 + V t)
    flapping: bool = False  # flown by the flapping model under the controller

    @property
    def min_clearance(self) -> float:
        return float(np.min(self.clearance))

    def to_dict(self) -> dict:
        return {
            "guided_body": not self.flapping,
            "note": ("the full flapping model with actuators under the LQR, the optic flow "
                     "setting the climb rate" if self.flapping else
                     "kinematic guided body (constant speed, level attitude, first-order climb "
                     "rate), not the flapping model"),
            "speed_m_s": self.speed,
            "upper_threshold": self.upper,
            "lower_threshold": self.lower,
            "min_clearance_m": self.min_clearance,
            "crashed": self.crashed,
            "meta": self.meta,
            "time_s": self.t.tolist(),
            "x_m": self.x.tolist(),
            "height_m": self.height.tolist(),
            "ground_m": self.ground.tolist(),
            "clearance_m": self.clearance.tolist(),
            "flow": self.flow.tolist(),
            "command_m_s": self.command.tolist(),
        }


def guided_body_function(sensor: OpticFlow, environment: Environment,
                         insect: Insect) -> ca.Function:
    """(X, u, p, t) -> (X', y): X = [x, z, w, sensor states], u = [w_cmd, V, tau_climb], p the
    flight model's parameters (only the sensor could use them), y the sensor outputs."""
    ns = len(sensor.state_names())
    X = ca.SX.sym("X", 3 + ns)
    u = ca.SX.sym("u", 3)
    names = [n for _, block in PARAMS for n in block]
    p = ca.SX.sym("p", len(names))
    t = ca.SX.sym("t")
    P = {n: p[i] for i, n in enumerate(names)}
    xb, z, w = X[0], X[1], X[2]
    w_cmd, V, tau_c = u[0], u[1], u[2]
    w_dot = (w_cmd - w) / tau_c
    zero = ca.SX(0)
    pos = ca.vertcat(xb, zero, z)
    R = ca.SX.eye(3)  # level attitude
    v_b = ca.vertcat(V, zero, w)
    a_b = ca.vertcat(zero, zero, w_dot)
    x_body = ca.vertcat(pos, ca.SX.zeros(3), v_b, ca.SX.zeros(3))
    xdot_body = ca.vertcat(V, zero, w, ca.SX.zeros(3), a_b, ca.SX.zeros(3))
    ctx = SensorContext.of_body(t, x_body, xdot_body, P, environment, X[3:], insect, R=R)
    xs_dot, ys = sensor.equations(ctx)
    return ca.Function("guided_body", [X, u, p, t], [ca.vertcat(V, w, w_dot, xs_dot), ys],
                       ["X", "u", "p", "t"], ["Xdot", "y"])


class _Beat:
    """One wingbeat of `steps` RK4 steps: (X0, u, p, t (1 x steps), h) -> (X (n x steps),
    y (ny x steps)), y sampled at the start of each step."""

    def __init__(self, f: ca.Function, steps: int, compiled: bool):
        args = f.sx_in()
        dyn = ca.Function("dyn", args, [f(*args)[0]])
        step = explicit_rk_step(dyn, "rk4")
        X, u, p, t, h = step.sx_in()
        one = ca.Function("guided_step", [X, u, p, t, h],
                          [step(X, u, p, t, h), f(X, u, p, t)[1]])
        beat = one.mapaccum(f"guided_beat_{steps}", steps)
        self.fn = compile_function(beat) if compiled else beat
        self.compiled = compiled and self.fn is not beat
        self.steps = steps


def _level_flow(beat: _Beat, sensor: OpticFlow, env: Environment, p, height: float,
                speed: float, h: float, duration: float, settle: float) -> float:
    """Mean leaky flow in level flight at a fixed height."""
    X = np.concatenate([[0.0, height, 0.0], sensor.adapted_state(env, (0, 0, height), (0, 0, 0))])
    u = np.array([0.0, speed, 1.0])
    n_beats = int(math.ceil(duration / (beat.steps * h)))
    vals, t = [], 0.0
    i_leaky = sensor.output_names().index(f"{sensor.name}_leaky")
    for _ in range(n_beats):
        T = t + h * np.arange(beat.steps)
        Xs, Ys = beat.fn(X, u, p, T[None, :], h)
        Y = Ys.full()
        if t >= settle:
            vals.append(Y[i_leaky])
        X = Xs.full()[:, -1]
        t += beat.steps * h
    return float(np.mean(np.concatenate(vals)))


def _check_course(speed, climb_rate, tau_climb, x_start, x_end, start_height) -> None:
    """The course's numbers, the same for the guided body and the flapping model."""
    if not speed > 0:
        raise ValueError(f"speed = {speed}; expected > 0 (m/s)")
    if not climb_rate > 0 or not tau_climb > 0:
        raise ValueError("expected climb_rate > 0 (m/s) and tau_climb > 0 (s)")
    if not x_end > x_start:
        raise ValueError(f"x_end = {x_end} <= x_start = {x_start}; expected a course forward")
    if not start_height > 0:
        raise ValueError(f"start_height = {start_height}; expected > 0 (m above the ground)")


def two_threshold_rule(flow: float, command: float, upper: float, lower: float,
                       climb_rate: float) -> float:
    """The text's rule: climb above the upper threshold, descend below the lower, and keep the
    last command in between (hysteresis)."""
    if flow > upper:
        return climb_rate
    if flow < lower:
        return -climb_rate
    return command


def calibrate_thresholds(band: tuple[float, float], speed: float, ground: Ground,
                         sensor: OpticFlow, insect: Insect, beat: _Beat | None = None,
                         steps_per_beat: int = 14, compiled: bool = False,
                         duration: float = 0.8, settle: float = 0.3) -> tuple[float, float]:
    """(upper, lower) thresholds: the mean leaky flow in level flight at band[0] (too low: climb)
    and band[1] (too high: descend) over `ground` without its bumps."""
    h_low, h_high = band
    if not 0 < h_low < h_high:
        raise ValueError(f"band = {band}; expected 0 < low height < high height (m)")
    flat = replace(ground, bumps=())
    env = Environment(ground=flat)
    if beat is None:
        beat = _Beat(guided_body_function(sensor, env, insect), steps_per_beat, compiled)
    f = insect.kinematics.frequency
    h = 1.0 / (f * beat.steps)
    p = nominal_params(insect)
    upper = _level_flow(beat, sensor, env, p, h_low, speed, h, duration, settle)
    lower = _level_flow(beat, sensor, env, p, h_high, speed, h, duration, settle)
    if not upper > lower:
        raise ValueError(
            f"the flow at {h_low * 100:.1f} cm ({upper:.3g}) is not above the flow at "
            f"{h_high * 100:.1f} cm ({lower:.3g}): in this band the detector's response does not "
            "fall with height (the texture looks too coarse); fly higher or use a finer texture")
    return upper, lower


def run_terrain(insect: Insect | None = None, speed: float = 0.5, climb_rate: float = 0.2,
                tau_climb: float = 0.05, x_start: float = -0.15, x_end: float = 0.65,
                start_height: float = 0.10, band: tuple[float, float] = (0.08, 0.12),
                thresholds: tuple[float, float] | None = None, ground: Ground | None = None,
                sensor_params: OpticFlowParams | None = None, t_engage: float = 0.25,
                steps_per_beat: int = 14, compiled: bool = False) -> TerrainResult:
    """Fly the GUIDED body (module docstring: kinematic, not the flapping model) from x_start to
    x_end at `speed` over `ground` (default: default_ground(), a 4 cm ridge at x = 0.2 m), its
    height steered by the two-threshold optic-flow rule. thresholds = (upper, lower) on the
    leaky flow, or None to calibrate them from `band` (calibrate_thresholds). The control period
    is one wingbeat of `insect` (default the blowfly MFI), integrated in `steps_per_beat` RK4
    steps. compiled: generate C for the wingbeat (a few seconds of compiling, cached on disk);
    the default VM runs the whole course in well under a second, faster than the compile."""
    ins = Insect.preset("blowfly_mfi") if insect is None else insect
    _check_course(speed, climb_rate, tau_climb, x_start, x_end, start_height)
    gnd = default_ground() if ground is None else ground
    sensor = OpticFlow(default_sensor_params() if sensor_params is None else sensor_params)
    env = Environment(ground=gnd)
    p = nominal_params(ins)
    f = ins.kinematics.frequency
    h = 1.0 / (f * steps_per_beat)
    beat = _Beat(guided_body_function(sensor, env, ins), steps_per_beat, compiled)
    if thresholds is None:
        # The ground is built into the beat function: calibration builds its own over the
        # flat ground.
        upper, lower = calibrate_thresholds(band, speed, gnd, sensor, ins, None, steps_per_beat,
                                            compiled)
    else:
        upper, lower = (float(v) for v in thresholds)
        if not upper > lower:
            raise ValueError(f"thresholds = {thresholds}; expected upper > lower")

    ground_at = ca.Function("ground_at", [xg := ca.SX.sym("x")], [gnd.height(xg, 0)])
    z0 = float(ground_at(x_start)) + start_height
    X = np.concatenate([[x_start, z0, 0.0],
                        sensor.adapted_state(env, (x_start, 0, z0), (0, 0, 0))])
    i_raw = sensor.output_names().index(sensor.name)
    i_leaky = sensor.output_names().index(f"{sensor.name}_leaky")
    i_state = 3 + sensor.state_names().index(f"{sensor.name}_leaky_state")
    n_beats = int(math.ceil((x_end - x_start) / speed * f))
    rows, fine_t, fine_raw, fine_leaky = [], [], [], []
    cmd, t, crashed = 0.0, 0.0, False
    for _ in range(n_beats):
        flow_now = float(X[i_state])
        if t >= t_engage:
            cmd = two_threshold_rule(flow_now, cmd, upper, lower, climb_rate)
        g_now = float(ground_at(X[0]))
        rows.append((t, X[0], X[1], g_now, flow_now, cmd))
        if X[1] - g_now <= 0:
            crashed = True
            break
        T = t + h * np.arange(steps_per_beat)
        Xs, Ys = beat.fn(X, np.array([cmd, speed, tau_climb]), p, T[None, :], h)
        Y = Ys.full()
        fine_t.append(T)
        fine_raw.append(Y[i_raw])
        fine_leaky.append(Y[i_leaky])
        X = Xs.full()[:, -1]
        t += steps_per_beat * h
    else:
        g_now = float(ground_at(X[0]))
        rows.append((t, X[0], X[1], g_now, float(X[i_state]), cmd))
        crashed = X[1] - g_now <= 0
    R = np.array(rows)
    bumps = [{"x_m": b.x, "height_m": b.height, "width_m": b.width} for b in gnd.bumps]
    meta = {"species": ins.name, "climb_rate_m_s": climb_rate, "tau_climb_s": tau_climb,
            "band_m": list(band), "thresholds_calibrated": thresholds is None,
            "t_engage_s": t_engage,
            "steps_per_beat": steps_per_beat, "wingbeat_hz": f, "compiled": beat.compiled,
            "bumps": bumps,
            "texture_wavelengths_m": [gnd.shortest_wavelength, gnd.longest_wavelength],
            "sensor": {k: (list(v) if isinstance(v, tuple) else v)
                       for k, v in sensor.params.__dict__.items()}}
    return TerrainResult(
        t=R[:, 0], x=R[:, 1], height=R[:, 2], ground=R[:, 3], clearance=R[:, 2] - R[:, 3],
        flow=R[:, 4], command=R[:, 5], t_fine=np.concatenate(fine_t) if fine_t else np.zeros(0),
        flow_fine=np.concatenate(fine_leaky) if fine_t else np.zeros(0),
        flow_raw_fine=np.concatenate(fine_raw) if fine_t else np.zeros(0),
        upper=upper, lower=lower, speed=speed, crashed=bool(crashed), meta=meta)


def run_terrain_flapping(insect: Insect | None = None, speed: float = 0.5,
                         climb_rate: float = 0.2, tau_climb: float = 0.05,
                         x_start: float = -0.15, x_end: float = 0.65,
                         start_height: float = 0.10, band: tuple[float, float] = (0.08, 0.12),
                         ground: Ground | None = None, t_engage: float = 0.25,
                         t_speed: float = 0.1, input_weight: float = 300.0,
                         steps_per_beat: int = 40, progress=None) -> TerrainResult:
    """The same course flown by the full flapping model with its actuators (the generator,
    vifs_sym.generator) and the optic flow sensor in the compiled integrator, under an LQR on
    the exact one-wingbeat map (ocp.design, ocp.lqr) that tracks a forward speed and the climb
    rate the two-threshold rule commands: v = v* - K (s - s*), (s*, v*) the linear model's
    steady flight at those velocities (DesignModel.steady_flight_map). The climb command
    reaches the reference through the guided body's first-order response (tau_climb) and the
    speed ramps up over t_speed, so the reference has no steps. The LQR reads the true state
    (the attitude and velocity loop; `vifs fly` is where its estimation from the onboard
    sensors is studied); the flow sensor closes the terrain loop, as in the text. Position is
    not controlled: the course is flown until x_end or twice its nominal time. input_weight:
    the LQR's (ocp.lqr.bryson_weights); 300 keeps the blowfly's commanded torque inside its
    limit over the default course (30: peaks of 10.6 uN m when the command reverses)."""
    from ocp.design import design_model
    from ocp.lqr import LQR
    from vifs_sym.integrators import Simulator

    ins = Insect.preset("blowfly_mfi") if insect is None else insect
    _check_course(speed, climb_rate, tau_climb, x_start, x_end, start_height)
    gnd = default_ground() if ground is None else ground
    sensor = OpticFlow(default_sensor_params())
    env = Environment(ground=gnd)
    upper, lower = calibrate_thresholds(band, speed, gnd, sensor, ins)
    design = design_model(ins, [sensor], environment=env, steps_per_beat=steps_per_beat,
                          height=start_height)
    lqr = LQR(design, position=False, input_weight=input_weight)
    states = [design.states[i] for i in lqr.idx]
    G = design.steady_flight_map(states)
    n = len(states)
    plant = design.model
    sim = Simulator(plant, steps_per_beat)
    f = ins.kinematics.frequency
    T = 1.0 / f
    ground_at = ca.Function("ground_at", [xg := ca.SX.sym("x")], [gnd.height(xg, 0)])
    st = plant.state
    x = design.x_orbit.copy()
    st.set(x, "x", x_start)
    st.set(x, "z", float(ground_at(x_start)) + start_height)
    st.set(x, sensor.state_names(), sensor.adapted_state(env, st.get(x, "position"),
                                                         st.get(x, "attitude")))
    i_leak = st.index(f"{sensor.name}_leaky_state")
    y_raw, y_leak = plant.output.index(sensor.name), plant.output.index(f"{sensor.name}_leaky")
    cmd_cols = [plant.output.index(c) for c in plant.output.names if "_command_" in c]
    lim = ins.actuator.torque_limit
    v_prev, z_prev = np.zeros(len(design.axes)), design.z_orbit.copy()
    cmd, w_ref, t, crashed = 0.0, 0.0, 0.0, False
    rows, fine_t, fine_x, fine_raw, fine_leak, peaks = [], [], [], [], [], []
    n_max = int(math.ceil(2 * (x_end - x_start) / speed * f))
    lag = 1 - math.exp(-T / tau_climb)
    for k in range(n_max):
        flow = float(x[i_leak])
        if t >= t_engage:
            cmd = two_threshold_rule(flow, cmd, upper, lower, climb_rate)
        g_now = float(ground_at(st.get(x, "x")))
        rows.append((t, st.get(x, "x"), st.get(x, "z"), g_now, flow, cmd))
        if st.get(x, "z") - g_now <= 0:
            crashed = True
            break
        if st.get(x, "x") >= x_end:
            break
        w_ref += (cmd - w_ref) * lag
        target = G @ np.array([speed * min(1.0, t / t_speed), w_ref])
        reference = np.zeros(len(design.states))
        reference[lqr.idx] = target[:n]
        v = target[n:] + lqr.step(design.deviation(x, v_prev), reference)
        z, _ = design.feasible_command(v)
        if not np.allclose(z, design.command(v)):
            v = np.linalg.lstsq(design.mixer, z - design.z_orbit, rcond=None)[0]
        x_next = sim.step(x, plant.command(z, z_prev, k * T), t0=k * T, check=True)
        Y, X = sim.beat_outputs, sim.beat_states
        fine_t.append(k * T + T * np.arange(steps_per_beat) / steps_per_beat)
        fine_x.append(X[:-1, st.index("x")].copy())
        fine_raw.append(Y[:, y_raw].copy())
        fine_leak.append(Y[:, y_leak].copy())
        peaks.append(float(np.abs(Y[:, cmd_cols]).max()))
        x, v_prev, z_prev, t = x_next, v, z, t + T
        if progress is not None:
            progress(k + 1, n_max)
    R = np.array(rows)
    peaks = np.array(peaks)
    meta = {"species": ins.name,
            "body": "full flapping model with actuators, LQR on the exact one-wingbeat map "
                    "(true state), optic flow in the compiled integrator",
            "climb_rate_m_s": climb_rate, "tau_climb_s": tau_climb, "band_m": list(band),
            "t_engage_s": t_engage, "t_speed_s": t_speed, "input_weight": input_weight,
            "steps_per_beat": steps_per_beat, "wingbeat_hz": f,
            "peak_torque_commanded_Nm": float(peaks.max(initial=0.0)),
            "torque_limit_Nm": lim,
            "beats_over_torque_limit": int(np.sum(peaks > lim)),
            "bumps": [{"x_m": b.x, "height_m": b.height, "width_m": b.width} for b in gnd.bumps],
            "reached_end": bool(R[-1, 1] >= x_end)}
    def cat(parts):
        return np.concatenate(parts) if parts else np.zeros(0)

    return TerrainResult(
        t=R[:, 0], x=R[:, 1], height=R[:, 2], ground=R[:, 3], clearance=R[:, 2] - R[:, 3],
        flow=R[:, 4], command=R[:, 5], t_fine=cat(fine_t), flow_fine=cat(fine_leak),
        flow_raw_fine=cat(fine_raw), upper=upper, lower=lower, speed=speed,
        crashed=bool(crashed), meta=meta, x_fine=cat(fine_x), flapping=True)


def terrain_figure(result: TerrainResult) -> Figure:
    """Reference Fig. 17: ground profile and insect height along x (top), the thresholded flow
    signal with the two thresholds (bottom)."""
    fig = Figure(figsize=(8.5, 5.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax_h, ax_f = fig.subplots(2, 1, sharex=True)
    x_cm = result.x * 100
    ax_h.fill_between(x_cm, np.minimum(result.ground.min(), 0) * 100, result.ground * 100,
                      color="tab:brown", alpha=0.4, label="ground")
    ax_h.plot(x_cm, result.height * 100, color="tab:blue", label="insect")
    ax_h.set_ylabel("height (cm)")
    # legends outside the axes: inside they covered the flow trace
    ax_h.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    body = ("flapping model under LQR" if result.flapping else "guided body (kinematic)")
    ax_h.set_title(f"{result.meta.get('species', 'terrain following')}: {body}, "
                   f"{result.speed:.2g} m/s; "
                   f"min clearance {result.min_clearance * 100:.1f} cm"
                   + (" - CRASHED" if result.crashed else ""), fontsize="medium")
    x_fine = (result.x_fine if result.x_fine is not None
              else result.x[0] + result.speed * result.t_fine) * 100
    ax_f.plot(x_fine, result.flow_raw_fine, color="0.75", lw=0.5, label="EMD sum $y_f$")
    ax_f.plot(x_fine, result.flow_fine, color="tab:blue", label="accumulated\n(leaky)")
    ax_f.axhline(result.upper, color="tab:red", ls="--", label="upper threshold\n(climb)")
    ax_f.axhline(result.lower, color="tab:green", ls="--", label="lower threshold\n(descend)")
    # the accumulated signal whole (its start-up transient too); the raw EMD sum, far
    # noisier, may leave the frame
    span = max(result.upper, np.percentile(np.abs(result.flow_fine), 99)) if result.t_fine.size \
        else result.upper
    lo, hi = ((result.flow_fine.min(), result.flow_fine.max()) if result.t_fine.size
              else (0.0, 0.0))
    pad = 0.08 * (max(hi, 1.6 * span) - min(lo, -0.5 * span))
    ax_f.set_ylim(min(lo, -0.5 * span) - pad, max(hi, 1.6 * span) + pad)
    ax_f.set_ylabel("optic flow (luminance$^2$)")
    ax_f.set_xlabel("x (cm)")
    ax_f.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="x-small")
    for ax in (ax_h, ax_f):
        ax.grid(True, alpha=0.3)
    return fig


def plot_terrain(result: TerrainResult, path: str | Path) -> Path:
    """Write terrain_figure(result) as a PNG (atomically)."""
    from analysis.io import save_figure

    return save_figure(path, terrain_figure(result), dpi=120)
