"""Verification of an optimal wingbeat by simulation, outside the optimiser that found it.

The free optimum's inputs (ocp.wingbeat) are replayed in the compiled Simulator (actuator drive,
saturating, body fixed, k RK4 steps per collocation interval so the piecewise-constant inputs
are exact) from the optimal x(0), over a few wingbeats (`verify_free`). The kinematic optimum
(ocp.wingbeat_kinematic) runs in the prescribed model, and its inverse-dynamics inputs are also
replayed through the thorax (`measure_kinematics`, `verify_kinematic`), so that both optima are
measured with the same instrument. `Verification` holds what the simulation produced per
wingbeat; `motion_summary` describes the wing motion in numbers a biologist compares
(amplitude, downstroke fraction, rotation timing, ...).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

import vifs_sym as vs
from vifs_sym.body import BODY
from vifs_sym.frames import euler_to_rotation
from vifs_sym.integrators import SimResult, Simulator

from .wingbeat_hover import (
    HOVER_TARGET,
    TORQUES,
    WING_ANGLES,
    WING_RATES,
    WRENCH,
    channel_powers,
    hover_attitude,
    scaled_wrench,
    wing_state_scale,
)

WINGS = ["wing_l", "wing_r"]  # the wing-state blocks of FlightModel(drive="actuator")
TRACES = ("stroke_l", "rotation_l", "stroke_r", "rotation_r", "aoa_l", "aoa_r",
          "lift_l", "lift_r", "drag_l", "drag_r", "u_stroke_l", "u_rotation_l",
          "u_stroke_r", "u_rotation_r", "stroke_rate_l", "stroke_rate_r",
          "rotation_rate_l", "rotation_rate_r", "aero_power")


@dataclass
class Verification:
    """What the simulation (not the NLP) produced, per wingbeat. Forces are inertial / W,
    torques body-frame / (W L); powers in W; the periodicity error is max |x(T) - x(0)| over the
    wing states with rates divided by 2 pi f (rad). Channel powers: in actuator runs, the
    work of each step's constant input over the step's displacement; in prescribed runs, the
    rectangle rule of the sampled (T0 u)_i q'_i."""

    method: str
    n_beats: int
    steps_per_beat: int
    mean_wrench: np.ndarray  # (6,) scaled (WRENCH), over the first wingbeat
    mean_wrench_last: np.ndarray  # (6,) over the last wingbeat
    periodicity_error: float | None  # rad, after one wingbeat (None: periodic by construction)
    drift_last_beat: float | None  # rad, x((n)T) - x((n-1)T): how far from the periodic orbit
    positive_power: float  # W, mean sum_i max(P_i, 0) (sharp)
    actuator_power: float  # W, net mean input power sum_i P_i
    aero_power: float  # W
    input_energy: float  # mean sum (u_i / u_max)^2
    peak_torque: float  # N m, max |u| over channels and steps
    torque_limit: float
    motion: dict = field(default_factory=dict)  # descriptors of the wing motion (motion_summary)
    traces: dict = field(default_factory=dict, repr=False)  # one wingbeat, for plots

    @property
    def lift_error(self) -> float:
        """Mean vertical force / weight - 1."""
        return float(WRENCH.get(self.mean_wrench, "force_z") - 1.0)

    @property
    def balance_error(self) -> float:
        """max |scaled mean wrench - hover target| over the six components."""
        return float(np.max(np.abs(self.mean_wrench - HOVER_TARGET)))

    def measure(self, objective: str) -> float:
        """The objective's quantity as simulated (W, or dimensionless for input_energy)."""
        return {"positive_power": self.positive_power, "aero_power": self.aero_power,
                "input_energy": self.input_energy}[objective]

    def to_dict(self) -> dict:
        return {
            "method": self.method, "n_beats": self.n_beats, "steps_per_beat": self.steps_per_beat,
            "mean_wrench_scaled": WRENCH.to_dict(self.mean_wrench),
            "mean_wrench_scaled_last_beat": WRENCH.to_dict(self.mean_wrench_last),
            "lift_error_fraction": self.lift_error,
            "balance_error_scaled": self.balance_error,
            "periodicity_error_rad": self.periodicity_error,
            "drift_last_beat_rad": self.drift_last_beat,
            "positive_power_W": self.positive_power, "actuator_power_W": self.actuator_power,
            "aero_power_W": self.aero_power, "input_energy_mean_u_over_limit_sq": self.input_energy,
            "peak_torque_N_m": self.peak_torque, "torque_limit_N_m": self.torque_limit,
            "motion": self.motion,
        }


