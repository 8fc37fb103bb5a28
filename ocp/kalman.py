"""State estimation at the wingbeat rate: a Kalman filter on the design model (ocp.design).

Why this filter: the controller acts once per wingbeat, and the design model is exact to first
order at that rate (the one-wingbeat map, sensor filters included), so a discrete Kalman filter
on it needs no averaging; a continuous filter would have to run inside the integrator at the
step rate for no better information: every sensor is read as a wingbeat mean. Two departures
from the textbook steady-state filter, both measured (docs/design-notes.md, Flight control):
the gain follows the Riccati recursion from a stated prior of the start (START_SPREAD) to the
steady gain, since the start is a disturbance the filter has not seen; and the prediction may
be the nominal vehicle's own wingbeat from the prior (`update(..., predicted=)`, computed by the
closed loop), since nothing onboard measures vertical velocity and the linear map misses the
lift a tilt costs. The gains do not depend on the data, so the LQR loop with its filter still
compiles into one C function (analysis.compiled_loop).

At each wingbeat boundary k+1 the filter has the readings of wingbeat k:
- the sensors' wingbeat means, y_k = y_0 + C s_k + D v_k (ocp.design.DesignModel);
- optionally a motion-capture position sample taken `latency` seconds before the boundary,
  p(t_{k+1} - L) ~ p_{k+1} - L R_0 v_body,k+1, written through the map as a function of
  (s_k, v_k) as well (one sample a wingbeat: the capture rate must be at least the wingbeat
  frequency).
It corrects s_k with them, then predicts s_{k+1} = Phi s_k + Gamma v_k, which the controller
uses for v_{k+1}. Nothing onboard observes the position (docs/design-notes.md), so without
motion capture the position states are left out of the filter (they would be undetectable).

Noise, per reading, as the deviation of the state the reading mainly measures that the noise
is equivalent to (so the numbers mean something): ocelli 0.5 deg of roll or pitch, halteres
0.3 rad/s, compass 1 deg of heading, optic flow 1 cm/s forward; motion capture 0.1 mm (these
are estimates for a wingbeat mean; see docs/design-notes.md). The same numbers seed the noise
the closed loop draws, so the filter is tuned to the noise it meets unless told otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from vifs_sym.frames import euler_to_rotation

from .control_interface import Estimator
from .design import POSITION, DesignModel

# reading -> (the state it mainly measures, the default noise as a deviation of that state),
# or (None, the noise in the reading's own units)
READING_NOISE = {
    "ocelli_y1": ("roll", np.radians(0.5)), "ocelli_y2": ("pitch", np.radians(0.5)),
    "compass": ("yaw", np.radians(1.0)),
    "haltere_wx": ("wx", 0.3), "haltere_wy": ("wy", 0.3), "haltere_wz": ("wz", 0.3),
    # a Reichardt detector behind high-pass filters answers slow drift at the third power of
    # its temporal frequency: at hover the flow carries next to no linear information, so it
    # gets a noise of ~1 % of the flow it reads in forward flight (vifs terrain: 1e-2 - 1e-1)
    "optic_flow": (None, 1e-3),
}
MOCAP = ["mocap_x", "mocap_y", "mocap_z"]
# process noise per wingbeat (std of the unmodelled change of a state over one wingbeat)
PROCESS_NOISE = {"velocity": 2e-3, "angular_velocity": 0.05, "attitude": np.radians(0.02),
                 "position": 1e-5, "other": 1e-6}
# what the filter assumes of the start (std of the body's deviation from the orbit when the
# loop is closed; the wings, the sensors' filters and the previous command start known): a
# disturbance it has not seen, so its first readings must count for more than the steady gain
# gives them (with the steady gain a 15 deg start took ~10 wingbeats to be believed, and the
# velocity the body picked up meanwhile stayed in the estimate's error)
START_SPREAD = {"position": 1e-2, "attitude": np.radians(20.0), "velocity": 0.02,
                "angular_velocity": 5.0}


@dataclass
class MotionCapture:
    """A motion-capture position sensor: noise std (m), latency (s), sample rate (Hz)."""

    noise: float = 1e-4
    latency: float = 2e-3
    rate: float = 500.0

    def check(self, frequency: float) -> None:
        if not (np.isfinite(self.noise) and self.noise > 0):
            raise ValueError(f"mocap noise = {self.noise}; expected a positive std in m")
        if not (np.isfinite(self.latency) and 0 <= self.latency < 1 / frequency):
            raise ValueError(f"mocap latency = {self.latency}; expected 0 <= latency < one "
                             f"wingbeat ({1 / frequency:.4g} s)")
        if not (np.isfinite(self.rate) and self.rate >= frequency):
            raise ValueError(f"mocap rate = {self.rate}; expected at least the wingbeat "
                             f"frequency ({frequency:g} Hz): one sample a wingbeat")


@dataclass
class MeasurementModel:
    names: list[str]
    y0: np.ndarray
    C: np.ndarray  # in the filter's states
    D: np.ndarray  # in the control axes
    std: np.ndarray  # noise std of each reading
    mocap: MotionCapture | None = None


def measurement_model(design: DesignModel, states: list[str], mocap: MotionCapture | None,
                      noise: dict | None = None) -> MeasurementModel:
    """The readings of one wingbeat as an affine function of (s_k, v_k), over `states`."""
    idx = design.index(states)
    names, rows_C, rows_D, y0, std = [], [], [], [], []
    noise = noise or {}
    dc = steady_gains(design)
    for i, n in enumerate(design.measured):
        if n not in READING_NOISE and n not in noise:
            raise ValueError(f"no noise level for the reading {n!r}; give one (noise={{...}})")
        state, sigma = READING_NOISE.get(n, (None, 0.0))
        sigma = noise.get(n, sigma)
        gain = 1.0 if state is None else abs(dc[i, design.states.index(state)])
        names.append(n)
        rows_C.append(design.C[i, idx])
        rows_D.append(design.D[i])
        y0.append(design.y0[i])
        std.append(max(gain * sigma, 1e-12))
    if mocap is not None:
        mocap.check(design.insect.kinematics.frequency)
        # p(t_{k+1} - L) = p_{k+1} - L R_0 v_{k+1}, and s_{k+1} = Phi s_k + Gamma v_k
        att = design.model.state.get(design.x_orbit, "attitude")
        R0 = np.array(euler_to_rotation(*att)).astype(float)
        S = np.zeros((3, len(design.states)))
        S[:, design.index(POSITION)] = np.eye(3)
        S[:, design.index(["vx", "vy", "vz"])] -= mocap.latency * R0
        # on the orbit the reading is the orbit's own position `latency` before the boundary
        # (the orbit rocks within a wingbeat: its velocity at phase 0 is not its mean)
        on_orbit = position_before_end(
            design.orbit_beat[:, design.model.state.indices("position")], design.period,
            mocap.latency)
        for j, n in enumerate(MOCAP):
            names.append(n)
            rows_C.append((S @ design.Phi)[j, idx])
            rows_D.append((S @ design.Gamma)[j])
            y0.append(on_orbit[j])
            std.append(mocap.noise)
    return MeasurementModel(names=names, y0=np.array(y0), C=np.array(rows_C),
                            D=np.array(rows_D), std=np.array(std), mocap=mocap)


def position_before_end(P: np.ndarray, T: float, latency: float) -> np.ndarray:
    """The position `latency` before the end of a wingbeat of period T, linearly interpolated
    between the integrator's step boundaries P (S+1, 3): what a motion-capture sample taken
    then reads."""
    S = P.shape[0] - 1
    s = (T - latency) / T * S
    i = min(int(np.floor(s)), S - 1)
    w = s - i
    return (1 - w) * P[i] + w * P[i + 1]


def steady_gains(design: DesignModel) -> np.ndarray:
    """The readings' steady-state response to a held deviation of each state (rows: readings,
    columns: the design's states; zero for the sensors' own states): the sensors' filters
    settled, y = (C_x + C_s (I - A_ss)^-1 A_sx) dx. A reading taken through a filter with memory
    (the haltere's demodulation) answers its wingbeat's start only in part; its steady gain is
    the calibration."""
    sensor = set(design.states) - set(design.physical())
    s_idx = [i for i, n in enumerate(design.states) if n in sensor]
    x_idx = [i for i, n in enumerate(design.states) if n not in sensor]
    out = np.zeros_like(design.C)
    if not s_idx:
        out[:, x_idx] = design.C[:, x_idx]
        return out
    A_ss = design.Phi[np.ix_(s_idx, s_idx)]
    A_sx = design.Phi[np.ix_(s_idx, x_idx)]
    settle = np.linalg.solve(np.eye(len(s_idx)) - A_ss, A_sx)
    out[:, x_idx] = design.C[:, x_idx] + design.C[:, s_idx] @ settle
    return out


BLOCKS = {"position": POSITION, "attitude": ["roll", "pitch", "yaw"],
          "velocity": ["vx", "vy", "vz"], "angular_velocity": ["wx", "wy", "wz"]}


def block_covariance(states: list[str], std_by_block: dict) -> np.ndarray:
    """Diagonal covariance over `states`: the body's blocks by name, the rest std "other"."""
    std = np.full(len(states), std_by_block.get("other", 0.0))
    for block, names in BLOCKS.items():
        for n in names:
            if n in states:
                std[states.index(n)] = std_by_block[block]
    return np.diag(std**2)


def process_covariance(design: DesignModel, states: list[str], process: dict | None = None
                       ) -> np.ndarray:
    return block_covariance(states, {**PROCESS_NOISE, **(process or {})})


@dataclass
class KalmanFilter(Estimator):
    """Discrete Kalman filter over `states` of the design model. From the start's prior
    covariance P0 (START_SPREAD) its gain follows the Riccati recursion, wingbeat by wingbeat,
    to the steady-state gain L; the sequence does not depend on the data, so it is computed
    once (`gains`) and a compiled loop can take it as an input."""

    design: DesignModel
    states: list[str]
    measurement: MeasurementModel
    L: np.ndarray  # correction gain (steady state)
    P: np.ndarray  # prior covariance (steady state)
    A: np.ndarray
    B: np.ndarray
    gains: np.ndarray = field(default=None, repr=False)  # (k, nf, nm): the first wingbeats'
    estimate: np.ndarray = field(default=None)  # s_k before the correction (prior)
    beat: int = 0  # corrections made since reset()

    @classmethod
    def build(cls, design: DesignModel, mocap: MotionCapture | None = None,
              noise: dict | None = None, process: dict | None = None,
              start: bool = True) -> KalmanFilter:
        """start=False: the steady gain from the first wingbeat (the filter knew the start)."""
        states = [n for n in design.states if mocap is not None or n not in POSITION]
        meas = measurement_model(design, states, mocap, noise)
        idx = design.index(states)
        A, B = design.Phi[np.ix_(idx, idx)], design.Gamma[idx, :]
        Q = process_covariance(design, states, process)
        R = np.diag(meas.std**2)
        P = scipy.linalg.solve_discrete_are(A.T, meas.C.T, Q, R)
        L = P @ meas.C.T @ np.linalg.inv(meas.C @ P @ meas.C.T + R)
        radius = np.max(np.abs(np.linalg.eigvals(A - A @ L @ meas.C)))
        if not radius < 1 - 1e-9:
            raise ValueError(
                f"the readings {meas.names} do not make the states {states} detectable (the "
                f"estimation error's spectral radius is {radius:.12g}); add a sensor that "
                "sees the neutral states (the compass for yaw, motion capture for position)")
        P0 = block_covariance(states, {**START_SPREAD, "other": 0.0}) if start else P
        return cls(design=design, states=states, measurement=meas, L=L, P=P, A=A, B=B,
                   gains=_gain_sequence(A, meas.C, Q, R, P0, L), estimate=np.zeros(len(states)))

    def gain(self, k: int) -> np.ndarray:
        """The correction gain of the k-th correction after reset()."""
        return self.gains[k] if k < len(self.gains) else self.L

    def reset(self, estimate=None) -> None:
        self.estimate = np.zeros(len(self.states)) if estimate is None else np.asarray(
            estimate, float).copy()
        self.beat = 0

    def update(self, y: np.ndarray, v: np.ndarray, predicted=None) -> np.ndarray:
        """Correct s_k with wingbeat k's readings y (measurement.names) under its command v,
        predict s_{k+1}; returns the prediction (also kept as the next prior).

        predicted: (y_hat, s_next), the readings and the next state that the nonlinear model
        gives from the prior under v (one simulated wingbeat of the nominal vehicle; over
        self.states), for an extended filter with the steady gain: the correction L innovation
        is small and is carried through the map linearly, s_{k+1} = F(s_k^-) + A L innovation.
        Without it, the linear map's own h and F."""
        m = self.measurement
        if predicted is None:
            y_hat = m.y0 + m.C @ self.estimate + m.D @ v
            s_next = self.A @ self.estimate + self.B @ v
        else:
            y_hat, s_next = predicted
        correction = self.gain(self.beat) @ (y - y_hat)
        self.beat += 1
        self.estimate = s_next + self.A @ correction
        return self.estimate

    def full(self, estimate: np.ndarray | None = None) -> np.ndarray:
        """An estimate over the design's whole s (the states the filter leaves out at 0)."""
        s = np.zeros(len(self.design.states))
        s[self.design.index(self.states)] = self.estimate if estimate is None else estimate
        return s


def _gain_sequence(A, C, Q, R, P0, L_steady, tol: float = 1e-6, max_beats: int = 2000
                   ) -> np.ndarray:
    """The time-varying gains L_k = P_k C' (C P_k C' + R)^-1 from the prior P_0, with
    P_{k+1} = A (I - L_k C) P_k A' + Q, until they are within tol (relative) of L_steady."""
    out, P = [], P0
    scale = np.max(np.abs(L_steady))
    for _ in range(max_beats):
        L = np.linalg.solve(C @ P @ C.T + R, C @ P).T
        if np.max(np.abs(L - L_steady)) <= tol * scale:
            break
        out.append(L)
        I_LC = np.eye(len(P)) - L @ C
        P = A @ (I_LC @ P @ I_LC.T + L @ R @ L.T) @ A.T + Q  # Joseph form: stays symmetric
    return np.array(out).reshape(len(out), *L_steady.shape)
