"""Forward flight as a headwind, and the advance ratio.

A vehicle flying level at U through still air and the same vehicle at rest in a headwind of U
are one problem for the wings and the body: the aerodynamics and the body drag see only the
velocity relative to the air, and gravity is the same (tests/test_forward_flight.py checks
every output at every phase to 1e-12). So an airspeed is the wind parameter of the model, and
trim, orbit, stability and the averaged model need no new state.

The free stream is the air's velocity relative to the vehicle, whatever poses it (an airspeed,
the preset's wind or both); its axes (`stream_axes`) are those in which CFD and experiments
report a wingbeat's forces in forward flight: thrust along the direction of flight, lift
perpendicular to the stream in the vertical plane through it, and the side force.
"""

from __future__ import annotations

import math

import numpy as np

from .params import Insect

MAX_SPEED = 50.0  # m/s: past any insect's or insect-scale robot's airspeed


def forward_flight(insect: Insect, speed: float) -> Insect:
    """The vehicle flying level and forward at `speed` (m/s) relative to the air, as the
    vehicle at rest in the headwind of that speed (added to the preset's own wind)."""
    if not (math.isfinite(speed) and 0 <= speed <= MAX_SPEED):
        raise ValueError(f"speed = {speed!r} m/s; expected a number from 0 to {MAX_SPEED:g}")
    if speed == 0:
        return insect
    wind = np.array(insect.environment.wind, float) - [speed, 0.0, 0.0]
    return insect.replace("environment.wind_m_s", wind.tolist())


def advance_ratio(insect: Insect, speed: float, amplitude: float) -> float:
    """Ellington's advance ratio J = U / (2 Phi f R): the free stream's speed U (m/s, the
    magnitude of the air's velocity relative to the vehicle, whatever its source) over the mean
    wing-tip speed of a stroke of peak-to-peak amplitude Phi (rad). A wing that does not
    move (Phi = 0) has no tip speed: J is infinite in a stream and 0 without one."""
    tip_speed = 2 * amplitude * insect.kinematics.frequency * insect.wing.length
    if tip_speed == 0:
        return math.inf if speed > 0 else 0.0
    return float(speed / tip_speed)


def stream_axes(air_velocity, heading: float = 0.0) -> np.ndarray:
    """The stream's axes as the rows of a matrix, in inertial coordinates: thrust (the direction
    of flight, against `air_velocity`, the air's velocity relative to the vehicle), side (+ to
    the left, horizontal) and lift (perpendicular to the stream in the vertical plane through
    it, + up); right-handed like the body's x, y, z. Without a stream the direction of flight
    is the heading (yaw, rad), so lift is the vertical force; a vertical stream has no vertical
    plane of its own, and the heading's is taken."""
    v = np.asarray(air_velocity, dtype=float)
    speed = float(np.linalg.norm(v))
    ahead = np.array([math.cos(heading), math.sin(heading), 0.0])
    thrust = -v / speed if speed > 0 else ahead
    side = np.cross([0.0, 0.0, 1.0], thrust)
    norm = float(np.linalg.norm(side))
    side = side / norm if norm > 1e-12 else np.cross([0.0, 0.0, 1.0], ahead)
    return np.array([thrust, side, np.cross(thrust, side)])
