"""Linear models of hover: the averaged model (continuous time) and the one-wingbeat map of the
full flapping model (discrete time, one step per wingbeat).

Both take the control parameters of vifs_sym.controls (per wing: stroke amplitude, stroke offset,
mid-stroke angle of attack, rotation timing; the shapes held at the trim's), the inputs a
controller commands once per wingbeat.

- `linearize(insect, trim)`: the averaged body dynamics x' = F(x, z) (vifs_sym.averaging) is
  time-invariant; its exact Jacobians at the trim (CasADi AD) give A = dF/dx and B = dF/dz.
- `linearize_beat_map(insect, orbit)`: the one-wingbeat map x_{k+1} = Phi(x_k, z_k) of the full
  model (vifs_sym.integrators.one_beat_map), sampled at phase 0, linearised at the periodic
  orbit: Phi = dPhi/dx is the monodromy matrix (its eigenvalues are the Floquet multipliers),
  Gamma = dPhi/dz the effect of one wingbeat's controls. It has no averaging error: the model a
  controller acting once per wingbeat should be designed on (docs/design-notes.md).

Each returns a result with `ss()`, a python-control StateSpace with named states and inputs (dt
= the wingbeat period for the map), of the whole model or of a subset of its states.

Reduced models:
- `COUPLED_STATES`: the 8 states that feed back on each other (roll, pitch, velocities, rates):
  position and yaw are pure integrators at hover, since nothing depends on them;
- `LONGITUDINAL` (pitch, vx, vz, wy) and `LATERAL` (roll, vy, wx, wz) where they decouple, which
  they do for a mirror-symmetric trim: the coupling blocks are reported so one can see it.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

import vifs_sym as vs
from vifs_sym.averaging import AveragedModel
from vifs_sym.controls import CONTROLS, ControlMap
from vifs_sym.integrators import one_beat_map

from .trim import PeriodicOrbit, TrimResult

COUPLED_STATES = ["roll", "pitch", "vx", "vy", "vz", "wx", "wy", "wz"]
LONGITUDINAL = ["pitch", "vx", "vz", "wy"]
LATERAL = ["roll", "vy", "wx", "wz"]
INPUTS = CONTROLS


def _coupling(A: np.ndarray, states: list[str]) -> float:
    """max |A| between the longitudinal and lateral states, relative to max |A|."""
    lon = [states.index(n) for n in LONGITUDINAL]
    lat = [states.index(n) for n in LATERAL]
    cross = max(np.max(np.abs(A[np.ix_(lon, lat)])), np.max(np.abs(A[np.ix_(lat, lon)])))
    return float(cross / np.max(np.abs(A)))


def _state_space(A, B, states, inputs, names, dt):
    import control  # ~1.7 s to import: only where a StateSpace is wanted

    names = states if names is None else list(names)
    idx = [states.index(n) for n in names]
    A, B = A[np.ix_(idx, idx)], B[idx, :]
    return control.ss(A, B, np.eye(len(idx)), np.zeros((len(idx), B.shape[1])), dt,
                      states=names, inputs=inputs, outputs=names)


@dataclass
class Linearization:
    """x' = A x + B z about the averaged model's hover trim (continuous time)."""

    A: np.ndarray
    B: np.ndarray
    states: list[str]
    inputs: list[str]
    coupling: float  # max |A| between longitudinal and lateral states, relative to max |A|

    def ss(self, states: list[str] | None = None):
        """python-control StateSpace of the whole model or of a subset of its states."""
        return _state_space(self.A, self.B, self.states, self.inputs, states, 0)

    def to_dict(self) -> dict:
        return {"states": self.states, "inputs": self.inputs, "A": self.A.tolist(),
                "B": self.B.tolist(), "longitudinal_lateral_coupling": self.coupling}


@dataclass
class BeatMapLinearization:
    """x_{k+1} - x_orbit = Phi (x_k - x_orbit) + Gamma (z_k - z_orbit), one step a wingbeat,
    the state sampled at phase 0 of the periodic orbit."""

    Phi: np.ndarray
    Gamma: np.ndarray
    states: list[str]
    inputs: list[str]
    dt: float  # s, the wingbeat period
    x_orbit: np.ndarray  # the orbit's state at phase 0: the set point of a per-wingbeat loop
    z_orbit: np.ndarray  # the orbit's control parameters
    coupling: float

    def ss(self, states: list[str] | None = None):
        """python-control discrete StateSpace (dt = one wingbeat) of the whole map or of a
        subset of its states."""
        return _state_space(self.Phi, self.Gamma, self.states, self.inputs, states, self.dt)

    def to_dict(self) -> dict:
        return {"states": self.states, "inputs": self.inputs, "dt_s": self.dt,
                "Phi": self.Phi.tolist(), "Gamma": self.Gamma.tolist(),
                "x_orbit": self.x_orbit.tolist(), "z_orbit": self.z_orbit.tolist(),
                "longitudinal_lateral_coupling": self.coupling}


def averaged_model(insect: vs.Insect, trim: TrimResult, n_phase: int = 48) -> AveragedModel:
    """The averaged model with the trim's control parameters as its input."""
    return AveragedModel(insect, n_phase, ControlMap(trim.u))


