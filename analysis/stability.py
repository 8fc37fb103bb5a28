"""Stability of hover: eigen-modes of the averaged model, Floquet multipliers of the full one.

Modes: each real eigenvalue or complex pair of A, with its natural frequency, damping ratio,
time to double (unstable) or halve (stable), and the states that dominate its eigenvector. The
eigenvector is compared in scaled units (velocities over a reference speed L f, rates over f, angles
in radians) so that "dominant" does not just mean "has the largest SI number".

Floquet: the monodromy matrix of the periodic hover orbit, the Jacobian of the one-wingbeat flow
map x(0) -> x(T) of the full flapping model (exact AD through the RK4 steps), has eigenvalues
(Floquet multipliers) mu; for a slow mode, averaging predicts mu ~ exp(lambda T).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

import vifs_sym as vs
from ocp.linearize import LATERAL, LONGITUDINAL, Linearization, linearize_beat_map
from ocp.trim import PeriodicOrbit
from vifs_sym.forward import forward_flight


@dataclass
class Mode:
    eigenvalue: complex
    natural_frequency: float  # rad/s
    damping_ratio: float
    time_to_double: float | None  # s, unstable modes
    time_to_halve: float | None  # s, stable modes
    dominant_states: list[str]
    description: str

    def to_dict(self) -> dict:
        return {"eigenvalue_1_s": [self.eigenvalue.real, self.eigenvalue.imag],
                "natural_frequency_rad_s": self.natural_frequency,
                "damping_ratio": self.damping_ratio, "time_to_double_s": self.time_to_double,
                "time_to_halve_s": self.time_to_halve, "dominant_states": self.dominant_states,
                "description": self.description}


def state_scales(insect: vs.Insect, states: list[str]) -> np.ndarray:
    L, f = insect.wing.length, insect.kinematics.frequency
    scale = {"v": L * f, "w": f, "x": L, "y": L, "z": L}
    return np.array([scale.get(n[0], 1.0) if n[0] in "vwxyz" and len(n) <= 2 else 1.0
                     for n in states])


def modes(A: np.ndarray, states: list[str], insect: vs.Insect, zero_tol: float = 1e-9
          ) -> list[Mode]:
    lam, vec = np.linalg.eig(A)
    scale = state_scales(insect, states)
    out = []
    ref = max(np.max(np.abs(lam)), 1e-12)
    for i in np.argsort(-lam.real):
        l = lam[i]
        if l.imag < -1e-12 * ref:
            continue  # one of each complex pair
        v = np.abs(vec[:, i]) / scale
        v = v / v.max()
        dom = [states[j] for j in np.argsort(-v) if v[j] > 0.3][:3]
        wn = float(abs(l))
        neutral = abs(l) < zero_tol * ref
        zeta = float(-l.real / wn) if not neutral else 0.0
        osc = abs(l.imag) > 1e-9 * ref
        kind = ("neutral" if neutral else "unstable" if l.real > 0 else "stable")
        kind += " oscillatory" if osc else (" subsidence" if l.real < 0 else
                                            " divergence" if l.real > 0 else "")
        desc = f"{kind} mode, mostly {', '.join(dom)}"
        if osc:
            desc += f" (period {2 * np.pi / abs(l.imag):.3g} s)"
        out.append(Mode(
            eigenvalue=complex(l), natural_frequency=wn, damping_ratio=zeta,
            time_to_double=float(np.log(2) / l.real) if l.real > zero_tol * ref else None,
            time_to_halve=float(np.log(2) / -l.real) if l.real < -zero_tol * ref else None,
            dominant_states=dom, description=desc,
        ))
    return out


@dataclass
class FloquetResult:
    multipliers: np.ndarray  # complex, of the 12 body states
    predicted: np.ndarray  # exp(lambda T) of the averaged body model's eigenvalues
    period: float
    comparison: list[dict] = field(default_factory=list)
    block_leak: float = 0.0  # max |M| between the longitudinal and lateral blocks

    def to_dict(self) -> dict:
        return {"period_s": self.period, "longitudinal_lateral_leak": self.block_leak,
                "multipliers": [[m.real, m.imag] for m in self.multipliers],
                "averaged_exp_lambda_T": [[m.real, m.imag] for m in self.predicted],
                "comparison": self.comparison,
                # entries (a complex pair is two) where the two models call a mode differently
                "stability_disagreements": sum(not c["stability_agrees"]
                                               for c in self.comparison)}


def verdicts(lam: complex, mu: complex) -> dict:
    """Whether the averaged model (Re lambda < 0) and the full one (|mu| < 1) call a mode
    stable, and whether they agree: the two can differ where averaging fails (a fast roll
    mode, docs/stability.md), and the full model's multiplier is the one to believe."""
    averaged = "stable" if lam.real < 0 else "unstable"
    full = "stable" if abs(mu) < 1 else "unstable"
    return {"averaged_stability": averaged, "floquet_stability": full,
            "stability_agrees": averaged == full}


def monodromy(insect: vs.Insect, orbit: PeriodicOrbit) -> np.ndarray:
    """The Jacobian of the one-wingbeat map in the state at the periodic orbit."""
    return linearize_beat_map(insect, orbit).Phi


