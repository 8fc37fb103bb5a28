"""Design models of hover for control at the wingbeat rate (docs/design-notes.md).

The plant is the full flapping model flown through its actuators by the wing-trajectory
generator (vifs_sym.generator.CommandedModel), with its sensors. A controller acts once per
wingbeat: at each wingbeat boundary it reads the sensors (wingbeat means) and commands the next
wingbeat's control parameters through the control axes v of vifs_sym.controls (collective and
differential amplitude and offset, differential angle of attack and rotation timing;
z = z_orbit + M v). The computation is taken as instantaneous at the boundary (an LQR costs
microseconds, the QP of the MPC a few percent of a wingbeat).

`design_model` linearises that discrete-time system at its periodic hover orbit:

    s_{k+1} = Phi s_k + Gamma v_k,      y_k = y_0 + C s_k + D v_k,

s = (model state - orbit state at phase 0, previous command's axes v_{k-1}), since the generator
blends from the previous command. The model state holds the body, the wings and every sensor's
filter states, so the measurement model (the wingbeat mean of each sensor reading as a function
of the wingbeat's start) is exact to first order, with the haltere's beat-frequency bias in y_0.
The sensors never act on the body, so the control design uses the physical part of s only
(`control_indices`). `torque` gives the generator's commanded actuator inputs at sample phases
as an affine function of (v_k, v_{k-1}): the torque limit as linear constraints for the MPC.

kind "wingbeat": the exact one-wingbeat map above. kind "averaged": the body rows of Phi and
Gamma from the averaged model's A, B at its trim, discretised over one wingbeat (zero-order hold
of the command; the previous command and the wings do not act on it); every other row is the
exact map's, since the averaged model has no wings or sensors. It is there to compare with: its
lateral modes are wrong (docs/stability.md).
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np
import scipy.linalg

import vifs_sym as vs
from vifs_sym.body import BODY
from vifs_sym.cache import memoized
from vifs_sym.controls import CONTROL_AXES, control_bounds, control_layout, mixer
from vifs_sym.generator import CommandedModel
from vifs_sym.integrators import Simulator, one_beat_map

from .linearize import linearize
from .trim import PeriodicOrbit, TrimResult, hover_trim, periodic_orbit

DESIGNS = ("wingbeat", "averaged")
AXES = list(CONTROL_AXES)
PREVIOUS = [f"{a}_previous" for a in AXES]
POSITION = ["x", "y", "z"]


@dataclass
class TorqueModel:
    """The generator's commanded actuator inputs at n_phase equally spaced phases of a
    wingbeat, u = u0 + Tv v_k + Tp v_{k-1} (N m), rows phase-major (4 channels a phase)."""

    u0: np.ndarray  # (4 n,)
    Tv: np.ndarray  # (4 n, 6)
    Tp: np.ndarray  # (4 n, 6)
    limit: float  # N m
    n_phase: int
    exact: ca.Function | None = field(default=None, repr=False)  # (v, v_prev) -> u, the same rows


@dataclass
class DesignModel:
    insect: vs.Insect
    kind: str
    model: CommandedModel  # the plant: generator, thorax, body and sensors
    x_orbit: np.ndarray  # the plant's state on the periodic orbit at phase 0
    z_orbit: np.ndarray  # the orbit's control parameters (8)
    steps_per_beat: int
    states: list[str]  # of s: the plant's state names, then PREVIOUS
    Phi: np.ndarray
    Gamma: np.ndarray  # (n_s, 6), per rad of each control axis
    measured: list[str]  # the sensor outputs read (wingbeat means)
    y0: np.ndarray  # their wingbeat means on the orbit
    C: np.ndarray
    D: np.ndarray
    torque: TorqueModel
    mixer: np.ndarray = field(repr=False, default=None)  # (8, 6): z - z_orbit = M v
    trim: TrimResult | None = field(repr=False, default=None)
    orbit: PeriodicOrbit | None = field(repr=False, default=None)  # body and wings only
    sensor_settling: float = 0.0  # max change of a sensor state over the last wingbeat
    orbit_beat: np.ndarray | None = field(repr=False, default=None)  # (S+1, nx) one wingbeat
    exact: DesignModel | None = field(repr=False, default=None)  # an averaged design's source

    @property
    def period(self) -> float:
        return 1.0 / self.insect.kinematics.frequency

    @property
    def axes(self) -> list[str]:
        return AXES

    def index(self, names) -> list[int]:
        return [self.states.index(n) for n in names]

    def physical(self, position: bool = True) -> list[str]:
        """The names of the physical part of s (body, wings, previous command), without the
        sensors' filters; without the position where position=False."""
        sensor_states = {n for s in self.model.sensors for n in s.state_names()}
        return [n for n in self.states if n not in sensor_states
                and (position or n not in POSITION)]

    def control_indices(self, position: bool = True) -> list[int]:
        return self.index(self.physical(position))

    def command(self, v) -> np.ndarray:
        """Control parameters z (8) of control axes v (6)."""
        return self.z_orbit + self.mixer @ np.asarray(v, dtype=float)

    def feasible_command(self, v) -> tuple[np.ndarray, bool]:
        """(z, clipped): the command of axes v clipped into the control parameters' ranges and
        each stroke's amplitude shortened to keep its reach inside stroke_max, as a generator
        that cannot ask the wings for more must do; clipped says whether that changed z."""
        z = self.command(v)
        lo, hi, pairs, smax = self._limits
        out = np.clip(z, lo, hi)
        for a, o in pairs:
            out[a] = min(out[a], 2 * (smax - abs(out[o])))
        return out, bool(np.any(np.abs(out - z) > 1e-12))

    @functools.cached_property
    def _limits(self):
        """(lo, hi, (amplitude, offset) index pairs, stroke_max): built once, since
        feasible_command runs every wingbeat."""
        lo, hi = control_bounds(self.insect)
        lay = control_layout()
        pairs = [(lay.index(f"amplitude_{w}"), lay.index(f"offset_{w}"))
                 for w in ("left", "right")]
        return lo, hi, pairs, self.insect.limits.stroke_max

    def steady_flight_map(self, states: list[str], velocities=("vx", "vz")) -> np.ndarray:
        """(n + 6, k): the linear model's steady flight at the given body velocities: for
        velocities w, (s*, v*) = G w with s* over `states` (which must leave out the position:
        it moves) and v* the axes that hold it, (Phi - 1) s* + Gamma v* = 0 on those states;
        the least-norm one where several exist. What a controller that tracks a velocity adds
        as its reference and feedforward (v = v* - K (s - s*))."""
        if any(n in states for n in POSITION):
            raise ValueError("steady flight moves the position: leave x, y, z out of states")
        idx = self.index(states)
        A, B = self.Phi[np.ix_(idx, idx)], self.Gamma[idx, :]
        n, m = A.shape[0], B.shape[1]
        pick = np.zeros((len(velocities), n + m))
        for r, name in enumerate(velocities):
            pick[r, states.index(name)] = 1.0
        return np.linalg.pinv(np.vstack([np.hstack([A - np.eye(n), B]), pick]))[:, n:]

    def deviation(self, x, v_prev) -> np.ndarray:
        """s of a plant state x and the previous command's axes."""
        return np.r_[np.asarray(x, float) - self.x_orbit, np.asarray(v_prev, float)]


