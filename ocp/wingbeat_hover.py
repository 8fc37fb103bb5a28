"""What a hovering wingbeat must do and what it costs: the problem both wingbeat solvers state.

Both the free wing motion (ocp.wingbeat.WingbeatProblem) and the kinematics family
(ocp.wingbeat_kinematic.KinematicProblem) hold the body at its hover attitude (pitched nose-up by
the stroke-plane angle, so the stroke plane is horizontal) and ask for

    (1/T) int F_inertial dt = (0, 0, W),   (1/T) int tau_body dt = 0      (hover: mean wrench)

with forces entering as F / W and torques as tau / (W L) (L the wing length): `WRENCH` names the
six scaled components, `HOVER_TARGET` is their required value.

Objectives (each divided by the power scale P_ref below, so costs are O(1)):

- "positive_power": mean of sum_i max(P_i, 0) over the four actuator channels, P_i = (T0 u)_i
  q'_i, smoothed as (P + sqrt(P^2 + eps^2)) / 2 with eps = EPS_FRACTION * P_ref. The smooth
  max exceeds max(P, 0) by at most eps / 2 per channel (at P = 0), so the cost overestimates
  the sharp positive power by at most 2 eps = 2 % of P_ref; the verification reports the sharp
  value. (An actuator that cannot store energy pays for positive work only.)
- "aero_power": mean aerodynamic power (the model's aero_power output, both wings).
- "input_energy": mean of sum_i (u_i / u_max)^2 (dimensionless).

P_ref is the ideal induced power of hover (Rankine-Froude momentum theory, Ellington 1984,
Phil. Trans. R. Soc. B 305 Part V): W^1.5 / sqrt(2 rho A) over the disk A = Phi L^2 that the
two wings sweep at the preset's nominal stroke amplitude Phi: 1.4 mW for the blowfly MFI (whose
optimal wingbeats need 3-10 mW). It is a scale known before any solve, not a result.

An infeasible request raises WingbeatInfeasible (an OCPError) naming the constraint that cannot
be met; when that is the lift, `infeasible_lift` words the message with the largest mean
vertical force the actuators can make.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

import vifs_sym as vs
from vifs_sym.body import BODY
from vifs_sym.layout import Layout

from .collocation import OCPError

OBJECTIVES = ("positive_power", "aero_power", "input_energy")
EPS_FRACTION = 0.01  # smoothing of max(P, 0), as a fraction of P_ref
ACTIVE_TOL = 1e-3  # |u| >= (1 - ACTIVE_TOL) u_max counts as "at the limit"

# The names FlightModel gives the wing states and outputs, per wing (left, right).
SIDES = ("l", "r")
STROKE_ANGLES = [f"stroke_{s}" for s in SIDES]
ROTATION_ANGLES = [f"rotation_{s}" for s in SIDES]
STROKE_RATES = [f"stroke_rate_{s}" for s in SIDES]
WING_ANGLES = [f"{q}_{s}" for s in SIDES for q in ("stroke", "rotation")]  # channel order
WING_RATES = [f"{q}_rate_{s}" for s in SIDES for q in ("stroke", "rotation")]  # channel order
# The four actuator channels, by wing: the inputs of FlightModel(drive="actuator") (and every
# model's actuator-torque outputs). Reports name a channel without the "u_".
TORQUES = Layout([(f"wing_{s}", [f"u_stroke_{s}", f"u_rotation_{s}"]) for s in SIDES])
CHANNELS = tuple(n.removeprefix("u_") for n in TORQUES.names)

# The six wingbeat means that hover balances: inertial force / W, body torque / (W L), with
# the names (and order) of FlightModel's wrench output.
WRENCH = Layout([("force", ["force_x", "force_y", "force_z"]),
                 ("torque", ["torque_x", "torque_y", "torque_z"])])
LONGITUDINAL = ["force_x", "force_z", "torque_y"]  # what mirror-symmetric motion leaves
BESIDES_LIFT = [n for n in WRENCH.names if n != "force_z"]  # the means hover keeps at zero
HOVER_TARGET = WRENCH.from_dict({"force_z": 1.0})

GROUP_MEANING = {
    "means": "the mean-wrench balance (mean lift = weight, other forces and torques zero)",
    "variable bounds": "the torque limit or the stroke/rotation range",
    "dynamics": "the thorax dynamics", "continuity": "the thorax dynamics",
    "periodicity": "periodicity of the wing motion",
    "torque limit": "the torque limit at every phase", "stroke range": "the stroke range",
}


class WingbeatInfeasible(OCPError):
    """No hovering wingbeat meets the constraints; the message names the one that fails."""


def hover_attitude(ins: vs.Insect) -> np.ndarray:
    """The 12 body states of hover: at rest, pitched nose-up by the stroke-plane angle (so the
    stroke plane is horizontal)."""
    return BODY.set(np.zeros(BODY.size), "pitch", -ins.body.stroke_plane_angle)


def power_scale(ins: vs.Insect) -> float:
    """P_ref = W^1.5 / sqrt(2 rho Phi L^2): the ideal (Rankine-Froude) induced power of hover
    over the disk the wings sweep at the nominal amplitude Phi (W)."""
    disk = max(ins.kinematics.stroke_amplitude, 1e-3) * ins.wing.length**2
    return ins.weight**1.5 / math.sqrt(2 * ins.environment.air_density * disk)


def wing_state_scale(names, frequency: float) -> np.ndarray:
    """The natural unit of each named wing state: 1 rad for the angles, 2 pi f rad/s for the
    rates (a rate divided by it is the angle's amplitude for a sinusoid)."""
    return np.array([2 * math.pi * frequency if n in WING_RATES else 1.0 for n in names])


def channel_powers(T0: np.ndarray, u, dq):
    """P_i = (T0 u_w)_j q'_j of the four channels (a list, TORQUES order): u and dq have one
    row per channel in TORQUES order (dq: WING_RATES), one column per sample. Works on CasADi
    expressions and NumPy arrays."""
    T0 = np.asarray(T0)
    rows = []
    for wing, _ in TORQUES.blocks:
        i = TORQUES.indices(wing)  # this wing's stroke and rotation channels
        # explicit [row, :] indexing: a CasADi matrix indexed by one index is read linearly
        u_stroke, u_rotation = u[i[0], :], u[i[1], :]
        for j, k in enumerate(i):
            rows.append((T0[j, 0] * u_stroke + T0[j, 1] * u_rotation) * dq[k, :])
    return rows


def _smooth_pos(P, eps):
    return (P + ca.sqrt(P**2 + eps**2)) / 2


def check_objective(objective: str):
    if objective not in OBJECTIVES:
        raise ValueError(f"objective = {objective!r}; expected one of {OBJECTIVES}")


def objective_integrand(objective: str, ins: vs.Insect, T0, u, dq, aero_power, eps: float,
                        p_ref: float):
    """The objective integrand (its wingbeat mean is the cost), dimensionless; u, dq as in
    channel_powers."""
    check_objective(objective)
    if objective == "positive_power":
        return sum(_smooth_pos(P, eps) for P in channel_powers(T0, u, dq)) / p_ref
    if objective == "aero_power":
        return aero_power / p_ref
    return ca.sumsqr(u / ins.actuator.torque_limit)


def scaled_wrench(ins: vs.Insect, R, wrench):
    """The WRENCH vector (inertial force / W, body torque / (W L)) of the model's body-frame
    wrench, for a body at rotation R."""
    W, L = ins.weight, ins.wing.length
    return ca.vertcat(R @ WRENCH.get(wrench, "force") / W, WRENCH.get(wrench, "torque") / (W * L))


def limits_reached(ins: vs.Insect, torque: bool = False, channels=(), stroke: bool = False,
                   rotation: bool = False) -> list[str]:
    """The limits a wingbeat reaches, in words: the torque limit (naming the channels when
    given), the stroke range, the rotation range."""
    lim, lm = ins.actuator.torque_limit, ins.limits
    out = []
    if torque or channels:
        which = f" (inputs {', '.join(channels)})" if channels else ""
        out.append(f"the torque limit {lim * 1e6:g} uN m{which}")
    if stroke:
        out.append(f"the stroke range +-{math.degrees(lm.stroke_max):g} deg")
    if rotation:
        out.append(f"the rotation range +-{math.degrees(lm.rotation_max):g} deg")
    return out


def infeasible_lift(ins: vs.Insect, f_max: float, active: list[str], status: str, result=None,
                    family: str = "") -> WingbeatInfeasible:
    """The error of a vehicle too heavy for its wings and actuators (family: " with kinematics
    of this family" when the search was restricted to it)."""
    e = WingbeatInfeasible(
        f"{ins.name}: cannot hover{family}: the mean lift cannot reach the weight "
        f"{ins.weight * 1e3:.4g} mN ({ins.body.mass * 1e6:.4g} mg); the most these wings and "
        f"actuators make is {f_max * 100:.1f} % of it (enough for {f_max * ins.body.mass * 1e6:.4g}"
        f" mg), limited by {' and '.join(active) or 'the constraints together'}; the constraints "
        f"that cannot be met together are the mean-wrench balance ('means') and the torque "
        f"and stroke bounds (IPOPT: {status})", result)
    e.max_lift_fraction = f_max
    return e
