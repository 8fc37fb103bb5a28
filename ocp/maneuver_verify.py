"""Checks of an optimal maneuver outside the optimiser.

The per-wingbeat inputs are re-simulated on the averaged plant with the reference quadrature
(n_reference phases, 512 by default: 32 times the NLP's) by the RK4 integrator
(vifs_sym.integrators.Simulator), the actuator input is recomputed over 256 phases of every
wingbeat at the body states along the trajectory, and the stroke reach and the parameter ranges
are checked.
"""

from __future__ import annotations

import numpy as np

from vifs_sym.body import BODY
from vifs_sym.controls import stroke_extents

from .maneuver import GROUPS, ManeuverProblem, ManeuverResult


def verify(problem: ManeuverProblem, res: ManeuverResult, steps_per_beat: int = 8,
           n_phase: int | None = None, compiled: bool = False) -> dict:
    """Re-simulate res's per-wingbeat controls on the averaged plant with n_phase phases
    (default the problem's n_reference) by the RK4 Simulator, recompute each wingbeat's peak
    torque over 256 phases at its states, and check the stroke range; stored in
    res.verification and returned. compiled=False runs the Simulator in CasADi's virtual
    machine (the same numbers): its C code, n_phase model evaluations inlined, takes ~25 s to
    compile at 96 phases, far more than the run."""
    n_phase = problem.n_reference if n_phase is None else n_phase
    sim = problem.simulator(problem.averaged(n_phase), steps_per_beat, compiled, outputs=False)
    run = sim.run(res.n_beats, x0=res.x[0], u=res.z)
    err = run.x[::sim.steps_per_beat] - res.x
    peaks = problem.trajectory_torque_ratio(res)
    stroke = float(np.max(stroke_extents(res.z)))
    z_in = bool(np.all(res.z >= problem.z_lo - 1e-6) and np.all(res.z <= problem.z_hi + 1e-6))
    rates = np.r_[BODY.get(res.x, "angular_velocity"),
                  BODY.get(res.xc.reshape(-1, BODY.size), "angular_velocity")]
    res.verification = {
        "resimulation": f"averaged model, {n_phase} phases, RK4 {steps_per_beat} steps per "
                        f"wingbeat, compiled={sim.compiled}",
        **{f"resim_max_{g}_error_{unit}": float(np.max(np.abs(BODY.get(err, block))))
           for block, (g, unit) in GROUPS.items()},
        **{f"resim_final_{g}_error_{unit}": float(np.linalg.norm(BODY.get(err[-1], block)))
           for block, (g, unit) in GROUPS.items()},
        "peak_torque_ratio_along_trajectory": peaks.tolist(),
        "max_peak_torque_ratio": float(peaks.max()),
        "inside_torque_limit": bool(peaks.max() <= 1.0),
        "max_stroke_rad": stroke, "stroke_max_rad": problem.stroke_max,
        "inside_stroke_limit": bool(stroke <= problem.stroke_max + 1e-9),
        "inside_parameter_bounds": z_in,
        "max_body_rotation_per_beat_rad": float(np.max(np.linalg.norm(rates, axis=1))
                                                / problem.frequency),
    }
    return res.verification