_SIMULATORS: dict = {}


def simulator(ins: vs.Insect, drive: str, steps_per_beat: int) -> Simulator:
    """The compiled body-fixed Simulator (saturating actuator), one per vehicle, drive and
    step count."""
    key = (ins, drive, steps_per_beat)
    if key not in _SIMULATORS:
        m = vs.FlightModel(ins, drive=drive, body_fixed=True)
        _SIMULATORS[key] = Simulator(m, steps_per_beat=steps_per_beat)
    return _SIMULATORS[key]


def initial_state(model, x_body, x_wing=None, wing_names=()) -> np.ndarray:
    """The model's state vector with the body at x_body (BODY) and the named wing states at
    x_wing (actuator drive)."""
    x0 = model.state.set(np.array(model.x0, float), BODY.names, x_body)
    return x0 if x_wing is None else model.state.set(x0, list(wing_names), x_wing)


def model_inputs(model, u) -> np.ndarray:
    """Actuator inputs u (..., 4) in TORQUES order as the model's input vectors."""
    u = np.asarray(u, float)
    return model.input.set(np.zeros(u.shape[:-1] + (model.nu,)), TORQUES.names, u)


def orbit_errors(res: SimResult) -> tuple[float, float]:
    """(periodicity after the first wingbeat, drift over the last) of an actuator run: max
    |x_wing(T) - x_wing(0)| and |x_wing(nT) - x_wing((n-1)T)|, rates over 2 pi f (rad)."""
    names = res.state.subset(WINGS).names
    xw = res.state.get(res.x, names) / wing_state_scale(names, res.frequency)
    S = res.steps_per_beat
    return float(np.max(np.abs(xw[S] - xw[0]))), float(np.max(np.abs(xw[-1] - xw[-1 - S])))


def measure_run(model, res: SimResult, method: str, n_beats: int, periodicity, drift
                ) -> Verification:
    """Verification from a SimResult of the body-fixed model over n_beats wingbeats (outputs
    sampled at step starts)."""
    ins = model.insect
    S = res.steps_per_beat
    out = res.output
    R = euler_to_rotation(*res.state.get(res.x[0], "attitude")).full()  # the body is held there

    def wrench_of(seg):
        return scaled_wrench(ins, R, out.get(seg.mean(axis=0), WRENCH.names)).full().ravel()

    first, last = res.y[:S], res.y[-S:]  # the outputs of the first and the last wingbeat
    u = out.get(first, TORQUES.names).T
    if model.drive == "actuator":
        # the input is constant over each step, so channel i does the work (T0 u)_i
        # (q_i(t_k+1) - q_i(t_k)) in step k, exactly for the integrated states; the rectangle
        # rule on sampled powers would be first order here (0.2 % high at 160 steps)
        q = res.state.get(res.x[:S + 1], WING_ANGLES)
        h = res.t[1] - res.t[0]
        P = np.array(channel_powers(model.thorax.T0, u, (np.diff(q, axis=0) / h).T))
    else:
        P = np.array(channel_powers(model.thorax.T0, u, out.get(first, WING_RATES).T))
    lim = ins.actuator.torque_limit
    traces = {"t_s": res.t[:S] - res.t[0]}
    traces.update({n: out.get(first, n) for n in TRACES})
    return Verification(
        method=method, n_beats=n_beats, steps_per_beat=S,
        mean_wrench=wrench_of(first), mean_wrench_last=wrench_of(last),
        periodicity_error=periodicity, drift_last_beat=drift,
        positive_power=float(np.maximum(P, 0).sum(axis=0).mean()),
        actuator_power=float(P.sum(axis=0).mean()),
        aero_power=float(out.get(first, "aero_power").mean()),
        input_energy=float(((u / lim) ** 2).sum(axis=0).mean()),
        peak_torque=float(np.abs(u).max()), torque_limit=lim,
        motion=motion_summary(traces, ins.kinematics.frequency), traces=traces,
    )


