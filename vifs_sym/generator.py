"""The wing-trajectory generator, and the full model flown through it (docs/design-notes.md).

A flight controller commands the wing motion once per wingbeat, as the 8 control parameters of
vifs_sym.controls (per wing: stroke amplitude, offset, mid-stroke angle of attack, rotation
timing). The thorax does not take kinematics, it takes torques: the generator turns each
wingbeat's parameters into the actuator torque waveform that makes the wing follow them.

Reference trajectory over wingbeat k, phase tau = f (t - t_k) in [0, 1]:

    q_ref(tau) = q_fam(tau; z_k) + H(tau) [q_fam(0; z_{k-1}) - q_fam(0; z_k)]    (per angle)

q_fam is the kinematics family (kinematics.py) with the shapes of the base wingbeat, and H the
quintic Hermite blend that takes the wing from where the previous wingbeat's trajectory ended to
the new one with angle, rate and acceleration continuous: H0(tau) = 1 - 10 tau^3 + 15 tau^4 -
6 tau^5 for the angle, H1 and H2 (below) for the rate and acceleration differences, each with
zero value and derivatives at the far end. The family is periodic, so where the parameters do not
change the blend vanishes and the trajectory is the family's. It spans the whole wingbeat: the
smoothest choice, which costs the least torque for a given change of parameters; the price is
that a new command acts over the wingbeat it is given in and fully from the next one on.

Torque (inverse dynamics of the thorax, actuator.required_torque):

    u(t) = T0^-1 (M0 q_ref'' + B0 q_ref' + K0 q_ref - Q_aero(q_ref, q_ref', body at rest))

with the aerodynamic load Q_aero of the reference motion with the body at rest: a generator
onboard a robot is a fixed function of the command (a lookup table), it does not know the body's
motion within the wingbeat. The thorax then integrates the real dynamics (the true load, the
saturation at the torque limit), so the real wing motion differs slightly from the reference,
and that difference is part of what the closed loop sees.

`CommandedModel` is the full flapping model with actuators (FlightModel drive="actuator", with
sensors if given) with this generator in front: its input is the command of the wingbeat, the
command of the one before, and the wingbeat's start time (which fixes the phase without a
floor() of t, so a step that ends exactly at a wingbeat boundary is still part of its own
wingbeat). It has the FlightModel interface (layouts, dynamics, y_function), so the Simulator,
one_beat_map and the orbit and linearisation code take it.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from . import actuator as act
from .aero import WING_PARAM_NAMES, wing_aero_function
from .body import BODY, stroke_to_body
from .controls import CONTROLS, ControlMap
from .kinematics import WING_MOTION, kinematics_layout
from .layout import Layout
from .model import WING_SIDES, WINGS, FlightModel

COMMAND = CONTROLS
PREVIOUS = [f"{n}_previous" for n in CONTROLS]
TORQUE_COMMAND = ["u_stroke_command_l", "u_rotation_command_l", "u_stroke_command_r",
                  "u_rotation_command_r"]


def hermite_blend(tau):
    """((H0, H1, H2), their first and their second derivatives in tau): the quintic Hermite
    basis on [0, 1] with H0 = 1, H1' = 1, H2'' = 1 at tau = 0 (every other value and first two
    derivatives zero there), and all three with value, first and second derivative zero at
    tau = 1."""
    t = tau
    t2, t3 = t * t, t * t * t
    t4, t5 = t3 * t, t3 * t2
    H = (1 - 10 * t3 + 15 * t4 - 6 * t5, t - 6 * t3 + 8 * t4 - 3 * t5,
         (t2 - 3 * t3 + 3 * t4 - t5) / 2)
    dH = (-30 * t2 + 60 * t3 - 30 * t4, 1 - 18 * t2 + 32 * t3 - 15 * t4,
          (2 * t - 9 * t2 + 12 * t3 - 5 * t4) / 2)
    ddH = (-60 * t + 180 * t2 - 120 * t3, -36 * t + 96 * t2 - 60 * t3,
           (2 - 18 * t + 36 * t2 - 20 * t3) / 2)
    return H, dH, ddH


def reference_trajectory(tau, z, z_prev, controls: ControlMap):
    """(q, dq/dtau, d2q/dtau2) per wing (lists of 2-vectors, left then right) of the blended
    reference at phase tau of a wingbeat commanded z after z_prev (CasADi expressions)."""
    lay = kinematics_layout()
    u_new, u_old = controls.expr(z), controls.expr(z_prev)
    H, dH, ddH = hermite_blend(tau)
    out = []
    for side in WING_SIDES:
        # the thorax drives the stroke and the rotation; the family's deviation is not made
        q, dq, ddq = (v[:2] for v in WING_MOTION(tau, lay.get(u_new, side)))
        q0n, dq0n, ddq0n = (v[:2] for v in WING_MOTION(0, lay.get(u_new, side)))
        q0o, dq0o, ddq0o = (v[:2] for v in WING_MOTION(0, lay.get(u_old, side)))
        jumps = (q0o - q0n, dq0o - dq0n, ddq0o - ddq0n)
        q = q + sum(h * j for h, j in zip(H, jumps, strict=True))
        dq = dq + sum(h * j for h, j in zip(dH, jumps, strict=True))
        ddq = ddq + sum(h * j for h, j in zip(ddH, jumps, strict=True))
        out.append((q, dq, ddq))
    return out


class CommandedModel:
    """The full flapping model with actuators, driven by the wing-trajectory generator.

    u_base: the 20 kinematic parameters whose shapes the commands keep (e.g. a hover orbit's;
    without stroke deviation, which the two-axis thorax cannot make);
    sensors, environment, saturate: as FlightModel(drive="actuator").
    onboard: the vehicle the generator believes it drives (its thorax matrices; default the
    simulated one), so a study of model mismatch can give the simulated vehicle another Q or
    f0 than the one the generator's inverse dynamics assume."""

    def __init__(self, insect, u_base, sensors=(), environment=None, saturate: bool = True,
                 onboard=None):
        self.actuated = FlightModel(insect, drive="actuator", sensors=sensors,
                                    environment=environment, saturate=saturate)
        m = self.actuated
        self.insect, self.controls = insect, ControlMap(u_base)
        lay = kinematics_layout()
        for name in (f"deviation_{n}_{w}" for n in ("amplitude", "offset") for w in WING_SIDES):
            if lay.get(self.controls.u_base, name) != 0:
                raise ValueError(f"u_base: {name} = {lay.get(self.controls.u_base, name):g} "
                                 "rad; expected 0 (the thorax drives the stroke and the "
                                 "rotation only)")
        self.onboard = insect if onboard is None else onboard
        self.drive = "commanded"
        self.sensors, self.environment = m.sensors, m.environment
        self.generator_thorax = (m.thorax if onboard is None
                                 else act.thorax_matrices(self.onboard, aero_load=m.aero_load))
        self.state, self.param, self.p0 = m.state, m.param, m.p0
        self.input = Layout([("command", COMMAND), ("previous", PREVIOUS),
                             ("timing", ["beat_start"])])
        self.output = Layout(m.output.blocks + [("torque_command", TORQUE_COMMAND)])
        self.u0 = self.command(self.controls.z_base)
        x, u, p, t = (ca.SX.sym(n, s) for n, s in (("x", m.nx), ("u", self.input.size),
                                                   ("p", self.param.size), ("t", 1)))
        torque = self._torque(u, p, t)
        res = m.function(x, torque, p, t)  # once: xdot and y share the model's expressions
        xdot, y = res[0], res[-1]
        args, names = [x, u, p, t], ["x", "u", "p", "t"]
        self.function = ca.Function("vifs_commanded", args, [xdot, torque, ca.vertcat(y, torque)],
                                    names, ["xdot", "torque_command", "y"])
        self.dynamics = ca.Function("dynamics", args, [xdot], names, ["xdot"])
        self.y_function = ca.Function("outputs", args, [ca.vertcat(y, torque)], names, ["y"])
        self.torque_function = ca.Function("torque_command", args[1:], [torque],
                                           names[1:], ["torque"])
        self.x0 = self.reference_state(self.controls.z_base)

    @property
    def nx(self) -> int:
        return self.state.size

    @property
    def nu(self) -> int:
        return self.input.size

    def command(self, z, z_prev=None, beat_start: float = 0.0) -> np.ndarray:
        """The input vector of one wingbeat: command z (8), the previous command (default z:
        no change) and the wingbeat's start time (s)."""
        z = np.asarray(z, dtype=float).ravel()
        z_prev = z if z_prev is None else np.asarray(z_prev, dtype=float).ravel()
        return np.concatenate([z, z_prev, [beat_start]])

    def _torque(self, u, p, t):
        P = {n: p[i] for i, n in enumerate(self.param.names)}
        f = P["frequency"]
        tau = f * (t - self.input.get(u, "beat_start"))
        ref = reference_trajectory(tau, self.input.get(u, "command"),
                                   self.input.get(u, "previous"), self.controls)
        aero_opts = self.insect.aero
        wing = ca.vertcat(*(P[n] for n in WING_PARAM_NAMES))
        R_bs = stroke_to_body(P["stroke_plane_angle"])
        hinge = ca.vertcat(P["hinge_x"], P["hinge_y"], P["hinge_z"])
        out = []
        for (_, side), (q, dq_tau, ddq_tau) in zip(WINGS, ref, strict=True):
            dq, ddq = f * dq_tau, f * f * ddq_tau
            aero = wing_aero_function(side, aero_opts.coefficients, aero_opts.body_velocity,
                                      aero_opts.body_rotation, aero_opts.smoothing_speed)
            root = R_bs.T @ (hinge + ca.vertcat(0, side * P["root_offset"], 0))
            at_rest = aero.call({"q": ca.vertcat(q, 0), "dq": ca.vertcat(dq, 0),
                                 "v": ca.SX.zeros(3), "w": ca.SX.zeros(3),
                                 "root": root, "wing": wing, "rho": P["air_density"]})
            load = at_rest["gen_force"][:2] if self.actuated.aero_load else ca.SX.zeros(2)
            out.append(act.required_torque(self.generator_thorax, q, dq, ddq, load))
        return ca.vertcat(*out)

    def reference_state(self, z, x_body=None) -> np.ndarray:
        """A state with the wings where the reference of command z starts (angles and rates at
        phase 0), the body at x_body (default at rest at the origin), sensors at their start."""
        zs = ca.SX.sym("z", len(COMMAND))
        f = self.insect.kinematics.frequency
        start = reference_trajectory(ca.SX(0), zs, zs, self.controls)
        x = self.actuated.x0.copy()
        if x_body is not None:
            self.state.set(x, BODY.names, x_body)
        for sfx, (q, dq, _) in zip(("l", "r"), start, strict=True):
            F = ca.Function("start", [zs], [q, f * dq])
            q0, dq0 = (v.full().ravel() for v in F(np.asarray(z, float)))
            self.state.set(x, [f"stroke_{sfx}", f"rotation_{sfx}"], q0)
            self.state.set(x, [f"stroke_rate_{sfx}", f"rotation_rate_{sfx}"], dq0)
        return x