def floquet(insect: vs.Insect, orbit: PeriodicOrbit, lin: Linearization) -> FloquetResult:
    """Multipliers of the monodromy of the 8 coupled body states, compared mode by mode with
    exp(lambda T) of the averaged model, within each subsystem (at a mirror-symmetric orbit the
    monodromy is block-diagonal in longitudinal/lateral as A is; the leak between the blocks is
    reported). Multipliers and eigenvalues are paired by an optimal assignment on the distance
    between the Floquet exponent log(mu)/T and lambda."""
    from scipy.optimize import linear_sum_assignment

    M = monodromy(insect, orbit)
    T = 1 / insect.kinematics.frequency
    lon = [lin.states.index(n) for n in LONGITUDINAL]
    lat = [lin.states.index(n) for n in LATERAL]
    block_leak = max(np.max(np.abs(M[np.ix_(lon, lat)])), np.max(np.abs(M[np.ix_(lat, lon)])))
    comp, mus, preds = [], [], []
    for name, idx in (("longitudinal", lon), ("lateral", lat)):
        mu = np.linalg.eigvals(M[np.ix_(idx, idx)])
        lam = np.linalg.eigvals(lin.A[np.ix_(idx, idx)])
        expo = np.log(mu.astype(complex)) / T
        cost = np.abs(expo[None, :] - lam[:, None])
        rows, cols = linear_sum_assignment(cost)
        for k, j in sorted(zip(rows, cols, strict=True), key=lambda kj: -lam[kj[0]].real):
            pred = np.exp(lam[k] * T)
            comp.append({
                "subsystem": name,
                "averaged_lambda_1_s": [lam[k].real, lam[k].imag],
                "exp_lambda_T": [pred.real, pred.imag],
                "floquet_multiplier": [mu[j].real, mu[j].imag],
                "floquet_exponent_1_s": [expo[j].real, expo[j].imag],
                "relative_difference_of_mu_minus_1": float(abs(mu[j] - pred)
                                                           / max(abs(pred - 1), 1e-12)),
                "lambda_T": float(abs(lam[k]) * T),
                **verdicts(lam[k], mu[j]),
            })
        mus.append(mu)
        preds.append(np.exp(lam * T))
    return FloquetResult(multipliers=np.concatenate(mus), predicted=np.concatenate(preds),
                         period=T, comparison=comp, block_leak=float(block_leak))


@dataclass
class StabilityReport:
    """Everything `vifs stability` reports: trim, linear model, modes, Floquet comparison."""

    insect: vs.Insect
    trim: object
    orbit: PeriodicOrbit
    linearization: Linearization
    subsystem_modes: dict[str, list[Mode]]
    floquet: FloquetResult

    def subsystem_states(self) -> dict[str, list[str]]:
        return {"longitudinal": LONGITUDINAL, "lateral": LATERAL}

    def subsystem_A(self) -> dict[str, np.ndarray]:
        lin = self.linearization
        out = {}
        for name, names in self.subsystem_states().items():
            idx = [lin.states.index(n) for n in names]
            out[name] = lin.A[np.ix_(idx, idx)]
        return out

    def to_dict(self) -> dict:
        lin = self.linearization
        return {
            "insect": self.insect.name,
            "trim": self.trim.to_dict(),
            "periodic_orbit": self.orbit.to_dict(),
            "linear_model": lin.to_dict(),
            "subsystems": {n: {"states": s, "eigenvalues_1_s": [
                [m.eigenvalue.real, m.eigenvalue.imag] for m in self.subsystem_modes[n]],
                "modes": [m.to_dict() for m in self.subsystem_modes[n]]}
                for n, s in self.subsystem_states().items()},
            "floquet": self.floquet.to_dict(),
        }


def hover_stability(insect: vs.Insect, n_phase: int = 48, steps_per_beat: int = 40,
                    progress=None, speed: float = 0.0) -> StabilityReport:
    """Trim, linearisation, periodic orbit, Floquet multipliers and modes. progress: called
    as progress(steps done, 4, the step now running) before each step and at the end.
    speed > 0: about steady level forward flight at that airspeed (ocp.trim.forward_trim),
    the report's insect the vehicle in the matching headwind (vifs_sym.forward)."""
    from ocp.linearize import linearize
    from ocp.trim import forward_trim, hover_trim, periodic_orbit

    def step(k: int, note: str):
        if progress is not None:
            progress(k, 4, note)

    step(0, "hover trim" if speed == 0 else f"trim at {speed:g} m/s")
    trim = (hover_trim(insect, n_phase=n_phase) if speed == 0
            else forward_trim(insect, speed, n_phase=n_phase))
    insect = forward_flight(insect, speed)
    step(1, "linearisation")
    lin = linearize(insect, trim, n_phase=n_phase)
    step(2, "periodic orbit of the full model")
    orbit = periodic_orbit(insect, trim, steps_per_beat=steps_per_beat)
    step(3, "Floquet multipliers")
    rep = StabilityReport(insect=insect, trim=trim, orbit=orbit, linearization=lin,
                          subsystem_modes={}, floquet=floquet(insect, orbit, lin))
    step(4, "done")
    for name, A in rep.subsystem_A().items():
        rep.subsystem_modes[name] = modes(A, rep.subsystem_states()[name], insect)
    return rep
