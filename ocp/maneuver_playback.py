"""A maneuver's per-wingbeat kinematics played open loop on the full flapping model.

Open-loop playback drifts: hover is unstable and no controller closes the loop yet. The
Playback says how far, per body-state block, from the averaged prediction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vifs_sym.body import BODY

from .maneuver import GROUPS, TORQUE_OUTPUTS, Maneuver, ManeuverProblem, ManeuverResult


@dataclass
class Playback:
    """The full flapping model flying a maneuver's per-wingbeat kinematics open loop."""

    maneuver: Maneuver
    n_beats: int
    steps_per_beat: int
    t: np.ndarray  # (n S + 1,) s
    x_full: np.ndarray  # (n S + 1, 12) full model
    x_avg: np.ndarray  # (n S + 1, 12) averaged optimum (collocation polynomials) at the same t
    beat_mean_full: np.ndarray  # (n, 12) wingbeat means
    beat_mean_avg: np.ndarray
    x0: np.ndarray
    u_offset: np.ndarray
    peak_torque_ratio_per_beat: np.ndarray  # max |actuator input| / limit over each wingbeat
    compiled: bool = True

    @property
    def peak_torque_ratio(self) -> float:
        return float(self.peak_torque_ratio_per_beat.max())

    @staticmethod
    def _norms(dx: np.ndarray) -> dict:
        """Per block: the norm of a state difference (12,), or the largest norm over (n, 12)."""
        return {f"{g}_{unit}": float(np.max(np.linalg.norm(BODY.get(dx, block), axis=-1)))
                for block, (g, unit) in GROUPS.items()}

    @property
    def final_deviation(self) -> dict:
        """|full - averaged| at the end of the maneuver, per group (norms, SI)."""
        return self._norms(self.x_full[-1] - self.x_avg[-1])

    @property
    def final_beat_mean_deviation(self) -> dict:
        """The same between the wingbeat means of the last wingbeat (free of the flapping
        ripple)."""
        return self._norms(self.beat_mean_full[-1] - self.beat_mean_avg[-1])

    @property
    def beat_mean_deviation(self) -> dict[str, np.ndarray]:
        """Per wingbeat: |difference of the wingbeat means| of each group."""
        d = self.beat_mean_full - self.beat_mean_avg
        return {f"{g}_{unit}": np.linalg.norm(BODY.get(d, block), axis=1)
                for block, (g, unit) in GROUPS.items()}

    def to_dict(self) -> dict:
        return {
            "maneuver": self.maneuver.to_dict(), "n_beats": self.n_beats,
            "steps_per_beat": self.steps_per_beat, "compiled": self.compiled,
            "x0": self.x0.tolist(), "u_offset": self.u_offset.tolist(),
            "final_state_full": self.x_full[-1].tolist(),
            "final_state_averaged": self.x_avg[-1].tolist(),
            "final_deviation": self.final_deviation,
            "final_beat_mean_deviation": self.final_beat_mean_deviation,
            "beat_mean_deviation": {k: v.tolist() for k, v in self.beat_mean_deviation.items()},
            "peak_torque_ratio": self.peak_torque_ratio,
            "peak_torque_ratio_per_beat": self.peak_torque_ratio_per_beat.tolist(),
        }


def playback(problem: ManeuverProblem, res: ManeuverResult, x0=None, u_hover_full=None,
             steps_per_beat: int = 40, compiled: bool = True) -> Playback:
    """The per-wingbeat kinematics played open loop on the full flapping model (compiled
    Simulator), from x0 (default the averaged hover state; better the periodic hover orbit's
    state at phase 0, ocp.trim.periodic_orbit). u_hover_full: the full model's own hover
    kinematics (the periodic orbit's); the playback then adds u_hover_full - u_hover to every
    wingbeat, so that a maneuver that only hovers replays the periodic orbit exactly."""
    model = problem.model
    sim = problem.simulator(model, steps_per_beat, compiled)
    S, nb = steps_per_beat, res.n_beats
    x0 = problem.x_hover if x0 is None else np.asarray(x0, float).ravel()
    du = (np.zeros(problem.u_hover.size) if u_hover_full is None
          else np.asarray(u_hover_full) - problem.u_hover)
    run = sim.run(nb, x0=x0, u=res.u + du)
    x_avg = res.state_at(run.t)
    torques = model.output.get(run.y, TORQUE_OUTPUTS)
    per_beat = np.abs(torques).reshape(nb, S, -1).max(axis=(1, 2))
    # wingbeat means (the rectangle rule over each wingbeat's steps, for both trajectories)
    mean_full = run.x[:-1].reshape(nb, S, BODY.size).mean(axis=1)
    mean_avg = x_avg[:-1].reshape(nb, S, BODY.size).mean(axis=1)
    return Playback(maneuver=res.maneuver, n_beats=nb, steps_per_beat=S, t=run.t,
                    x_full=run.x, x_avg=x_avg, beat_mean_full=mean_full,
                    beat_mean_avg=mean_avg, x0=x0, u_offset=du,
                    peak_torque_ratio_per_beat=per_beat / problem.limit, compiled=sim.compiled)