def _crossing(t, s, rising: bool, period: float) -> float | None:
    """Time of the (first) zero crossing of a periodic sampled signal, linearly interpolated."""
    s_next = np.roll(s, -1)
    idx = np.nonzero((s < 0) & (s_next >= 0) if rising else (s > 0) & (s_next <= 0))[0]
    if idx.size == 0:
        return None
    k = int(idx[0])
    t_next = t[k + 1] if k + 1 < t.size else period
    return float(t[k] + (t_next - t[k]) * s[k] / (s[k] - s_next[k]))


def _advance(t_flip, t_rev, period) -> float | None:
    """(t_reversal - t_flip) / T wrapped into [-1/2, 1/2): > 0 when the wing flips before the
    stroke reverses (advanced rotation)."""
    if t_flip is None or t_rev is None:
        return None
    return float((t_rev - t_flip) / period + 0.5) % 1.0 - 0.5


def motion_summary(traces: dict, frequency: float) -> dict:
    """Descriptors of one wingbeat of wing motion, per wing, in degrees and wingbeat fractions:
    stroke amplitude (peak to peak) and offset; downstroke fraction (rear to front reversal);
    stroke "triangularity" mean|phi'| / max|phi'| (2/pi = 0.64 for a sine, 1 for a triangle
    wave); rotation "squareness" mean|psi| / max|psi| (0.64 sine, 1 square wave); the angle of
    attack at mid-downstroke and mid-upstroke (max |phi'|) and its phi'^2-weighted mean; the
    rotation advance at the rear and front reversals (fraction of the wingbeat by which the
    flip, rotation = 0, precedes the stroke reversal, stroke rate = 0)."""
    t = np.asarray(traces["t_s"])
    T = 1.0 / frequency
    out = {}
    for s in ("l", "r"):
        phi, psi = traces[f"stroke_{s}"], traces[f"rotation_{s}"]
        dphi, aoa = traces[f"stroke_rate_{s}"], traces[f"aoa_{s}"]
        down, up = dphi > 0, dphi < 0
        t_rear = _crossing(t, dphi, True, T)
        t_front = _crossing(t, dphi, False, T)
        down_frac = None
        if t_rear is not None and t_front is not None:
            down_frac = float(((t_front - t_rear) / T) % 1.0)
        k_down = int(np.argmax(np.where(down, dphi, -np.inf)))
        k_up = int(np.argmin(np.where(up, dphi, np.inf)))
        w = dphi**2
        out[s] = {
            "stroke_amplitude_deg": float(np.degrees(phi.max() - phi.min())),
            "stroke_offset_deg": float(np.degrees((phi.max() + phi.min()) / 2)),
            "downstroke_fraction": down_frac,
            "stroke_triangularity": float(np.abs(dphi).mean() / np.abs(dphi).max()),
            "rotation_amplitude_deg": float(np.degrees(np.abs(psi).max())),
            "rotation_squareness": float(np.abs(psi).mean() / np.abs(psi).max()),
            "aoa_mid_downstroke_deg": float(np.degrees(aoa[k_down])),
            "aoa_mid_upstroke_deg": float(np.degrees(aoa[k_up])),
            "aoa_weighted_mean_deg": float(np.degrees((aoa * w).sum() / w.sum())),
            "rotation_advance_rear": _advance(_crossing(t, psi, True, T), t_rear, T),
            "rotation_advance_front": _advance(_crossing(t, psi, False, T), t_front, T),
        }
    return out


