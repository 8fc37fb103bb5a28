"""Frequency responses: the thorax actuator, and the hovering vehicle from kinematic inputs to
attitude.

The vehicle responses come from the linearised averaged model (ocp.linearize). Its eight
inputs are per-wing parameters; a control engineer thinks in mirror-symmetric and antisymmetric
combinations, so they are mixed into the control axes of vifs_sym.controls (CONTROL_AXES):
collective and differential stroke amplitude, collective and differential stroke offset,
differential angle of attack and differential rotation timing (differential = left + delta/2,
right - delta/2). The averaged model is valid well below
the wingbeat frequency; responses are given up to a quarter of it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import vifs_sym as vs
from ocp.linearize import Linearization
from vifs_sym import actuator as act
from vifs_sym.controls import CONTROL_AXES, mixer

ATTITUDE = ["roll", "pitch", "yaw"]

# what 0 dB is in the figures (the Bode data stays SI: rad per N m, rad per rad)
ACTUATOR_DB = (np.degrees(1.0) * 1e-6, "1 deg of wing angle per uN m of input torque")
ACTUATOR_NOTE = ("inputs: the thorax torques u_stroke, u_rotation of one wing; outputs: its "
                 "stroke and rotation angles")
VEHICLE_DB = (1.0, "1 deg of attitude per deg of control axis")
VEHICLE_NOTE = ("inputs: control axes (deg, as the attitude); differential = left + delta/2, "
                "right - delta/2; collective = both wings")


def attitude_model(lin: Linearization):
    """The linearised hover from the control axes (rad) to roll, pitch, yaw (rad), as a
    python-control StateSpace."""
    import control  # ~1.7 s to import: only where it is used
    C = np.zeros((3, len(lin.states)))
    for i, n in enumerate(ATTITUDE):
        C[i, lin.states.index(n)] = 1.0
    return control.ss(lin.A, lin.B @ mixer(), C, np.zeros((3, len(CONTROL_AXES))),
                      states=lin.states, inputs=list(CONTROL_AXES), outputs=ATTITUDE)


@dataclass
class Bode:
    freqs_hz: np.ndarray
    response: np.ndarray  # complex (n_freq, n_out, n_in)
    outputs: list[str]
    inputs: list[str]

    def magnitude_db(self) -> np.ndarray:
        return 20 * np.log10(np.maximum(np.abs(self.response), 1e-300))

    def phase_deg(self) -> np.ndarray:
        return np.degrees(np.unwrap(np.angle(self.response), axis=0))

    def to_dict(self) -> dict:
        return {"freqs_Hz": self.freqs_hz.tolist(), "outputs": self.outputs,
                "inputs": self.inputs, "magnitude_dB": self.magnitude_db().tolist(),
                "phase_deg": self.phase_deg().tolist()}


def actuator_bode(insect: vs.Insect, freqs_hz=None) -> Bode:
    f0 = insect.actuator.resonance_freq
    f = np.geomspace(f0 / 30, f0 * 10, 400) if freqs_hz is None else np.asarray(freqs_hz)
    G = act.frequency_response(act.thorax_matrices(insect), f)
    return Bode(f, G, ["stroke", "rotation"], ["u_stroke", "u_rotation"])


def vehicle_bode(insect: vs.Insect, lin: Linearization, freqs_hz=None) -> Bode:
    fb = insect.kinematics.frequency
    f = np.geomspace(fb / 3000, fb / 4, 300) if freqs_hz is None else np.asarray(freqs_hz)
    sys = attitude_model(lin)
    resp = sys(2j * np.pi * f)  # (n_out, n_in, n_freq)
    return Bode(f, np.moveaxis(np.asarray(resp), -1, 0), ATTITUDE, list(CONTROL_AXES))