def readings(sensor) -> list[str]:
    """The outputs of a sensor that an estimator reads: its primary outputs, one per quantity
    (the optic flow's leaky accumulation is a low-passed copy of its flow)."""
    return [n for n in sensor.primary_outputs() if not n.endswith("_leaky")]


def _settle_sensors(model: CommandedModel, x: np.ndarray, u: np.ndarray, steps_per_beat: int,
                    beats: int) -> tuple[np.ndarray, float, np.ndarray]:
    """x with the sensors' filter states on their periodic steady state along the orbit: the
    sensors never act on the body, so wingbeat after wingbeat of the orbit's motion (the body
    and wings put back on the orbit at each wingbeat start, since the open-loop orbit is
    unstable) their filters settle. Returns that state, the last wingbeat's largest change of a
    sensor state, and the states over one wingbeat of the orbit from it (S+1, nx). In CasADi's
    virtual machine: a few dozen wingbeats do not pay for compiling a second Simulator."""
    sensor_idx = [model.state.index(n) for s in model.sensors for n in s.state_names()]
    sim = Simulator(model, steps_per_beat, outputs=False, compiled=False)
    change = 0.0
    for _ in range(beats if sensor_idx else 0):
        end = sim.step(x, u)
        change = float(np.max(np.abs(end[sensor_idx] - x[sensor_idx])))
        x = x.copy()
        x[sensor_idx] = end[sensor_idx]
    sim.step(x, u)
    return x, change, sim.beat_states.copy()


def design_model(insect: vs.Insect, sensors=(), kind: str = "wingbeat",
                 steps_per_beat: int = 40, height: float = 0.1, torque_phases: int = 32,
                 environment=None, settle_beats: int = 60) -> DesignModel:
    """The linear model of the hovering plant at the wingbeat rate (module docstring).
    height: of the hover above the ground (m), which the optic flow sensor sees.

    The exact design (~5 s: trim, two periodic orbits, the one-wingbeat map's Jacobians through
    the sensors) is a memo of the compiled-code cache (vifs_sym.cache.memoized, keyed by these
    arguments and the sources of vifs_sym and ocp): made once per vehicle and sensor set, then
    loaded in ~0.05 s by every later process (`vifs fly`, a study's workers)."""
    if kind not in DESIGNS:
        raise ValueError(f"design = {kind!r}; expected one of {DESIGNS}")
    args = (insect, tuple(sensors), steps_per_beat, height, torque_phases, environment,
            settle_beats)
    exact = memoized("design", args, lambda: _exact_design(*args),
                     sources=(Path(__file__).parent, Path(vs.__file__).parent),
                     expected=DesignModel)
    return exact if kind == "wingbeat" else averaged_design(exact)