def linearize(insect: vs.Insect, trim: TrimResult, n_phase: int = 48) -> Linearization:
    avg = averaged_model(insect, trim, n_phase)
    x, u, p, t = avg.dynamics.sx_in()
    xdot = avg.dynamics(x, u, p, t)
    jac = ca.Function("averaged_jacobians", [x, u, p],
                      [ca.jacobian(xdot, x), ca.jacobian(xdot, u)])
    A, B = (m.full() for m in jac(trim.x, avg.u0, avg.p0))
    states = avg.state.names
    return Linearization(A=A, B=B, states=states, inputs=list(INPUTS),
                         coupling=_coupling(A, states))


def linearize_beat_map(insect: vs.Insect, orbit: PeriodicOrbit, model=None
                       ) -> BeatMapLinearization:
    """The full model's one-wingbeat map, with the orbit's integrator (RK4, its steps per
    wingbeat), linearised at the periodic orbit in the state and the control parameters.

    model: None, the prescribed-kinematics model (12 body states); or the
    vifs_sym.generator.CommandedModel the orbit is of (periodic_orbit(..., model=)). Its
    generator blends from the previous wingbeat's command, so the map's state is the model's
    state followed by that command (states named `<control>_previous`): the wingbeat-rate
    system is x_{k+1} = F(x_k, z_k, z_{k-1}), z_k = z_k."""
    if model is None:
        model = vs.FlightModel(insect, drive="prescribed")
        controls = ControlMap(orbit.u)
    else:
        controls = model.controls
    flow = one_beat_map(model, orbit.steps_per_beat)
    commanded = model.drive == "commanded"
    x, z = ca.SX.sym("x", model.nx), ca.SX.sym("z", len(CONTROLS))
    z_orbit = controls.controls(orbit.u)
    if commanded:
        zp = ca.SX.sym("zp", len(CONTROLS))
        xa = ca.vertcat(x, zp)
        xT = ca.vertcat(flow(x, ca.vertcat(z, zp, 0), model.p0), z)
        point = np.r_[orbit.x0, z_orbit]
        states = model.state.names + model.input.subset(["previous"]).names
    else:
        xa = x
        xT = flow(x, controls.expr(z), model.p0)
        point = orbit.x0
        states = model.state.names
    jac = ca.Function("beat_map_jacobians", [xa, z], [ca.jacobian(xT, xa), ca.jacobian(xT, z)])
    Phi, Gamma = (m.full() for m in jac(point, z_orbit))
    return BeatMapLinearization(Phi=Phi, Gamma=Gamma, states=states, inputs=list(INPUTS),
                                dt=1 / insect.kinematics.frequency, x_orbit=point.copy(),
                                z_orbit=z_orbit.copy(), coupling=_coupling(Phi, states))
