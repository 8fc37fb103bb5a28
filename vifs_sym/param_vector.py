"""The vehicle's part of every model's parameter vector p: its names and its nominal values.

Its own module, below both model.py and sensors/, because the flight model and the sensor
harness (which drives a sensor without the flight model) build the same p.
"""

from __future__ import annotations

import numpy as np

from .params import Insect

PARAMS = [
    ("body", ["mass", "Ixx", "Iyy", "Izz", "damping", "rotational_damping",
              "hinge_x", "hinge_y", "hinge_z", "stroke_plane_angle"]),
    ("wing", ["length", "area", "chord_max", "r2", "c_hat", "x0", "root_offset"]),
    ("environment", ["air_density", "gravity", "wind_x", "wind_y", "wind_z"]),
    ("kinematics", ["frequency"]),
]


def nominal_params(ins: Insect) -> np.ndarray:
    """The values of PARAMS for this vehicle, in SI units, in PARAMS order."""
    b, w, e, k = ins.body, ins.wing, ins.environment, ins.kinematics
    return np.array([
        b.mass, *b.inertia, b.damping, b.rotational_damping, *b.hinge_offset,
        b.stroke_plane_angle,
        w.length, w.area, w.chord_max, w.r2, w.c_hat, w.x0, w.root_offset,
        e.air_density, e.gravity, *e.wind,
        k.frequency,
    ])