def _exact_design(insect, sensors, steps_per_beat, height, torque_phases, environment,
                  settle_beats) -> DesignModel:
    trim = hover_trim(insect)
    # the shapes of the commands are those of the full model's own hover kinematics
    base = periodic_orbit(insect, trim, steps_per_beat=steps_per_beat)
    bare = CommandedModel(insect, base.u, environment=environment)
    orbit = periodic_orbit(insect, trim, steps_per_beat=steps_per_beat, model=bare)
    plant = CommandedModel(insect, base.u, sensors=sensors, environment=environment)
    z_orbit = plant.controls.controls(orbit.u)
    M = mixer()
    x_orbit = plant.reference_state(z_orbit)
    plant.state.set(x_orbit, bare.state.names, orbit.x0)
    plant.state.set(x_orbit, "z", height)
    for s in plant.sensors:
        if hasattr(s, "adapted_state") and s.state_names():
            plant.state.set(x_orbit, s.state_names(), s.adapted_state(
                plant.environment, plant.state.get(x_orbit, "position"),
                plant.state.get(x_orbit, "attitude")))
    x_orbit, settling, orbit_beat = _settle_sensors(plant, x_orbit, plant.command(z_orbit),
                                                    steps_per_beat, settle_beats)

    # the one-wingbeat map and the wingbeat-mean readings, in (s, v)
    measured = [n for s in plant.sensors for n in readings(s)]
    sel = [plant.output.index(n) for n in measured]
    flow = one_beat_map(plant, steps_per_beat, outputs=True, unrolled=not plant.sensors)
    nx, na = plant.nx, len(AXES)
    sym = ca.MX if plant.sensors else ca.SX
    dx, vp, v = sym.sym("dx", nx), sym.sym("vp", na), sym.sym("v", na)
    Md = ca.DM(M)
    u = ca.vertcat(z_orbit + Md @ v, z_orbit + Md @ vp, 0)
    xT, y_mean = flow(x_orbit + dx, u, plant.p0)
    s = ca.vertcat(dx, vp)
    y = y_mean[sel]
    jac = ca.Function("design_jacobians", [s, v], [
        ca.jacobian(xT, s), ca.jacobian(xT, v), y, ca.jacobian(y, s), ca.jacobian(y, v)])
    Fs, Fv, y0, C, D = (m.full() for m in jac(np.zeros(nx + na), np.zeros(na)))
    Phi = np.block([[Fs], [np.zeros((na, nx + na))]])
    Gamma = np.vstack([Fv, np.eye(na)])
    states = plant.state.names + PREVIOUS

    torque = _torque_model(plant, z_orbit, M, torque_phases)
    return DesignModel(
        insect=insect, kind="wingbeat", model=plant, x_orbit=x_orbit, z_orbit=z_orbit,
        steps_per_beat=steps_per_beat, states=states, Phi=Phi, Gamma=Gamma, measured=measured,
        y0=y0.ravel(), C=C, D=D, torque=torque, mixer=M, trim=trim, orbit=orbit,
        sensor_settling=settling, orbit_beat=orbit_beat)


def averaged_design(exact: DesignModel) -> DesignModel:
    """The exact design with its body rows from the averaged model's A, B at the trim,
    discretised over one wingbeat by a zero-order hold of the command: expm([[A, B M], [0, 0]] T)
    = [[Phi_b, Gamma_b], [0, I]]. The previous command and the wings do not act on it; every
    other row (wings, sensors, previous command) stays the exact map's. Readings, torque model
    and orbit are the exact design's, so both designs share one plant."""
    lin = linearize(exact.insect, exact.trim)
    nb, na = BODY.size, len(AXES)
    body = exact.index(BODY.names)
    aug = np.zeros((nb + na, nb + na))
    aug[:nb, :nb], aug[:nb, nb:] = lin.A, lin.B @ exact.mixer
    E = scipy.linalg.expm(aug * exact.period)
    Phi, Gamma = exact.Phi.copy(), exact.Gamma.copy()
    Phi[body, :] = 0.0
    Phi[np.ix_(body, body)] = E[:nb, :nb]
    Gamma[body, :] = E[:nb, nb:]
    return dataclasses.replace(exact, kind="averaged", Phi=Phi, Gamma=Gamma, exact=exact)


def _torque_model(plant: CommandedModel, z_orbit, M, n_phase: int) -> TorqueModel:
    na = M.shape[1]
    v, vp = ca.SX.sym("v", na), ca.SX.sym("vp", na)
    Md = ca.DM(M)
    f = plant.insect.kinematics.frequency
    u = ca.vertcat(z_orbit + Md @ v, z_orbit + Md @ vp, 0)
    samples = ca.vertcat(*[plant.torque_function(u, plant.p0, j / (n_phase * f))
                           for j in range(n_phase)])
    F = ca.Function("torque_model", [v, vp], [samples, ca.jacobian(samples, v),
                                              ca.jacobian(samples, vp)])
    u0, Tv, Tp = (m.full() for m in F(np.zeros(na), np.zeros(na)))
    exact = ca.Function("torque_samples", [v, vp], [samples], ["v", "v_previous"], ["u"])
    return TorqueModel(u0=u0.ravel(), Tv=Tv, Tp=Tp, limit=plant.insect.actuator.torque_limit,
                       n_phase=n_phase, exact=exact)
