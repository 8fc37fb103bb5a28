"""The optimal hovering wingbeat: periodic wing motion and actuator inputs of least cost.

Free wing motion (`WingbeatProblem`, direct collocation, ocp.collocation). Over one wingbeat
T = 1/f, the eight wing states of FlightModel(drive="actuator", body_fixed=True, saturate=False)
(stroke, stroke rate, rotation, rotation rate per wing) follow the thorax dynamics (Eq. 20) with
the quasi-steady load fed back, driven by the four actuator inputs, constant per interval. The
body is held at its hover attitude (pitched nose-up by the stroke-plane angle). Constraints:

    (1/T) int F_inertial dt = (0, 0, W),   (1/T) int tau_body dt = 0      (hover: mean wrench)
    |u_i| <= u_max,   |stroke| <= stroke_max,   |rotation| <= rotation_max
    x_wing(T) = x_wing(0)                                                  (periodic)
    stroke_rate_l(0) = stroke_rate_r(0) = 0                                (pins the phases)

The phase pins remove the invariance to a time shift, which with the body held is one per wing
(the wings interact only through the summed means; pinning only the left wing leaves the right
wing's phase free and the solver wandering along it); with the guess they put t = 0 at the rear
stroke reversal, as in kinematics.py. Forces enter as F / W, torques as
tau / (W L) (L the wing length). The transcription is scaled: time is the phase tau = t / T in
[0, 1], rates are divided by w = 2 pi f, inputs by u_max, so every variable is O(1) and IPOPT's
bound relaxation (1e-8) is relative to the torque limit, not to 1 N m.
`symmetric=True` imposes mirror symmetry (left wing = right wing; only the longitudinal
means remain), which halves the problem.

Objectives (each divided by the power scale P_ref below, so costs are O(1)):

- "positive_power": mean of sum_i max(P_i, 0) over the four actuator channels, P_i = (T0 u)_i
  q'_i, smoothed as (P + sqrt(P^2 + eps^2)) / 2 with eps = EPS_FRACTION * P_ref. The smooth
  max exceeds max(P, 0) by at most eps / 2 per channel (at P = 0), so the cost overestimates
  the sharp positive power by at most 2 eps = 2 % of P_ref; the verification reports the sharp
  value. (An actuator that cannot store energy pays for positive work only.)
- "aero_power": mean aerodynamic power (the model's aero_power output, both wings).
- "input_energy": mean of sum_i (u_i / u_max)^2 (dimensionless).

The power objectives get REGULARISATION * mean sum_i (u_i / u_max)^2 added (1e-3: 0.02 % of the
blowfly's cost). Without it the optimum is not unique where a channel's power vanishes (e.g. the
rotation input while the rotation rate is ~0 at mid-stroke), and IPOPT was seen to stall there
(blowfly, 40 intervals: 300 iterations without convergence; with it: 56).

P_ref is the ideal induced power of hover (Rankine-Froude momentum theory, Ellington 1984,
Phil. Trans. R. Soc. B 305 Part V): W^1.5 / sqrt(2 rho A) over the disk A = Phi L^2 that the
two wings sweep at the preset's nominal stroke amplitude Phi: 1.4 mW for the blowfly MFI (whose
optimal wingbeats need 3-10 mW). It is a scale known before any solve, not a result.

Prescribed-kinematics variant (`KinematicProblem`): the decision is the kinematic parameters of
kinematics.py (per wing amplitude, offset, aoa_mid, rotation_phase, and optionally the stroke and
rotation shapes), the wing follows them exactly and inverse dynamics gives the actuator inputs.
It is a finite-dimensional NLP, not an optimal-control problem: the motion is periodic by
construction, so it needs no ODE and no collocation; wingbeat means are rectangle-rule
quadratures over n_phase equally spaced phases (vifs_sym.averaging.phase_sample_function),
spectrally accurate for these periodic integrands, and the torque limit is imposed at every
phase. Its optimum is the best trim within the kinematics family (with sinusoidal-like shapes
fixed at the preset's, the best "sinusoidal" trim), against which the free motion is compared.
The body pitch is a decision of this variant too (see KinematicProblem: with the attitude fixed
the family's forward-force and pitch-torque balances are degenerate); it comes out zero for the
presets, whose hinges sit above the centre of mass at the hover attitude.

Every optimum is verified outside the optimiser (`verify_free`, `verify_kinematic`): the free
optimum's inputs are replayed in the compiled Simulator (actuator drive, saturating, body fixed,
k RK4 steps per collocation interval so the piecewise-constant inputs are exact) from the
optimal x(0), over a few wingbeats; the kinematic optimum runs in the prescribed model, and its
inverse-dynamics inputs are also replayed through the thorax (`actuator_replay`), so that both
optima are measured with the same instrument. An infeasible request raises WingbeatInfeasible
(an OCPError) naming the constraint that cannot be met; when that is the lift, the message gives
the largest mean vertical force the actuators can make (a second, maximum-lift solve).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

import vifs_sym as vs
from vifs_sym.averaging import phase_sample_function
from vifs_sym.frames import euler_to_rotation
from vifs_sym.integrators import Simulator
from vifs_sym.kinematics import kinematics_layout, nominal_parameters

from .collocation import Collocation, OCPError

OBJECTIVES = ("positive_power", "aero_power", "input_energy")
EPS_FRACTION = 0.01  # smoothing of max(P, 0), as a fraction of P_ref
WRENCH = ("force_x", "force_y", "force_z", "torque_x", "torque_y", "torque_z")
LONGITUDINAL = (0, 2, 4)  # force_x, force_z, torque_y: what symmetric motion leaves to balance
HOVER_TARGET = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])  # F / W and tau / (W L)
WING_STATES = ("stroke_l", "stroke_rate_l", "rotation_l", "rotation_rate_l",
               "stroke_r", "stroke_rate_r", "rotation_r", "rotation_rate_r")
CHANNELS = ("stroke_l", "rotation_l", "stroke_r", "rotation_r")
KIN_PARAMS = ("amplitude", "offset", "aoa_mid", "rotation_phase")
KIN_SHAPES = ("stroke_shape", "rotation_shape")
SHAPE_BOUNDS = {"stroke_shape": (1e-3, 0.9), "rotation_shape": (1e-3, 4.0)}
PITCH_RANGE = math.radians(30.0)  # of the body, relative to the hover attitude (kinematic)
REGULARISATION = 1e-3
ACTIVE_TOL = 1e-3  # |u| >= (1 - ACTIVE_TOL) u_max counts as "at the limit"


class WingbeatInfeasible(OCPError):
    """No hovering wingbeat meets the constraints; the message names the one that fails."""


# ---------------------------------------------------------------------------------------------
# Shared pieces


def hover_attitude(ins: vs.Insect) -> np.ndarray:
    """The 12 body states of hover: at rest, pitched nose-up by the stroke-plane angle (so the
    stroke plane is horizontal)."""
    xb = np.zeros(12)
    xb[4] = -ins.body.stroke_plane_angle
    return xb


def power_scale(ins: vs.Insect) -> float:
    """P_ref = W^1.5 / sqrt(2 rho Phi L^2): the ideal (Rankine-Froude) induced power of hover
    over the disk the wings sweep at the nominal amplitude Phi (W)."""
    disk = max(ins.kinematics.stroke_amplitude, 1e-3) * ins.wing.length**2
    return ins.weight**1.5 / math.sqrt(2 * ins.environment.air_density * disk)


def _channel_powers(T0: np.ndarray, u, dq):
    """P_i = (T0 u_w)_j q'_j for both wings: u, dq ordered (stroke_l, rotation_l, stroke_r,
    rotation_r). Works on CasADi expressions and NumPy arrays of shape (4, n)."""
    T0 = np.asarray(T0)
    rows = []
    for w in range(2):
        # explicit [row, :] indexing: a CasADi matrix indexed by one slice is read linearly
        u0, u1 = u[2 * w, :], u[2 * w + 1, :]
        for j in range(2):
            rows.append((T0[j, 0] * u0 + T0[j, 1] * u1) * dq[2 * w + j, :])
    return rows


def _smooth_pos(P, eps):
    return (P + ca.sqrt(P**2 + eps**2)) / 2


def _objective_expr(objective: str, ins, T0, u, dq, aero_power, eps, p_ref):
    """The objective integrand (its wingbeat mean is the cost), dimensionless."""
    if objective == "positive_power":
        return sum(_smooth_pos(P, eps) for P in _channel_powers(T0, u, dq)) / p_ref
    if objective == "aero_power":
        return aero_power / p_ref
    if objective == "input_energy":
        return ca.sumsqr(u / ins.actuator.torque_limit)
    raise ValueError(f"objective = {objective!r}; expected one of {OBJECTIVES}")


def _check_objective(objective: str):
    if objective not in OBJECTIVES:
        raise ValueError(f"objective = {objective!r}; expected one of {OBJECTIVES}")


def _scaled_wrench(ins, R, wrench):
    """(inertial force / W, body torque / (W L)) from the body-frame wrench."""
    W, L = ins.weight, ins.wing.length
    return ca.vertcat(R @ wrench[:3] / W, wrench[3:] / (W * L))


GROUP_MEANING = {
    "means": "the mean-wrench balance (mean lift = weight, other forces and torques zero)",
    "variable bounds": "the torque limit or the stroke/rotation range",
    "dynamics": "the thorax dynamics", "continuity": "the thorax dynamics",
    "periodicity": "periodicity of the wing motion",
    "torque limit": "the torque limit at every phase", "stroke range": "the stroke range",
}


def _active_limits(ins, x, u) -> list[str]:
    """Which limits a wing motion x (.., 8) with inputs u (.., 4) reaches (SI)."""
    lim, lm = ins.actuator.torque_limit, ins.limits
    out = []
    chans = [c for i, c in enumerate(CHANNELS)
             if np.abs(u[:, i]).max() >= (1 - ACTIVE_TOL) * lim]
    if chans:
        out.append(f"the torque limit {lim * 1e6:g} uN m (inputs {', '.join(chans)})")
    if np.abs(x[:, [0, 4]]).max() >= lm.stroke_max - 1e-3:
        out.append(f"the stroke range +-{math.degrees(lm.stroke_max):g} deg")
    if np.abs(x[:, [2, 6]]).max() >= lm.rotation_max - 1e-3:
        out.append(f"the rotation range +-{math.degrees(lm.rotation_max):g} deg")
    return out


def infeasible_lift(ins, f_max: float, active: list[str], status: str, result=None
                    ) -> WingbeatInfeasible:
    """The error of a vehicle too heavy for its wings and actuators."""
    e = WingbeatInfeasible(
        f"{ins.name}: cannot hover: the mean lift cannot reach the weight "
        f"{ins.weight * 1e3:.4g} mN ({ins.body.mass * 1e6:.4g} mg); the most these wings and "
        f"actuators make is {f_max * 100:.1f} % of it (enough for {f_max * ins.body.mass * 1e6:.4g}"
        f" mg), limited by {' and '.join(active) or 'the constraints together'}; the constraints "
        f"that cannot be met together are the mean-wrench balance ('means') and the torque "
        f"and stroke bounds (IPOPT: {status})", result)
    e.max_lift_fraction = f_max
    return e


_SIMULATORS: dict = {}


def _simulator(ins: vs.Insect, drive: str, steps_per_beat: int) -> Simulator:
    """The compiled body-fixed Simulator (saturating actuator), one per vehicle, drive and
    step count."""
    key = (ins, drive, steps_per_beat)
    if key not in _SIMULATORS:
        m = vs.FlightModel(ins, drive=drive, body_fixed=True)
        _SIMULATORS[key] = Simulator(m, steps_per_beat=steps_per_beat)
    return _SIMULATORS[key]


# ---------------------------------------------------------------------------------------------
# Measurements of one wingbeat (from a simulation), common to both variants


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
    mean_wrench: np.ndarray  # (6,) scaled, over the first wingbeat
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
        return float(self.mean_wrench[2] - 1.0)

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
            "mean_wrench_scaled": dict(zip(WRENCH, self.mean_wrench.tolist(), strict=True)),
            "mean_wrench_scaled_last_beat": dict(zip(WRENCH, self.mean_wrench_last.tolist(),
                                                     strict=True)),
            "lift_error_fraction": self.lift_error,
            "balance_error_scaled": self.balance_error,
            "periodicity_error_rad": self.periodicity_error,
            "drift_last_beat_rad": self.drift_last_beat,
            "positive_power_W": self.positive_power, "actuator_power_W": self.actuator_power,
            "aero_power_W": self.aero_power, "input_energy_mean_u_over_limit_sq": self.input_energy,
            "peak_torque_N_m": self.peak_torque, "torque_limit_N_m": self.torque_limit,
            "motion": self.motion,
        }


def _measure(ins, thorax, res, method, n_beats, periodicity, drift) -> Verification:
    """Verification from a SimResult of n_beats wingbeats (outputs sampled at step starts)."""
    S = res.steps_per_beat
    lay = res.output
    R = euler_to_rotation(*res.x[0, 3:6]).full()  # the body is held there
    W, L = ins.weight, ins.wing.length

    def wrench_of(seg):
        m = seg.mean(axis=0)
        w = np.array([m[lay.index(n)] for n in WRENCH])
        return np.r_[R @ w[:3] / W, w[3:] / (W * L)]

    first, last = res.y[:S], res.y[-S:]
    u = np.array([first[:, lay.index(f"u_{c}")] for c in CHANNELS])
    dq = np.array([first[:, lay.index(n)] for n in
                   ("stroke_rate_l", "rotation_rate_l", "stroke_rate_r", "rotation_rate_r")])
    if res.x.shape[1] >= 20:
        # actuator runs: the input is constant over each step, so channel i does the work
        # (T0 u)_i (q_i(t_k+1) - q_i(t_k)) in step k, exactly for the integrated states; the
        # rectangle rule on sampled powers would be first order here (0.2 % high at 160 steps)
        q = res.x[:S + 1, [12, 14, 16, 18]]
        h = res.t[1] - res.t[0]
        P = np.array(_channel_powers(thorax.T0, u, (np.diff(q, axis=0) / h).T))
    else:
        P = np.array(_channel_powers(thorax.T0, u, dq))
    lim = ins.actuator.torque_limit
    t = res.t[:S] - res.t[0]
    traces = {"t_s": t}
    for n in ("stroke_l", "rotation_l", "stroke_r", "rotation_r", "aoa_l", "aoa_r",
              "lift_l", "lift_r", "drag_l", "drag_r", "u_stroke_l", "u_rotation_l",
              "u_stroke_r", "u_rotation_r", "stroke_rate_l", "stroke_rate_r",
              "rotation_rate_l", "rotation_rate_r", "aero_power"):
        traces[n] = first[:, lay.index(n)]
    return Verification(
        method=method, n_beats=n_beats, steps_per_beat=S,
        mean_wrench=wrench_of(first), mean_wrench_last=wrench_of(last),
        periodicity_error=periodicity, drift_last_beat=drift,
        positive_power=float(np.maximum(P, 0).sum(axis=0).mean()),
        actuator_power=float(P.sum(axis=0).mean()),
        aero_power=float(first[:, lay.index("aero_power")].mean()),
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


# ---------------------------------------------------------------------------------------------
# Free wing motion: direct collocation


@dataclass
class WingbeatSolution:
    """An optimal free wingbeat (SI): t (N+1,), x (N+1, 8) wing states at the interval
    boundaries (WING_STATES order), u (N, 4) actuator inputs constant per interval, the
    collocation points tc (N, d), xc (N, d, 8)."""

    insect: str
    objective: str
    n_intervals: int
    degree: int
    scheme: str
    symmetric: bool
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    tc: np.ndarray
    xc: np.ndarray
    cost: float  # wingbeat mean of the objective integrand / P_ref (dimensionless)
    cost_si: float  # the same in W (input_energy: dimensionless), regularisation included
    power_scale: float  # P_ref, W
    eps: float  # smoothing of max(P, 0), W
    means: np.ndarray  # scaled mean wrench at the solution (6,)
    torque_limit: float
    torque_active: dict  # channel -> fraction of intervals at the limit
    stats: dict
    residuals: dict
    result: object = field(repr=False, default=None)  # the CollocationResult (warm starts)
    problem: object = field(repr=False, default=None)
    nlp: dict = field(default_factory=dict)  # the NLP's own quadratures (nlp_values)
    verification: Verification | None = None

    @property
    def torque_limit_active(self) -> bool:
        return any(v > 0 for v in self.torque_active.values())

    def to_dict(self) -> dict:
        return {
            "insect": self.insect, "objective": self.objective,
            "n_intervals": self.n_intervals, "degree": self.degree, "scheme": self.scheme,
            "symmetric": self.symmetric, "cost": self.cost, "cost_SI": self.cost_si,
            "power_scale_W": self.power_scale, "smoothing_eps_W": self.eps,
            "mean_wrench_scaled": dict(zip(WRENCH, self.means.tolist(), strict=True)),
            "peak_torque_N_m": float(np.abs(self.u).max()), "torque_limit_N_m": self.torque_limit,
            "torque_limit_active": self.torque_limit_active,
            "fraction_of_intervals_at_torque_limit": self.torque_active,
            "t_s": self.t.tolist(), "x_wing_rad_rad_per_s": self.x.tolist(),
            "u_N_m": self.u.tolist(),
            "wing_states": list(WING_STATES), "solver": self.stats, "residuals": self.residuals,
            "nlp_values": {"mean_wrench_scaled": dict(zip(WRENCH, map(float, self.nlp[
                "mean_wrench"]), strict=True)), **{f"{k}_W": self.nlp[k] for k in (
                    "positive_power", "actuator_power", "aero_power")}},
            "verification": None if self.verification is None else self.verification.to_dict(),
        }


class WingbeatProblem:
    """The free-motion optimal hovering wingbeat of one vehicle, transcribed once; solve() may
    be called repeatedly (warm starts reuse the transcription)."""

    def __init__(self, insect: vs.Insect, objective: str = "positive_power",
                 n_intervals: int = 40, degree: int = 3, scheme: str = "radau",
                 symmetric: bool = False, maximise_lift: bool = False,
                 regularisation: float = REGULARISATION):
        """maximise_lift: instead of lift = weight, maximise the mean vertical force (with the
        other means still zero): the diagnostic of an infeasible request."""
        _check_objective(objective)
        self.insect, self.objective = insect, objective
        self.N, self.degree, self.scheme, self.symmetric = n_intervals, degree, scheme, symmetric
        self.maximise_lift = maximise_lift
        ins = insect
        self.model = vs.FlightModel(ins, drive="actuator", body_fixed=True, saturate=False)
        self.frequency = ins.kinematics.frequency
        self.T = 1.0 / self.frequency
        self.omega = 2 * math.pi * self.frequency
        self.lim = ins.actuator.torque_limit
        self.p_ref = power_scale(ins)
        self.eps = EPS_FRACTION * self.p_ref
        self.xb = hover_attitude(ins)
        # scaled wing state z = D^-1 x: rates over w
        self.D = np.tile([1.0, self.omega, 1.0, self.omega], 2)
        nz, nv = (4, 2) if symmetric else (8, 4)
        z, v, tau = ca.SX.sym("z", nz), ca.SX.sym("v", nv), ca.SX.sym("tau")
        zf = ca.vertcat(z, z) if symmetric else z
        vf = ca.vertcat(v, v) if symmetric else v
        xw, u = ca.DM(self.D) * zf, self.lim * vf
        out = self.model.function.call({"x": ca.vertcat(ca.DM(self.xb), xw), "u": u,
                                        "p": self.model.p0, "t": tau * self.T})
        dz = self.T * out["xdot"][12:20] / ca.DM(self.D)
        R = euler_to_rotation(*self.xb[3:6])
        wrench = _scaled_wrench(ins, R, out["wrench"])
        self.mean_index = list(LONGITUDINAL) if symmetric else list(range(6))
        L = _objective_expr(objective, ins, self.model.thorax.T0, u, out["wing_dq"],
                            out["aero_power"], self.eps, self.p_ref)
        self.regularisation = regularisation
        if regularisation and objective != "input_energy":
            L = L + regularisation * ca.sumsqr(vf)
        self.col = Collocation(ca.Function("wing_ode", [z, v, tau], [dz[:nz]]), n_intervals,
                               degree, scheme, horizon=1.0)
        lo, hi = HOVER_TARGET[self.mean_index].copy(), HOVER_TARGET[self.mean_index].copy()
        if maximise_lift:
            # mean vertical force free (>= 0) and maximised; it joins the cost
            iz = self.mean_index.index(2)
            lo[iz], hi[iz] = 0.0, np.inf
            L = -wrench[2]
        self.col.set_lagrange(ca.Function("integrand", [z, v, tau], [L]))
        self.col.set_mean(ca.Function("wrench", [z, v, tau], [wrench[self.mean_index]]), lo, hi)
        self.col.set_periodic(range(nz))
        smax, rmax = ins.limits.stroke_max, ins.limits.rotation_max
        hi_x = np.tile([smax, np.inf, rmax, np.inf], nz // 4)
        hi_x0 = hi_x.copy()
        # phase pins: with the body held, each wing's means are invariant to a time shift of
        # that wing alone (the wings interact only through the summed means), so both wings'
        # phases are free: stroke_rate_l(0) = stroke_rate_r(0) = 0 fixes them
        hi_x0[1::4] = 0.0
        self.col.set_bounds(x=(-hi_x, hi_x), u=(-np.ones(nv), np.ones(nv)), x0=(-hi_x0, hi_x0))
        self.nz, self.nv = nz, nv
        self._integrand = ca.Function("all_integrands", [z, v, tau], [
            wrench, out["aero_power"],
            ca.vertcat(*_channel_powers(self.model.thorax.T0, u, out["wing_dq"]))])

    # --- guesses --------------------------------------------------------------------------

    def guess_from_kinematics(self, u_kin=None) -> np.ndarray:
        """A primal guess from prescribed kinematics (default the preset's nominal): its wing
        states at the interval boundaries and collocation points, and its inverse-dynamics
        inputs at the interval midpoints."""
        ins = self.insect
        mp = vs.FlightModel(ins, drive="prescribed", body_fixed=True)
        k = mp.u0 if u_kin is None else np.asarray(u_kin, float)
        col = self.col
        N, d = self.N, self.degree
        tb = np.linspace(0, 1, N + 1)
        tcol = np.array([(i + col.tau[j]) / N for i in range(N) for j in range(1, d + 1)])
        tmid = (np.arange(N) + 0.5) / N

        def sample(tau):
            r = mp.function.map(tau.size).call({"x": self.xb, "u": k, "p": mp.p0,
                                                "t": (tau * self.T)[None, :]})
            q, dq = r["wing_q"].full(), r["wing_dq"].full()
            x = np.stack([q[0], dq[0], q[1], dq[1], q[2], dq[2], q[3], dq[3]], 1) / self.D
            return x[:, :self.nz], r["actuator_torque"].full().T[:, :self.nv] / self.lim

        xb, _ = sample(tb)
        xc, _ = sample(tcol)
        _, um = sample(tmid)
        xb[-1] = xb[0]
        return np.concatenate([xb.ravel(), xc.ravel(), np.clip(um, -1, 1).ravel()])

    def guess_from_solution(self, sol: WingbeatSolution) -> np.ndarray:
        """A primal guess from a solution with another number of intervals (refinement): its
        collocation polynomials at this problem's points, its inputs at the interval midpoints."""
        other = sol.problem
        col, N, d = self.col, self.N, self.degree
        tb = np.linspace(0, 1, N + 1)
        tcol = np.array([(i + col.tau[j]) / N for i in range(N) for j in range(1, d + 1)])
        tmid = (np.arange(N) + 0.5) / N
        xb = other.col.state_at(sol.result, tb)
        xc = other.col.state_at(sol.result, tcol)
        xb[-1] = xb[0]
        k = np.minimum((tmid * other.N).astype(int), other.N - 1)
        return np.concatenate([xb.ravel(), xc.ravel(), sol.result.u[k].ravel()])

    # --- solve ----------------------------------------------------------------------------

    def solve(self, guess=None, warm: WingbeatSolution | None = None,
              ipopt_options: dict | None = None) -> WingbeatSolution:
        """From a primal guess (default: the nominal kinematics), or warm-started from an
        earlier solution (primal and dual values) of a problem of the same size (another mass,
        another objective...); a solution with other intervals or degree gives a primal guess
        instead (guess_from_solution)."""
        if warm is not None:
            wp = warm.problem
            if wp.symmetric != self.symmetric:
                raise ValueError("warm start from a solution with symmetric="
                                 f"{wp.symmetric}; this problem has symmetric={self.symmetric}")
            if (wp.N, wp.degree, wp.scheme) != (self.N, self.degree, self.scheme):
                guess, warm = self.guess_from_solution(warm), None
        t0 = time.perf_counter()
        opts = {"tol": 1e-9, "max_iter": 300, **(ipopt_options or {})}
        try:
            if warm is not None:
                res = self.col.solve(warm=warm.result, ipopt_options=opts)
            else:
                g = self.guess_from_kinematics() if guess is None else guess
                res = self.col.solve(g, ipopt_options=opts)
        except OCPError as e:
            raise self._explain(e) from None
        wall = time.perf_counter() - t0
        res.stats["total_s"] = wall  # with the transcription and nlpsol build on a first solve
        return self._solution(res)

    def _solution(self, res) -> WingbeatSolution:
        N, d = self.N, self.degree

        def full(zs):  # scaled (.., nz) -> SI (.., 8)
            zs = np.concatenate([zs, zs], axis=-1) if self.symmetric else zs
            return zs * self.D

        u = res.u * self.lim
        u = np.concatenate([u, u], axis=1) if self.symmetric else u
        at = np.abs(u) >= (1 - ACTIVE_TOL) * self.lim
        cost_si = res.cost * (1.0 if self.objective == "input_energy" else self.p_ref)
        means = np.zeros(6)
        means[self.mean_index] = res.means
        return WingbeatSolution(
            insect=self.insect.name, objective=self.objective, n_intervals=N, degree=d,
            scheme=self.scheme, symmetric=self.symmetric, t=res.t * self.T, x=full(res.x), u=u,
            tc=res.tc * self.T, xc=full(res.xc), cost=res.cost, cost_si=cost_si,
            power_scale=self.p_ref, eps=self.eps, means=means, torque_limit=self.lim,
            torque_active={c: float(at[:, i].mean()) for i, c in enumerate(CHANNELS)},
            stats=res.stats, residuals=res.residuals, result=res, problem=self,
            nlp=self.nlp_values(res))

    def _explain(self, err: OCPError) -> WingbeatInfeasible:
        """A clear message: which constraint group fails and, when it is the hover balance, the
        largest mean vertical force these actuators can make (a maximum-lift solve) and the
        limits that cap it."""
        ins = self.insect
        res = err.result
        if self.maximise_lift or res is None:
            return WingbeatInfeasible(f"{ins.name}: no maximum-lift wingbeat found ({err})", res)
        viol = res.residuals["violations"]
        worst = max(viol, key=viol.get)
        what = GROUP_MEANING.get(worst, worst)
        try:
            best = WingbeatProblem(ins, self.objective, self.N, self.degree, self.scheme,
                                   self.symmetric, maximise_lift=True).solve()
        except OCPError:
            best = None
        if best is not None and best.means[2] < 1.0:
            return infeasible_lift(ins, float(best.means[2]), _active_limits(ins, best.x, best.u),
                                   res.stats["return_status"], res)
        return WingbeatInfeasible(
            f"{ins.name}: no hovering wingbeat found ({res.stats['return_status']} after "
            f"{res.stats['iterations']} iterations): the constraint that cannot be met is "
            f"'{worst}', {what} (violated by {viol[worst]:.3g})", res)

    # --- verification ---------------------------------------------------------------------

    def simulator(self, steps_per_interval: int) -> Simulator:
        return _simulator(self.insect, "actuator", self.N * steps_per_interval)

    def nlp_values(self, res) -> dict:
        """The NLP's own quadrature (Radau weights, collocation points) of the measured
        quantities at a CollocationResult, SI, to set beside the simulation."""
        N, d = self.N, self.degree
        v = np.repeat(res.u, d, axis=0)
        Wr, Pa, Pc = (a.full() for a in self._integrand.map(N * d)(
            res.xc.reshape(N * d, -1).T, v.T, res.tc.reshape(1, -1)))
        wts = np.tile(self.col.B[1:], N) / N
        return {"mean_wrench": Wr @ wts, "aero_power": float(Pa[0] @ wts),
                "positive_power": float(np.maximum(Pc, 0).sum(axis=0) @ wts),
                "actuator_power": float(Pc.sum(axis=0) @ wts)}


def verify_free(sol: WingbeatSolution, n_beats: int = 3, steps_per_interval: int = 4
                ) -> Verification:
    """Replay the optimal inputs in the compiled Simulator (saturating actuator, body fixed at
    the hover attitude), steps_per_interval RK4 steps per collocation interval, from the
    optimal x(0), for n_beats wingbeats."""
    prob = sol.problem
    sim = prob.simulator(steps_per_interval)
    U = np.tile(np.repeat(sol.u, steps_per_interval, axis=0), (n_beats, 1))
    x0 = np.r_[prob.xb, sol.x[0]]
    res = sim.run(n_beats, x0=x0, u=U)
    S = res.steps_per_beat
    scale = np.r_[np.tile([1.0, prob.omega, 1.0, prob.omega], 2)]
    xw = res.x[:, 12:20] / scale
    per = float(np.max(np.abs(xw[S] - xw[0])))
    drift = float(np.max(np.abs(xw[-1] - xw[-1 - S])))
    v = _measure(prob.insect, prob.model.thorax, res, "actuator replay of the optimal inputs",
                 n_beats, per, drift)
    sol.verification = v
    return v


# ---------------------------------------------------------------------------------------------
# Prescribed kinematics: a finite-dimensional NLP


@dataclass
class KinematicSolution:
    """The optimal kinematic parameters (kinematics_layout order, SI) and what they cost."""

    insect: str
    objective: str
    kinematics: dict
    u: np.ndarray
    free_parameters: list
    cost: float
    cost_si: float
    power_scale: float
    means: np.ndarray
    pitch: float  # rad, body pitch relative to the hover attitude (a decision, see the class)
    x_body: np.ndarray  # the body state it was evaluated at
    stroke_reach: float  # rad, max over wings of amplitude / 2 + |offset|
    peak_torque: float  # N m, max over the quadrature phases
    torque_limit: float
    n_phase: int
    stats: dict
    problem: object = field(repr=False, default=None)
    verification: Verification | None = None
    actuator_replay: Verification | None = None

    @property
    def torque_limit_active(self) -> bool:
        return self.peak_torque >= (1 - ACTIVE_TOL) * self.torque_limit

    def to_dict(self) -> dict:
        k = {n: (float(v) if "shape" in n else float(np.degrees(v)))
             for n, v in self.kinematics.items()}
        return {
            "insect": self.insect, "objective": self.objective, "kinematics_deg": k,
            "free_parameters": self.free_parameters, "cost": self.cost, "cost_SI": self.cost_si,
            "power_scale_W": self.power_scale,
            "mean_wrench_scaled": dict(zip(WRENCH, self.means.tolist(), strict=True)),
            "body_pitch_from_hover_attitude_deg": math.degrees(self.pitch),
            "peak_torque_N_m": self.peak_torque, "torque_limit_N_m": self.torque_limit,
            "torque_limit_active": self.torque_limit_active, "n_phase": self.n_phase,
            "solver": self.stats,
            "verification": None if self.verification is None else self.verification.to_dict(),
            "actuator_replay": (None if self.actuator_replay is None
                                else self.actuator_replay.to_dict()),
        }


class KinematicProblem:
    """The best hovering wingbeat within the kinematics family of kinematics.py."""

    def __init__(self, insect: vs.Insect, objective: str = "positive_power",
                 shapes: bool = False, n_phase: int = 64, u_nominal=None,
                 maximise_lift: bool = False):
        """shapes: also optimise stroke_shape and rotation_shape (within SHAPE_BOUNDS);
        otherwise they stay at the preset's values (near-sinusoidal for the blowfly MFI).
        maximise_lift: maximise the mean vertical force instead (the infeasibility
        diagnostic)."""
        self.maximise_lift = maximise_lift
        self.u_nominal = u_nominal
        _check_objective(objective)
        ins = insect
        self.insect, self.objective, self.shapes, self.n_phase = ins, objective, shapes, n_phase
        self.model = vs.FlightModel(ins, drive="prescribed", body_fixed=True)
        self.lim = ins.actuator.torque_limit
        self.p_ref = power_scale(ins)
        self.eps = EPS_FRACTION * self.p_ref
        self.xb = hover_attitude(ins)
        lay = kinematics_layout()
        self.nominal = (np.array(nominal_parameters(ins)) if u_nominal is None
                        else np.asarray(u_nominal, float))
        names = KIN_PARAMS + (KIN_SHAPES if shapes else ())
        self.free = [f"{n}_{w}" for w in ("left", "right") for n in names]
        # the body pitch (deviation from the hover attitude) is a decision too: with the
        # hinge above the centre of mass, the mean forward force and pitch torque of this
        # family both depend on the fore-aft asymmetry (the stroke offsets) alone, so with the
        # attitude fixed the two equalities have a rank-deficient Jacobian (LICQ fails at every
        # fore-aft symmetric point and IPOPT stalls); tilting the body decouples them. At a
        # symmetric optimum the pitch comes out zero (reported).
        z = ca.SX.sym("z", len(self.free) + 1)
        pitch = z[-1]
        u = [ca.SX(float(v)) for v in self.nominal]
        for i, n in enumerate(self.free):
            u[lay.index(n)] = z[i]
        u = ca.vertcat(*u)
        xb = ca.DM(self.xb) + ca.vertcat(ca.DM.zeros(4), pitch, ca.DM.zeros(7))
        Y, _ = phase_sample_function(self.model, n_phase)(xb, u, self.model.p0)
        out = self.model.output
        rows = lambda names: ca.vertcat(*[Y[out.index(n), :] for n in names])  # noqa: E731
        R = euler_to_rotation(xb[3], xb[4], xb[5])
        wrench = _scaled_wrench(ins, R, ca.sum2(rows(WRENCH)) / n_phase)
        ua = rows([f"u_{c}" for c in CHANNELS])
        dq = rows(["stroke_rate_l", "rotation_rate_l", "stroke_rate_r", "rotation_rate_r"])
        integrand = _objective_expr(objective, ins, self.model.thorax.T0, ua, dq,
                                    rows(["aero_power"]), self.eps, self.p_ref)
        cost = -wrench[2] if maximise_lift else ca.sum2(integrand) / n_phase
        amp = [u[lay.index(f"amplitude_{w}")] for w in ("left", "right")]
        off = [u[lay.index(f"offset_{w}")] for w in ("left", "right")]
        reach = ca.vertcat(*[a / 2 + s * o for a, o in zip(amp, off, strict=True)
                             for s in (1, -1)])
        self.groups = {"means": slice(0, 6), "torque limit": slice(6, 6 + 4 * n_phase),
                       "stroke range": slice(6 + 4 * n_phase, 10 + 4 * n_phase)}
        g = ca.vertcat(wrench - HOVER_TARGET, ca.vec((ua / self.lim).T), reach)
        self.lbg = np.r_[np.zeros(6), -np.ones(4 * n_phase), -np.inf * np.ones(4)]
        if maximise_lift:
            self.lbg[2] = -1.0  # mean vertical force >= 0
        self.ubg = np.r_[np.zeros(6), np.ones(4 * n_phase),
                         ins.limits.stroke_max * np.ones(4)]
        lo, hi = self.model.input_bounds()
        self.lbx = np.array([SHAPE_BOUNDS[n.rsplit("_", 1)[0]][0]
                             if n.rsplit("_", 1)[0] in SHAPE_BOUNDS else lo[lay.index(n)]
                             for n in self.free])
        self.ubx = np.array([SHAPE_BOUNDS[n.rsplit("_", 1)[0]][1]
                             if n.rsplit("_", 1)[0] in SHAPE_BOUNDS else hi[lay.index(n)]
                             for n in self.free])
        self.lbx = np.r_[self.lbx, -PITCH_RANGE]
        self.ubx = np.r_[self.ubx, PITCH_RANGE]
        self.z0 = np.clip([self.nominal[lay.index(n)] for n in self.free] + [0.0],
                          self.lbx, self.ubx)
        self.solver = ca.nlpsol("kinematic_wingbeat", "ipopt", {"x": z, "f": cost, "g": g},
                                {"ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-10,
                                           "max_iter": 300}, "print_time": False})
        self._eval = ca.Function("eval", [z], [u, wrench, ca.mmax(ca.fabs(ua)), g, xb])

    def solve(self, warm: KinematicSolution | None = None) -> KinematicSolution:
        t0 = time.perf_counter()
        z0 = self.z0 if warm is None else np.array(
            [warm.kinematics[n] for n in self.free] + [warm.pitch])
        sol = self.solver(x0=z0, lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        st = self.solver.stats()
        wall = time.perf_counter() - t0
        z = sol["x"].full().ravel()
        u, wrench, peak, g, xb = (v.full().ravel() for v in self._eval(z))
        viol = {k: float(np.max(np.maximum(np.maximum(self.lbg[s] - g[s], g[s] - self.ubg[s]),
                                           0))) for k, s in self.groups.items()}
        if not st["success"] and max(viol.values()) > 1e-6:
            worst = max(viol, key=viol.get)
            if not self.maximise_lift and worst == "means":
                try:
                    best = KinematicProblem(self.insect, self.objective, self.shapes,
                                            self.n_phase, self.u_nominal, True).solve()
                except WingbeatInfeasible:
                    best = None
                if best is not None and best.means[2] < 1.0:
                    active = ([f"the torque limit {self.lim * 1e6:g} uN m"]
                              if best.torque_limit_active else [])
                    if best.stroke_reach >= self.insect.limits.stroke_max - 1e-3:
                        active.append(f"the stroke range "
                                      f"+-{math.degrees(self.insect.limits.stroke_max):g} deg")
                    e = infeasible_lift(self.insect, float(best.means[2]), active,
                                        st["return_status"])
                    raise WingbeatInfeasible(str(e).replace(
                        "cannot hover:", "cannot hover with kinematics of this family:"))
            raise WingbeatInfeasible(
                f"{self.insect.name}: no hovering wingbeat in the kinematics family "
                f"({st['return_status']} after {st['iter_count']} iterations): the constraint "
                f"that cannot be met is '{worst}', {GROUP_MEANING[worst]} (violated by "
                f"{viol[worst]:.3g}; mean lift {wrench[2] * 100:.1f} % of the weight)")
        cost = float(sol["f"])
        return KinematicSolution(
            insect=self.insect.name, objective=self.objective,
            kinematics=kinematics_layout().to_dict(u), u=u, free_parameters=self.free,
            cost=cost,
            cost_si=cost * (1.0 if self.objective == "input_energy" else self.p_ref),
            power_scale=self.p_ref, means=wrench, pitch=float(z[-1]), x_body=xb,
            stroke_reach=float(np.max(g[self.groups["stroke range"]])),
            peak_torque=float(peak[0]),
            torque_limit=self.lim, n_phase=self.n_phase,
            stats={"return_status": st["return_status"], "iterations": st["iter_count"],
                   "wall_s": wall, "violations": viol}, problem=self)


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
    mp = vs.FlightModel(ins, drive="prescribed", body_fixed=True)
    res = _simulator(ins, "prescribed", steps_per_beat).run(1, x0=xb, u=u)
    presc = _measure(ins, mp.thorax, res, "prescribed kinematics", 1, None, None)
    if not replay:
        return presc, None
    f = ins.kinematics.frequency
    S = steps_per_beat
    mid = (np.arange(S) + 0.5) / (S * f)
    r = mp.function.map(S).call({"x": xb, "u": u, "p": mp.p0, "t": mid[None, :]})
    U = np.tile(r["actuator_torque"].full().T, (n_beats, 1))
    ev = mp.evaluate(x=xb, u=u, t=0.0)
    q, dq = ev["wing_q"], ev["wing_dq"]
    xw0 = np.array([q[0], dq[0], q[1], dq[1], q[2], dq[2], q[3], dq[3]])
    out = _simulator(ins, "actuator", S).run(n_beats, x0=np.r_[xb, xw0], u=U)
    scale = np.tile([1.0, 2 * np.pi * f, 1.0, 2 * np.pi * f], 2)
    xw = out.x[:, 12:20] / scale
    rep = _measure(ins, mp.thorax, out, "actuator replay of the inverse-dynamics inputs",
                   n_beats, float(np.max(np.abs(xw[S] - xw[0]))),
                   float(np.max(np.abs(xw[-1] - xw[-1 - S]))))
    return presc, rep


def verify_kinematic(sol: KinematicSolution, steps_per_beat: int = 160,
                     replay: bool = True, n_beats: int = 3) -> Verification:
    """measure_kinematics of the optimum at its body state; sets sol.verification and
    sol.actuator_replay."""
    sol.verification, sol.actuator_replay = measure_kinematics(
        sol.problem.insect, sol.u, sol.x_body, steps_per_beat, replay, n_beats)
    return sol.verification


# ---------------------------------------------------------------------------------------------
# Refinement and the whole study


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
    tt = np.linspace(0, 1, 8 * fine_p.N, endpoint=False)
    a = p.col.state_at(sol.result, tt)
    b = fine_p.col.state_at(fine.result, tt)
    if p.symmetric:
        a, b = np.c_[a, a], np.c_[b, b]
    ds = np.abs(a - b)
    return Refinement(
        n_intervals=(p.N, fine_p.N), cost=(sol.cost, fine.cost),
        positive_power=(sol.verification.positive_power, fine.verification.positive_power),
        measured=(sol.verification.measure(p.objective), fine.verification.measure(p.objective)),
        max_stroke_difference=float(ds[:, [0, 4]].max()),
        max_rotation_difference=float(ds[:, [2, 6]].max()),
        iterations=(sol.stats["iterations"], fine.stats["iterations"]),
        wall_s=(sol.stats["total_s"], fine.stats["total_s"])), fine


@dataclass
class WingbeatReport:
    """The study of one vehicle and objective: the free optimum, the best kinematics-family
    trim, optionally a reference trim (e.g. ocp.trim.hover_trim) measured the same way,
    the refinement, and the solve times."""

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


def run_wingbeat_study(insect: vs.Insect, objective: str = "positive_power",
                       n_intervals: int = 40, degree: int = 3, scheme: str = "radau",
                       symmetric: bool = False, shapes: bool = False, refine: bool = True,
                       n_beats: int = 3, steps_per_interval: int = 4,
                       measure_warm: bool = True, reference=None) -> WingbeatReport:
    """The optimal free hovering wingbeat and the best kinematics-family trim, both verified
    by simulation; with refine, the free optimum again at 2 n_intervals; with measure_warm, a
    warm-started re-solve of the free problem for a 1 % heavier vehicle (for its timing).
    reference: (name, kinematics u, body state) of a trim to measure beside them (ocp does not
    compute trims; ocp.trim.hover_trim does)."""
    _check_objective(objective)
    timings = {}
    t0 = time.perf_counter()
    prob = WingbeatProblem(insect, objective, n_intervals, degree, scheme, symmetric)
    free = prob.solve()
    timings["free_cold_s"] = time.perf_counter() - t0
    timings["free_cold_solve_s"] = free.stats["wall_s"]
    timings["free_cold_iterations"] = free.stats["iterations"]
    if measure_warm:
        t1 = time.perf_counter()
        heavier = insect.replace("body.mass_mg", insect.body.mass * 1e6 * 1.01)
        hp = WingbeatProblem(heavier, objective, n_intervals, degree, scheme, symmetric)
        warm = hp.solve(warm=free)
        timings["free_warm_s"] = time.perf_counter() - t1
        timings["free_warm_solve_s"] = warm.stats["wall_s"]
        timings["free_warm_iterations"] = warm.stats["iterations"]
        timings["free_warm_request"] = "the same vehicle 1 % heavier, from the optimum"
    t1 = time.perf_counter()
    verify_free(free, n_beats, steps_per_interval)
    timings["free_verification_s"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    kin = KinematicProblem(insect, objective, shapes=shapes).solve()
    timings["kinematic_s"] = time.perf_counter() - t1
    timings["kinematic_iterations"] = kin.stats["iterations"]
    S = n_intervals * steps_per_interval
    verify_kinematic(kin, steps_per_beat=S, n_beats=n_beats)
    ref = None
    if reference is not None:
        name, u_ref, x_ref = reference
        presc, rep = measure_kinematics(insect, u_ref, x_ref, S, True, n_beats)
        ref = {"name": name, "u": np.asarray(u_ref, float), "x_body": np.asarray(x_ref, float),
               "prescribed": presc, "replay": rep}
    refinement = None
    if refine:
        t1 = time.perf_counter()
        refinement, _ = refinement_study(free, min(n_beats, 2), steps_per_interval)
        timings["refinement_s"] = time.perf_counter() - t1
    timings["total_s"] = time.perf_counter() - t0
    return WingbeatReport(insect=insect.name, objective=objective, weight=insect.weight,
                          mass=insect.body.mass, torque_limit=insect.actuator.torque_limit,
                          free=free, kinematic=kin, refinement=refinement, timings=timings,
                          reference=ref)