def verify_free(sol, n_beats: int = 3, steps_per_interval: int = 4) -> Verification:
    """Replay the optimal inputs of a free wingbeat (ocp.wingbeat.WingbeatSolution) in the
    compiled Simulator (saturating actuator, body fixed at the hover attitude),
    steps_per_interval RK4 steps per collocation interval, from the optimal x(0), for n_beats
    wingbeats; sets sol.verification."""
    prob = sol.problem
    sim = simulator(prob.insect, "actuator", prob.N * steps_per_interval)
    U = np.tile(np.repeat(sol.u, steps_per_interval, axis=0), (n_beats, 1))
    x0 = initial_state(sim.model, prob.xb, sol.x[0], prob.wings.names)
    res = sim.run(n_beats, x0=x0, u=model_inputs(sim.model, U))
    v = measure_run(sim.model, res, "actuator replay of the optimal inputs", n_beats,
                    *orbit_errors(res))
    sol.verification = v
    return v


def measure_kinematics(insect: vs.Insect, u, x_body=None, steps_per_beat: int = 160,
                       replay: bool = True, n_beats: int = 3
                       ) -> tuple[Verification, Verification | None]:
    """Simulate kinematics u (kinematics_layout, SI) in the prescribed model with the body held
    at x_body (default the hover attitude) over one wingbeat of steps_per_beat steps (a
    quadrature independent of an NLP's phases). With replay, also drive the thorax (actuator
    model, saturating) with the inverse-dynamics inputs sampled at the step midpoints, from the
    kinematics' wing state at t = 0, for n_beats wingbeats: the instrument of verify_free.
    Returns (prescribed, replay)."""
    ins = insect
    xb = hover_attitude(ins) if x_body is None else np.asarray(x_body, float)
    u = np.asarray(u, float)
    S = steps_per_beat
    presc_sim = simulator(ins, "prescribed", S)
    mp = presc_sim.model
    xp = initial_state(mp, xb)
    res = presc_sim.run(1, x0=xp, u=u)
    presc = measure_run(mp, res, "prescribed kinematics", 1, None, None)
    if not replay:
        return presc, None
    mid = (np.arange(S) + 0.5) / (S * ins.kinematics.frequency)
    r = mp.function.map(S).call({"x": xp, "u": u, "p": mp.p0, "t": mid[None, :]})
    U = np.tile(mp.output.get(r["y"].full().T, TORQUES.names), (n_beats, 1))
    act_sim = simulator(ins, "actuator", S)
    ma = act_sim.model
    # the actuator model's wing states are outputs of the prescribed one, by the same names
    wing_names = ma.state.subset(WINGS).names
    xw0 = mp.output.get(mp.evaluate(x=xp, u=u, t=0.0)["y"], wing_names)
    out = act_sim.run(n_beats, x0=initial_state(ma, xb, xw0, wing_names),
                      u=model_inputs(ma, U))
    rep = measure_run(ma, out, "actuator replay of the inverse-dynamics inputs", n_beats,
                      *orbit_errors(out))
    return presc, rep


def verify_kinematic(sol, steps_per_beat: int = 160, replay: bool = True, n_beats: int = 3
                     ) -> Verification:
    """measure_kinematics of a kinematic optimum (ocp.wingbeat_kinematic.KinematicSolution) at
    its body state; sets sol.verification and sol.actuator_replay."""
    sol.verification, sol.actuator_replay = measure_kinematics(
        sol.problem.insect, sol.u, sol.x_body, steps_per_beat, replay, n_beats)
    return sol.verification
