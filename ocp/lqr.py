"""Controllers at the wingbeat rate behind one small interface (ocp.control_interface), and
the LQR.

A controller is called once per wingbeat, at the wingbeat boundary:

    v = controller.step(estimate, reference)

estimate and reference are deviations s from the hover orbit in the design model's state
(ocp.design.DesignModel.states; the controller picks the entries it uses), v the command's
control axes (rad) for the next wingbeat. `reset()` forgets any internal state (warm starts);
`warm_start(...)` where a controller has one.

LQR: the discrete Riccati gain of the design model's physical states (body, wings, previous
command; without position where the feedback has none), v = -K (s - s_ref). Bryson's rule sets
the weights: each state divided by the deviation one would accept (1 mm, 1 deg, 1 cm/s,
0.1 rad/s by default; the wings and the previous command unweighted: they are stable or known),
each control axis by its acceptable size times `input_weight` (the knob that trades recovery
speed for torque: with the blowfly's 12 % torque headroom at hover it must be large, see
docs/design-notes.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .control_interface import Controller  # also imported from here (mpc, nmpc, tracking)
from .design import DesignModel

# acceptable deviations (Bryson's rule), SI
STATE_SCALES = {"position": 1e-3, "attitude": np.radians(1.0), "velocity": 1e-2,
                "angular_velocity": 0.1}
# acceptable size of each control axis (rad): amplitude, offset, angle of attack, timing
AXIS_SCALES = {"collective_amplitude": np.radians(5), "differential_amplitude": np.radians(5),
               "collective_offset": np.radians(2), "differential_offset": np.radians(2),
               "differential_aoa": np.radians(5), "differential_rotation_phase": np.radians(10)}
BODY_BLOCKS = {"position": ["x", "y", "z"], "attitude": ["roll", "pitch", "yaw"],
               "velocity": ["vx", "vy", "vz"], "angular_velocity": ["wx", "wy", "wz"]}


def state_scales(design: DesignModel, states: list[str]) -> np.ndarray:
    """A typical size of each state: Bryson's scales for the body, 0.1 rad and 0.1 rad per
    radian of phase for the wings' angles and rates, the axis scales for the previous command
    (for conditioning, e.g. the MPC's QP)."""
    f = design.insect.kinematics.frequency
    by_name = {n: STATE_SCALES[b] for b, names in BODY_BLOCKS.items() for n in names}
    by_name.update({f"{a}_previous": AXIS_SCALES[a] for a in AXIS_SCALES})
    out = np.ones(len(states))
    for i, n in enumerate(states):
        if n in by_name:
            out[i] = by_name[n]
        elif n.startswith(("stroke_rate_", "rotation_rate_")):
            out[i] = 0.1 * 2 * np.pi * f
        elif n.startswith(("stroke_", "rotation_")):
            out[i] = 0.1
    return out


@dataclass
class Weights:
    Q: np.ndarray
    R: np.ndarray
    states: list[str]


def bryson_weights(design: DesignModel, position: bool = True, input_weight: float = 30.0,
                   state_scales: dict | None = None) -> Weights:
    """Diagonal Q over the design's physical states (position only where position=True) and R
    over the control axes, by Bryson's rule (module docstring)."""
    scales = {**STATE_SCALES, **(state_scales or {})}
    states = design.physical(position)
    q = np.zeros(len(states))
    for block, names in BODY_BLOCKS.items():
        for n in names:
            if n in states:
                q[states.index(n)] = 1.0 / scales[block] ** 2
    r = np.array([input_weight / AXIS_SCALES[a] ** 2 for a in design.axes])
    return Weights(Q=np.diag(q), R=np.diag(r), states=states)


INTEGRAL = [f"{n}_integral" for n in BODY_BLOCKS["position"]]


class LQR(Controller):
    """v = -K (s - s_ref) on the design model's physical states; with integral action also on
    the position error summed over the wingbeats, q_{k+1} = q_k + (p_k - p_ref), so that a
    steady force the design model does not have (a heavier vehicle, a weaker thorax) leaves
    no steady position offset. The sum is the controller's own state (reset() clears it);
    its weight is Bryson's with an acceptable size of 1 mm held for `integral_beats`."""

    name = "lqr"

    def __init__(self, design: DesignModel, weights: Weights | None = None,
                 position: bool = True, input_weight: float = 30.0, integral: bool = False,
                 integral_beats: float = 30.0):
        self.design = design
        self.weights = weights or bryson_weights(design, position, input_weight)
        self.idx = design.index(self.weights.states)
        A = design.Phi[np.ix_(self.idx, self.idx)]
        B = design.Gamma[self.idx, :]
        Q, R = self.weights.Q, self.weights.R
        self.integral = integral
        self.position = []  # the position's entries within idx (integral action)
        if integral:
            if not all(n in self.weights.states for n in BODY_BLOCKS["position"]):
                raise ValueError("integral action needs the position among the LQR's states "
                                 "(feedback with motion capture, or the true state)")
            self.position = [self.weights.states.index(n) for n in BODY_BLOCKS["position"]]
            n, k = A.shape[0], len(self.position)
            S = np.zeros((k, n))
            S[np.arange(k), self.position] = 1.0
            A = np.block([[A, np.zeros((n, k))], [S, np.eye(k)]])
            B = np.vstack([B, np.zeros((k, B.shape[1]))])
            q = 1.0 / (STATE_SCALES["position"] * integral_beats) ** 2
            Q = scipy.linalg.block_diag(Q, q * np.eye(k))
        self.states = list(self.weights.states) + (INTEGRAL if integral else [])
        self.A, self.B, self.Q, self.R = A, B, Q, R  # of the (augmented) design model
        P = scipy.linalg.solve_discrete_are(A, B, Q, R)
        self.K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        self.P = P  # the cost-to-go: the terminal cost of an MPC with the same weights
        self.closed_loop_design = A - B @ self.K
        self.q = np.zeros(len(self.position))

    @property
    def spectral_radius(self) -> float:
        """Of the closed loop on the design model itself."""
        return float(np.max(np.abs(np.linalg.eigvals(self.closed_loop_design))))

    def reset(self):
        self.q = np.zeros(len(self.position))

    def error(self, estimate, reference=None) -> np.ndarray:
        """The error the gain acts on: s - s_ref over idx, then the position sum."""
        e = np.asarray(estimate, float)[self.idx]
        if reference is not None:
            e = e - np.asarray(reference, float)[self.idx]
        return np.r_[e, self.q]

    def advance(self, error: np.ndarray) -> None:
        """After a wingbeat's command: add its position error to the sum."""
        if self.integral:
            self.q = self.q + error[self.position]

    def step(self, estimate, reference=None):
        e = self.error(estimate, reference)
        self.advance(e)
        return -self.K @ e
