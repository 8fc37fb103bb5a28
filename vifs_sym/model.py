"""The VIFS block diagram (reference Fig. 3) as CasADi Functions.

    wing motion --> aerodynamics (each wing) --> body wrench --> body dynamics
         ^                  |  load on the wing
    actuators <-------------+         (drive="actuator": thorax dynamics with the load fed back)
    or prescribed kinematics          (drive="prescribed": the wings follow kinematics.py exactly)

`FlightModel(insect, drive)` builds, in SX:

- `function(x, u, p, t)` -> xdot and every named output (wrench, lift, drag, powers, wing angles,
  hinge torques, actuator torques, angles of attack), plus `y`, all outputs stacked as
  `output_layout` says;
- `dynamics(x, u, p, t)` -> xdot, the right-hand side the integrators use;
- `chord_velocity(x, u, p, t)` -> the chordwise air velocity u_c of each wing's centre of
  pressure (left, right; aero.py): the rotational force jumps where it changes sign;
- layouts `state`, `input`, `param`, `output` that name every entry of x, u, p, y.

u is the 20 kinematic parameters of kinematics_layout() (prescribed) or the four actuator inputs
(u_stroke, u_rotation per wing, N m). p holds the physical parameters that a design study may want
to vary symbolically (`param` layout); its nominal value is `p0`. The thorax matrices are numbers
derived from the preset (actuator.py), not symbols.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from . import actuator as act
from .aero import wing_aero_function
from .body import BODY, BODY_STATE, rigid_body_derivative, stroke_to_body
from .controls import kinematic_bounds
from .environment import Environment
from .frames import euler_to_rotation
from .kinematics import (
    FourierKinematics,
    deviation_harmonic_of,
    family_motion,
    kinematics_layout,
    nominal_parameters,
)
from .layout import Layout
from .param_vector import PARAMS, nominal_params
from .params import Insect, ParameterError
from .sensors.base import Sensor, SensorContext

WINGS = (("l", 1), ("r", -1))  # suffix, side (+1 left)
WING_SIDES = ("left", "right")  # the blocks of the kinematics layout, in WINGS order

OUTPUTS = [
    ("wrench", ["force_x", "force_y", "force_z", "torque_x", "torque_y", "torque_z"]),
    ("lift", ["lift_l", "lift_r"]),
    ("drag", ["drag_l", "drag_r"]),
    ("aero_power", ["aero_power"]),
    ("actuator_power", ["actuator_power"]),
    ("wing_q", ["stroke_l", "rotation_l", "stroke_r", "rotation_r"]),
    ("wing_dq", ["stroke_rate_l", "rotation_rate_l", "stroke_rate_r", "rotation_rate_r"]),
    ("hinge_torque", ["aero_stroke_torque_l", "aero_rotation_torque_l",
                      "aero_stroke_torque_r", "aero_rotation_torque_r"]),
    ("actuator_torque", ["u_stroke_l", "u_rotation_l", "u_stroke_r", "u_rotation_r"]),
    ("aoa", ["aoa_l", "aoa_r"]),
]

DRIVES = ("prescribed", "actuator")


def model_params(ins: Insect, environment: Environment) -> np.ndarray:
    """The parameter vector p of a FlightModel of this vehicle in this environment: the
    vehicle's (nominal_params), then the environment's own (a discrete gust's numbers)."""
    return np.concatenate([nominal_params(ins), environment.param_values()])


def require_thorax_kinematics(insect: Insect) -> None:
    """The thorax drives the stroke and the rotation: a preset's stroke deviation cannot be
    flown through it (the actuator drive, the closed loop). A ParameterError naming the key."""
    k = insect.kinematics
    for key, value in (("deviation_amplitude_deg", k.deviation_amplitude),
                       ("deviation_offset_deg", k.deviation_offset)):
        if value != 0:
            raise ParameterError(
                f"{insect.name}: kinematics.{key} = {np.degrees(value):g}; expected 0 where "
                "the thorax flies the wings, since it drives the stroke and the rotation only "
                "(a deviation is for the prescribed drive: forces, trim, stability, simulate, "
                "power-curve)", field=f"kinematics.{key}")


class FlightModel:
    def __init__(self, insect: Insect, drive: str = "prescribed", aero_load: bool = True,
                 saturate: bool = True, environment: Environment | None = None,
                 sensors: tuple[Sensor, ...] | list[Sensor] = (), body_fixed: bool = False,
                 kinematics: FourierKinematics | None = None):
        """aero_load: feed the aerodynamic load back into the thorax (actuator.py).
        body_fixed: hold the body where its state puts it (a tethered insect, or the robofly):
        its derivatives are zero, the wings, sensors and every output still run.
        saturate: with the actuator drive, clip each input to the torque limit, as the real
        actuator would (optimisers that impose the limit as a constraint may switch it off).
        environment: sky, magnetic field, ground, gusts (default: environment.Environment()).
        sensors: sensor models (vifs_sym.sensors); their states follow the body's (and wings')
        in x, their outputs follow the model's in y, each block named after the sensor.
        kinematics: with the prescribed drive, the wing motion as a Fourier series per wing and
        angle (kinematics.FourierKinematics: u its coefficients, u0 the series of the preset's
        nominal kinematics) instead of the ten-parameter family (u the 20 parameters).

        Stroke deviation (the third wing angle) exists in the prescribed drive only: the
        reference's thorax has two degrees of freedom per wing, stroke and rotation. Its
        aerodynamic work is in aero_power; actuator_power is the two thorax axes'."""
        if drive not in DRIVES:
            raise ValueError(f"drive = {drive!r}; expected one of {DRIVES}")
        if drive == "actuator":
            require_thorax_kinematics(insect)
        if kinematics is not None and drive != "prescribed":
            raise ValueError("kinematics: a Fourier series prescribes the wing motion; expected "
                             "drive='prescribed'")
        self.kinematics = kinematics
        self._motion = (family_motion(deviation_harmonic_of(insect)) if kinematics is None
                        else kinematics.motion)
        self.insect, self.drive, self.aero_load = insect, drive, aero_load
        self.saturate = saturate
        self.body_fixed = body_fixed
        self.environment = Environment() if environment is None else environment
        self.sensors = tuple(sensors)
        names = [s.name for s in self.sensors]
        if len(set(names)) != len(names):
            raise ValueError(f"sensor names must be unique; got {names}")
        self.thorax = act.thorax_matrices(insect, aero_load=aero_load)
        blocks = list(BODY_STATE)
        if drive == "actuator":
            for s, _ in WINGS:
                blocks.append((f"wing_{s}", [f"stroke_{s}", f"stroke_rate_{s}",
                                             f"rotation_{s}", f"rotation_rate_{s}"]))
            self.input = Layout([("torque", ["u_stroke_l", "u_rotation_l",
                                             "u_stroke_r", "u_rotation_r"])])
        else:
            self.input = kinematics_layout() if kinematics is None else kinematics.layout()
        self.n_core = sum(len(n) for _, n in blocks)  # body (and wing) states
        blocks += [(s.name, s.state_names()) for s in self.sensors if s.state_names()]
        self.state = Layout(blocks)
        # the environment's own parameters (a discrete gust's numbers) after the vehicle's
        extra = self.environment.param_names()
        self.param = Layout(PARAMS + ([("environment_extra", extra)] if extra else []))
        self.output = Layout(OUTPUTS + [(s.name, s.output_names()) for s in self.sensors])
        self.p0 = model_params(insect, self.environment)
        self.u0 = (np.zeros(4) if drive != "prescribed"
                   else np.array(nominal_parameters(insect)) if kinematics is None
                   else kinematics.nominal(insect))
        self.x0 = np.concatenate([np.zeros(self.n_core)]
                                 + [s.initial_state() for s in self.sensors])
        self.function = self._build()
        args = self.function.sx_in()
        res = self.function(*args)
        self.dynamics = ca.Function("dynamics", args, [res[0]], ["x", "u", "p", "t"], ["xdot"])
        self.y_function = ca.Function("outputs", args, [res[-1]], ["x", "u", "p", "t"], ["y"])

    @property
    def nx(self) -> int:
        return self.state.size

    @property
    def nu(self) -> int:
        return self.input.size

    def _build(self) -> ca.Function:
        ins = self.insect
        x = ca.SX.sym("x", self.state.size)
        u = ca.SX.sym("u", self.input.size)
        p = ca.SX.sym("p", self.param.size)
        t = ca.SX.sym("t")
        P = {n: p[i] for i, n in enumerate(self.param.names)}
        state = self.state.split(x)
        xb = self.state.get(x, BODY.names)
        att = state["attitude"]
        R = euler_to_rotation(att[0], att[1], att[2])
        v_b, w_b = state["velocity"], state["angular_velocity"]
        R_bs = stroke_to_body(P["stroke_plane_angle"])
        wind = self.environment.wind(t, state["position"], P)
        v_air = v_b - R.T @ wind
        v_s, w_s = R_bs.T @ v_air, R_bs.T @ w_b
        hinge = ca.vertcat(P["hinge_x"], P["hinge_y"], P["hinge_z"])
        wing = ca.vertcat(*(P[n] for n in ("length", "area", "chord_max", "r2", "c_hat", "x0")))
        opts = ins.aero
        T0 = ca.DM(self.thorax.T0)

        force_b, torque_b = ca.SX.zeros(3), ca.SX.zeros(3)
        out = {k: [] for k, _ in OUTPUTS}
        wing_xdot, u_chord = [], []
        p_aero, p_act = 0, 0
        for i, (_, side) in enumerate(WINGS):
            if self.drive == "prescribed":
                q, dq, ddq = self._motion(t, P["frequency"], self.input.get(u, WING_SIDES[i]))
            else:
                sfx = WINGS[i][0]
                q = ca.vertcat(self.state.get(x, [f"stroke_{sfx}", f"rotation_{sfx}"]), 0)
                dq = ca.vertcat(self.state.get(x, [f"stroke_rate_{sfx}",
                                                   f"rotation_rate_{sfx}"]), 0)
            root_s = R_bs.T @ (hinge + ca.vertcat(0, side * P["root_offset"], 0))
            aero = wing_aero_function(side, opts.coefficients, opts.body_velocity,
                                      opts.body_rotation, opts.smoothing_speed)
            a = aero.call({"q": q, "dq": dq, "v": v_s, "w": w_s, "root": root_s,
                           "wing": wing, "rho": P["air_density"]})
            f_b = R_bs @ a["force"]
            force_b += f_b
            torque_b += ca.cross(R_bs @ a["r_cp"], f_b)
            gen = a["gen_force"]
            # without the load fed back, B0 holds the whole (aerodynamic) damping linearly
            load = gen[:2] if self.aero_load else ca.SX.zeros(2)
            # the thorax drives the stroke and the rotation (q[:2]); the deviation is prescribed
            if self.drive == "prescribed":
                u_w = act.required_torque(self.thorax, q[:2], dq[:2], ddq[:2], load)
            else:
                u_w = self.input.get(u, [f"u_stroke_{WINGS[i][0]}", f"u_rotation_{WINGS[i][0]}"])
                if self.saturate:
                    lim = ins.actuator.torque_limit
                    u_w = ca.fmin(ca.fmax(u_w, -lim), lim)
                ddq = act.wing_acceleration(self.thorax, q[:2], dq[:2], u_w, load)
                wing_xdot += [dq[0], ddq[0], dq[1], ddq[1]]
            p_aero += a["aero_power"]
            p_act += ca.dot(T0 @ u_w, dq[:2])
            out["lift"].append(a["lift"])
            out["drag"].append(a["drag"])
            out["wing_q"] += [q[0], q[1]]
            out["wing_dq"] += [dq[0], dq[1]]
            out["hinge_torque"] += [gen[0], gen[1]]
            out["actuator_torque"] += [u_w[0], u_w[1]]
            out["aoa"].append(a["aoa"])
            u_chord.append(a["u_chord"])
        out["wrench"] = [force_b, torque_b]
        out["aero_power"] = [p_aero]
        out["actuator_power"] = [p_act]

        xb_dot = (ca.SX.zeros(BODY.size) if self.body_fixed
                  else rigid_body_derivative(xb, R, force_b, torque_b, P, v_air))
        sensor_xdot, sensor_y = [], []
        for sensor in self.sensors:
            ns = len(sensor.state_names())
            ctx = SensorContext.of_body(t, xb, xb_dot, P, self.environment,
                                        self.state.get(x, sensor.name) if ns else ca.SX(0, 1),
                                        ins, R=R)
            xs_dot, ys = sensor.equations(ctx)
            if ns:
                sensor_xdot.append(xs_dot)
            sensor_y.append(ys)
        xdot = ca.vertcat(xb_dot, *wing_xdot, *sensor_xdot)
        outs = [ca.vertcat(*out[k]) for k, _ in OUTPUTS] + sensor_y
        names = [k for k, _ in OUTPUTS] + [s.name for s in self.sensors]
        y = ca.vertcat(*outs)
        # not an output in y (no layout changes): where these change sign with the wing moving
        # through the air the rotational force jumps, and the phases where that happens bound
        # the accuracy of any fixed-phase wingbeat average (vifs_sym.averaging)
        self.chord_velocity = ca.Function("chord_velocity", [x, u, p, t],
                                          [ca.vertcat(*u_chord)], ["x", "u", "p", "t"],
                                          ["u_chord"])
        return ca.Function(
            f"vifs_{self.drive}", [x, u, p, t], [xdot, *outs, y],
            ["x", "u", "p", "t"], ["xdot", *names, "y"],
        )

    def input_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) bounds of u: the torque limit, or the kinematic parameters' ranges
        inside the mechanical stroke and rotation limits."""
        if self.drive == "actuator":
            lim = self.insect.actuator.torque_limit
            return -lim * np.ones(4), lim * np.ones(4)
        return kinematic_bounds(self.insect)

    def evaluate(self, x=None, u=None, p=None, t=0.0) -> dict[str, np.ndarray]:
        """All named outputs at one point, as NumPy arrays (defaults: x0, u0, p0)."""
        res = self.function.call({
            "x": self.x0 if x is None else x, "u": self.u0 if u is None else u,
            "p": self.p0 if p is None else p, "t": t,
        })
        return {k: v.full().ravel() for k, v in res.items()}
