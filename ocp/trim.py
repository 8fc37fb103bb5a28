"""Hover trim: the wing kinematics and body attitude at which the vehicle hovers, and its
forward-flight counterpart at a given airspeed.

1. `hover_trim` (averaged model). Decision: per wing amplitude, stroke offset, mid-stroke angle
   of attack and rotation timing (the stroke and rotation shapes stay at the preset's values), and
   the body's roll and pitch. At zero velocity and rate, the wingbeat-mean body accelerations must
   vanish (force and torque balance, 6 equations); among the solutions we take the one closest to
   the nominal kinematics. Inequalities: the actuator input the thorax needs (inverse dynamics, at
   every quadrature phase) stays inside the torque limit, the stroke inside its mechanical range.
   IPOPT solves it; a Newton polish on the balance equations then brings the residual to round-off.
   `speed` > 0 trims steady level forward flight at that airspeed (`forward_trim` frees the
   rotation offset too, which lets the down- and upstroke angles of attack differ, and takes the
   least actuator power instead of the closest to nominal); `power_curve` runs it over speeds.
   The trim's body velocity is zero and the air moves at -U along inertial x
   (vifs_sym.forward: flying at U in still air is the same problem).
2. `periodic_orbit` (full flapping model). Hover of the time-periodic model is a periodic orbit:
   the body state after one wingbeat equals the state before it. Single shooting over one wingbeat
   with the model's RK4 step, unknowns the initial body state (position and yaw fixed at 0) and the
   kinematics, closest to the averaged trim; the result's periodicity residual is reported.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

import vifs_sym as vs
from vifs_sym.averaging import AveragedModel, phase_mean
from vifs_sym.body import BODY
from vifs_sym.controls import (
    CONTROLS,
    ControlMap,
    control_bounds,
    rotation_extents,
    stroke_extents,
)
from vifs_sym.forward import advance_ratio, forward_flight
from vifs_sym.integrators import one_beat_map
from vifs_sym.kinematics import kinematics_layout
from vifs_sym.protocol import Model

BALANCE = ("vx", "vy", "vz", "wx", "wy", "wz")


class TrimError(RuntimeError):
    """No hover trim was found; the message says which requirement could not be met."""


@dataclass
class TrimResult:
    insect: str
    kinematics: dict[str, float]  # the 20 kinematic parameters (SI: rad)
    u: np.ndarray  # the same as a vector (kinematics_layout order)
    x: np.ndarray  # trimmed body state (BODY layout; roll, pitch set, all else 0)
    residual: float  # max |wingbeat-mean body acceleration| (m/s^2 and rad/s^2)
    residual_relative: float  # residual of forces / weight, torques / (weight * wing length)
    mean_lift: float
    weight: float
    aero_power: float  # W, both wings, wingbeat mean
    actuator_power: float  # W, mechanical input power of both actuators, wingbeat mean
    peak_actuator_torque: float  # N m, max over wings, axes and phases
    torque_limit: float
    torque_limit_active: bool
    solver: dict = field(default_factory=dict)

    mass: float = float("nan")
    speed: float = 0.0  # m/s, level forward flight relative to the air (0: hover)

    @property
    def power_per_mass(self) -> float:
        return self.actuator_power / self.mass

    def to_dict(self) -> dict:
        k = {n: float(np.degrees(v)) if not n.startswith(("stroke_shape", "rotation_shape"))
             else float(v) for n, v in self.kinematics.items()}
        return {
            "insect": self.insect,
            "speed_m_s": self.speed,
            "kinematics_deg": k,
            "roll_deg": float(np.degrees(BODY.get(self.x, "roll"))),
            "pitch_deg": float(np.degrees(BODY.get(self.x, "pitch"))),
            "residual_max_accel": self.residual,
            "residual_relative": self.residual_relative,
            "mean_lift_N": self.mean_lift,
            "weight_N": self.weight,
            "aero_power_W": self.aero_power,
            "actuator_power_W": self.actuator_power,
            "actuator_power_per_body_mass_W_per_kg": self.power_per_mass,
            "peak_actuator_torque_Nm": self.peak_actuator_torque,
            "torque_limit_Nm": self.torque_limit,
            "torque_limit_active": self.torque_limit_active,
            "solver": self.solver,
        }


def hover_trim(insect: vs.Insect, n_phase: int = 48, u_nominal=None,
               tol: float = 1e-10, speed: float = 0.0, free=None,
               objective: str = "nominal", torque_limit: bool = True) -> TrimResult:
    """speed: airspeed (m/s) of steady level forward flight; free: the kinematic parameters
    solved for (default CONTROLS); objective "nominal" (closest to the nominal kinematics) or
    "power" (least wingbeat-mean actuator power, closeness to nominal a tie-breaker);
    torque_limit False: the thorax's input is not bounded (what the aerodynamics ask of an
    unlimited actuator; the result still reports the peak input against the limit)."""
    if objective not in ("nominal", "power"):
        raise ValueError(f"objective = {objective!r}; expected 'nominal' or 'power'")
    insect = forward_flight(insect, speed)
    model = vs.FlightModel(insect, drive="prescribed")
    p = model.p0
    nominal = model.u0 if u_nominal is None else np.asarray(u_nominal, float)
    controls = ControlMap(nominal, free)
    avg = AveragedModel(insect, n_phase, controls)
    z = ca.SX.sym("z", len(controls.names))
    u_of_z = controls.expr(z)
    roll, pitch = ca.SX.sym("roll"), ca.SX.sym("pitch")
    x = ca.SX.zeros(BODY.size)
    x[BODY.index("roll")], x[BODY.index("pitch")] = roll, pitch
    Y, XDOT = avg.samples(x, z, p)
    xdot_mean = phase_mean(XDOT)
    L, lim = insect.wing.length, insect.actuator.torque_limit
    g = insect.environment.gravity
    # balance in units of g and g / L, so force and torque residuals are comparable
    balance = ca.vertcat(BODY.get(xdot_mean, "velocity") / g,
                         BODY.get(xdot_mean, "angular_velocity") * L / g)
    lay_y = model.output
    torques = ca.vertcat(*[Y[lay_y.index(n), :].T for n in lay_y.names
                           if n.startswith(("u_stroke", "u_rotation"))])
    lay_u = kinematics_layout()
    lim_k = insect.limits
    mech = ca.vertcat(stroke_extents(z, controls.layout) / lim_k.stroke_max,
                      rotation_extents(u_of_z) / lim_k.rotation_max)
    w_vec = ca.vertcat(z, roll, pitch)
    z0 = controls.z_base
    dev = z - z0
    cost = ca.sumsqr(dev) + ca.sumsqr(ca.vertcat(roll, pitch))
    if objective == "power":
        # scale: the weight carried at the mean wing-tip speed of the nominal stroke
        k = insect.kinematics
        p_ref = insect.weight * 2 * k.stroke_amplitude * k.frequency * insect.wing.length
        power = phase_mean(Y[lay_y.index("actuator_power"), :])
        cost = power / p_ref + 1e-3 * cost
    g_all = ca.vertcat(balance, torques / lim, mech)
    n_bal, n_tq = balance.numel(), torques.numel()
    reach = 1.0 if torque_limit else np.inf
    lbg = np.r_[np.zeros(n_bal), -reach * np.ones(n_tq), -np.inf * np.ones(mech.numel())]
    ubg = np.r_[np.zeros(n_bal), reach * np.ones(n_tq), np.ones(mech.numel())]
    lo, hi = control_bounds(insect, controls.names)
    lbx = np.r_[lo, -np.pi / 3, -np.pi / 2.2]
    ubx = np.r_[hi, np.pi / 3, np.pi / 2.2]
    solver = ca.nlpsol("trim", "ipopt", {"x": w_vec, "f": cost, "g": g_all},
                       {"ipopt": {"print_level": 0, "sb": "yes", "tol": tol, "constr_viol_tol": tol,
                                  "max_iter": 300}, "print_time": False})
    sol = solver(x0=np.r_[z0, 0.0, 0.0], lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    stats = solver.stats()
    wopt = sol["x"].full().ravel()
    gval = sol["g"].full().ravel()
    viol = max(np.max(np.abs(gval[:n_bal])),
               np.max(np.maximum(np.abs(gval[n_bal:n_bal + n_tq]) - reach, 0)))
    if not stats["success"] and viol > 1e-6:
        worst = []
        if np.max(np.abs(gval[:n_bal])) > 1e-6:
            k = int(np.argmax(np.abs(gval[:n_bal])))
            worst.append(f"the {'force' if k < 3 else 'torque'} balance ({BALANCE[k]}' = "
                         f"{gval[k]:.3g} in units of g{'' if k < 3 else '/L'})")
        peak = np.max(np.abs(gval[n_bal:n_bal + n_tq]))
        if peak > reach + 1e-6:
            worst.append(f"the torque limit (peak input {peak:.3g} x {lim * 1e6:g} uN m)")
        flight = "hover trim" if speed == 0 else f"trim at {speed:g} m/s"
        raise TrimError(
            f"{insect.name}: no {flight} found ({stats['return_status']}); cannot meet "
            + " and ".join(worst or ["the constraints"])
            + _what_binds(insect, at_torque_limit=peak > reach - 1e-3,
                          at_stroke_limit=bool(mech.numel()) and
                          float(np.max(gval[n_bal + n_tq:])) > 1 - 1e-3)
            + ("" if speed == 0 else " at this speed")
        )
    # Newton polish of the balance equations on (amplitudes, pitch-related offsets, roll, pitch),
    # keeping the rest at the IPOPT optimum, drives the residual to round-off.
    wopt = _polish(w_vec, balance, wopt)
    F = ca.Function("eval", [w_vec], [balance, torques, u_of_z, Y, xdot_mean])
    bal, tq, u_opt, Yv, xdm = (v.full() for v in F(wopt))
    u_opt = u_opt.ravel()
    Yv = Yv.T  # (n, ny)
    xt = BODY.from_dict({"roll": wopt[-2], "pitch": wopt[-1]})
    mean = Yv.mean(axis=0)
    peak = float(np.max(np.abs(tq)))
    return TrimResult(
        insect=insect.name, kinematics=lay_u.to_dict(u_opt), u=u_opt, x=xt,
        residual=float(np.max(np.abs(BODY.get(xdm.ravel(), ["velocity", "angular_velocity"])))),
        residual_relative=float(np.max(np.abs(bal))),
        mean_lift=float(mean[lay_y.index("lift_l")] + mean[lay_y.index("lift_r")]),
        weight=insect.weight,
        aero_power=float(mean[lay_y.index("aero_power")]),
        actuator_power=float(mean[lay_y.index("actuator_power")]),
        peak_actuator_torque=peak, torque_limit=lim,
        torque_limit_active=bool(peak > lim * (1 - 1e-4)), mass=insect.body.mass, speed=speed,
        solver={"status": stats["return_status"], "iterations": stats["iter_count"],
                "n_phase": n_phase},
    )


def _what_binds(insect: vs.Insect, at_torque_limit: bool, at_stroke_limit: bool) -> str:
    """What binds where no trim is found. The thorax is a resonator: away from its resonance
    the torque limit drives less stroke (at Q = 3, for the same stroke a wingbeat 20 % below it
    needs 1.4 times the input, 20 % above 1.6 times: the second-order peak of
    params.damping_for_peak), so a point off resonance fails where the weight alone would not."""
    if at_torque_limit:
        f, f0 = insect.kinematics.frequency, insect.actuator.resonance_freq
        off = f / f0 - 1
        if abs(off) > 0.02:
            return (f"; the torque limit binds: the wingbeat ({f:g} Hz) is {100 * abs(off):.0f} % "
                    f"{'above' if off > 0 else 'below'} the thorax's resonance ({f0:g} Hz), "
                    "where the limit drives less stroke")
        return ("; the torque limit binds at the thorax's resonance: the thorax is too weak "
                "for this vehicle")
    if at_stroke_limit:
        return "; the stroke or rotation is at its mechanical limit"
    return "; the vehicle may be too heavy for its wings or actuators"


def _polish(w_vec, balance, w0, iterations: int = 5):
    """Gauss-Newton steps on balance(w) = 0 (minimum-norm), from the IPOPT solution."""
    J = ca.Function("J", [w_vec], [balance, ca.jacobian(balance, w_vec)])
    w = w0.copy()
    for _ in range(iterations):
        r, Jv = (v.full() for v in J(w))
        if np.max(np.abs(r)) < 1e-15:
            break
        w = w - np.linalg.lstsq(Jv, r.ravel(), rcond=None)[0]
    return w


@dataclass
class PeriodicOrbit:
    x0: np.ndarray  # state of the periodic hover orbit at phase 0 (the model's state layout)
    u: np.ndarray  # kinematics (20, kinematics_layout)
    residual: float  # max |x(T) - x(0)| over the states
    steps_per_beat: int
    solver: dict = field(default_factory=dict)
    drive: str = "prescribed"  # of the model the orbit is of

    def to_dict(self) -> dict:
        return {"x0": self.x0.tolist(), "u": self.u.tolist(),
                "periodicity_residual": self.residual, "steps_per_beat": self.steps_per_beat,
                "drive": self.drive, "solver": self.solver}


def _orbit_scale(model: Model, insect) -> np.ndarray:
    """Sizes that make the one-wingbeat gaps of every state comparable: m, rad, m/s, rad/s
    over one wingbeat for the body; rad and rad per radian of phase for the wings."""
    L, g = insect.wing.length, insect.environment.gravity
    f = insect.kinematics.frequency
    T = 1 / f
    body = BODY.set(np.ones(BODY.size), "position", L)
    BODY.set(body, "velocity", g * T)
    BODY.set(body, "angular_velocity", g * T / L)
    scale = np.ones(model.nx)
    model.state.set(scale, BODY.names, body)
    rates = [n for n in model.state.names if n.startswith(("stroke_rate_", "rotation_rate_"))]
    if rates:
        model.state.set(scale, rates, 2 * np.pi * f)
    return scale


def periodic_orbit(insect: vs.Insect, trim: TrimResult, steps_per_beat: int = 40,
                   tol: float = 1e-13, max_iter: int = 20, model=None) -> PeriodicOrbit:
    """The periodic hover orbit near the averaged trim: minimum-norm Newton steps on the
    (scaled) periodicity gap, in the initial state and the trim's control parameters.

    model: None, the prescribed-kinematics model (the body's 12 states); or a
    vifs_sym.generator.CommandedModel (the wings driven through the thorax by the
    wing-trajectory generator, the command held at every wingbeat), whose orbit includes the
    wing states (and any sensor states). Position and yaw stay at 0: hover is invariant in them."""
    commanded = model is not None
    if not commanded:
        model = vs.FlightModel(insect, drive="prescribed")
        controls = ControlMap(trim.u)
    else:
        controls = model.controls
    flow = one_beat_map(model, steps_per_beat)
    free = [i for i, n in enumerate(model.state.names) if n not in ("x", "y", "z", "yaw")]
    xs = ca.SX.sym("xs", len(free))
    z = ca.SX.sym("z", len(CONTROLS))
    u_of_z = (ca.vertcat(z, z, 0) if commanded else controls.expr(z))
    x0 = ca.SX.zeros(model.nx)
    for i, j in enumerate(free):
        x0[j] = xs[i]
    gap = flow(x0, u_of_z, model.p0) - x0
    scale = _orbit_scale(model, insect)
    w = ca.vertcat(xs, z)
    F = ca.Function("orbit_newton", [w], [gap / scale, ca.jacobian(gap / scale, w), gap])
    x_guess = (model.reference_state(controls.z_base, trim.x) if commanded else trim.x)
    w_k = np.r_[x_guess[free], controls.z_base]
    D = np.r_[1e3 * np.ones(len(free)), np.ones(len(CONTROLS))]
    history = []
    for _ in range(max_iter):
        r, J, _ = (v.full() for v in F(w_k))
        history.append(float(np.max(np.abs(r))))
        if history[-1] < tol:
            break
        if not (np.isfinite(r).all() and np.isfinite(J).all()):
            # the flow left the model's domain (a vehicle far from hover, e.g. a 0.01 mg body
            # on blowfly wings): no orbit here, and LAPACK must not be handed NaN
            history[-1] = float("inf")
            break
        # weighted minimum-norm step: the initial state is cheap to move, the kinematics not
        w_k = w_k - D * np.linalg.lstsq(J * D, r.ravel(), rcond=None)[0]
    res = F(w_k)[2].full().ravel()
    u = controls.kinematics(w_k[len(free):])
    x0v = np.zeros(model.nx)
    x0v[free] = w_k[:len(free)]
    residual = float(np.max(np.abs(res)))
    if not np.isfinite(history[-1]):
        raise TrimError(f"{insect.name}: the periodic hover orbit did not converge: a wingbeat "
                        "of the full model from the Newton iterate left the model's domain "
                        f"(non-finite state) after {len(history)} Newton steps")
    if not np.isfinite(residual) or history[-1] > 1e-6:
        raise TrimError(f"{insect.name}: the periodic hover orbit did not converge: scaled "
                        f"periodicity gap {history[-1]:.3g} after {len(history)} Newton steps")
    return PeriodicOrbit(x0=x0v, u=u, residual=residual, steps_per_beat=steps_per_beat,
                         solver={"method": "minimum-norm Newton", "iterations": len(history),
                                 "scaled_gap_history": history}, drive=model.drive)


# ---------------------------------------------------------------------------------------------
# Forward flight

# what a forward-flight trim solves for: the hover controls and each wing's rotation offset,
# which lets the downstroke meet the faster air at a smaller angle of attack than the upstroke
FORWARD_CONTROLS = CONTROLS + ["rotation_offset_left", "rotation_offset_right"]


def forward_trim(insect: vs.Insect, speed: float, n_phase: int = 48, u_nominal=None,
                 torque_limit: bool = True) -> TrimResult:
    """Steady level flight at `speed` m/s with the least actuator power: the hover controls,
    the rotation offsets and the body attitude free (hover_trim with FORWARD_CONTROLS)."""
    return hover_trim(insect, n_phase=n_phase, u_nominal=u_nominal, speed=speed,
                      free=FORWARD_CONTROLS, objective="power", torque_limit=torque_limit)


@dataclass
class PowerCurvePoint:
    speed: float
    trim: TrimResult | None  # None: no trim at this speed (reason says why)
    advance_ratio: float = float("nan")  # J = U / (2 Phi f R) of the trimmed stroke
    reason: str = ""


def power_curve(insect: vs.Insect, speeds, n_phase: int = 48, torque_limit: bool = True,
                progress=None) -> list[PowerCurvePoint]:
    """forward_trim at each speed (ascending), each warm-started from the last that trimmed; a
    speed without a trim is a point with its reason, and the next speed starts again from the
    last trim found. progress(done, total), if given, after each speed."""
    points, u = [], None
    speeds = sorted(float(s) for s in speeds)
    for speed in speeds:
        try:
            t = forward_trim(insect, speed, n_phase=n_phase, u_nominal=u,
                             torque_limit=torque_limit)
        except TrimError as e:
            points.append(PowerCurvePoint(speed, None, reason=str(e)))
        else:
            u = t.u
            amp = 0.5 * (t.kinematics["amplitude_left"] + t.kinematics["amplitude_right"])
            # the airspeed: the curve's speed with the preset's own wind added, as it is flown
            air = np.linalg.norm(forward_flight(insect, speed).environment.wind)
            points.append(PowerCurvePoint(speed, t, advance_ratio(insect, float(air), amp)))
        if progress is not None:
            progress(len(points), len(speeds))
    return points
