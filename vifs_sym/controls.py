"""Control parameters: what trim, maneuvers and controllers change in the wing motion.

The wing motion of kinematics.py has ten parameters per wing. Four of them move the wingbeat
mean wrench strongly and cheaply, and are what a trim solves for and a controller commands once
per wingbeat (docs/design-notes.md): per wing the stroke amplitude, the stroke offset, the
mid-stroke angle of attack and the rotation timing. The two shapes (stroke and rotation) stay at
a base wingbeat's values, as do the rotation offset and the deviation (forward-flight trim frees
the rotation offset too: `ControlMap(u_base, names)`). This module is the one place that says so:

- `ControlMap(u_base)`: the 8 control parameters z -> the 20 kinematic parameters u, for NumPy
  and CasADi alike, the rest held at u_base;
- `CONTROL_AXES` and `mixer()`: the mirror-symmetric (collective) and antisymmetric
  (differential) combinations of the two wings a control engineer thinks in;
- `kinematic_bounds`, `control_bounds`: the parameters' ranges inside the mechanical limits;
- `stroke_extent`: how far forward and back each wing's stroke reaches, which the mechanical
  limit |stroke| <= stroke_max bounds (the stroke-reach limit).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .kinematics import kinematics_layout
from .layout import Layout

CONTROL_PARAMS = ("amplitude", "offset", "aoa_mid", "rotation_phase")
WINGS = ("left", "right")
CONTROLS = [f"{n}_{w}" for w in WINGS for n in CONTROL_PARAMS]

# differential = left + delta / 2, right - delta / 2: a unit differential input changes the
# left-right difference by one unit
CONTROL_AXES = {
    "collective_amplitude": {"amplitude_left": 1.0, "amplitude_right": 1.0},
    "differential_amplitude": {"amplitude_left": 0.5, "amplitude_right": -0.5},
    "collective_offset": {"offset_left": 1.0, "offset_right": 1.0},
    "differential_offset": {"offset_left": 0.5, "offset_right": -0.5},
    "differential_aoa": {"aoa_mid_left": 0.5, "aoa_mid_right": -0.5},
    "differential_rotation_phase": {"rotation_phase_left": 0.5, "rotation_phase_right": -0.5},
}


def control_layout() -> Layout:
    """Layout of the 8 control parameters: the left wing's four, then the right wing's."""
    return Layout([(w, [f"{n}_{w}" for n in CONTROL_PARAMS]) for w in WINGS])


def mixer() -> np.ndarray:
    """(8 control parameters) x (control axes) matrix M: z - z_base = M v."""
    M = np.zeros((len(CONTROLS), len(CONTROL_AXES)))
    for j, combo in enumerate(CONTROL_AXES.values()):
        for name, w in combo.items():
            M[CONTROLS.index(name), j] = w
    return M


class ControlMap:
    """z (control parameters, `CONTROLS` order unless `names` says others) -> u (20 kinematic
    parameters), the rest held at those of u_base."""

    def __init__(self, u_base, names=None):
        self.u_base = np.asarray(u_base, dtype=float).ravel()
        lay = kinematics_layout()
        if self.u_base.size != lay.size:
            raise ValueError(f"u_base has {self.u_base.size} entries; expected {lay.size} "
                             f"({lay.names})")
        self.names = list(CONTROLS if names is None else names)
        unknown = [n for n in self.names if n not in lay.names]
        if unknown:
            raise ValueError(f"control names {unknown}: expected kinematic parameters of "
                             f"{lay.names}")
        self.index = [lay.index(n) for n in self.names]
        self.z_base = self.u_base[self.index]

    @property
    def layout(self) -> Layout:
        """The layout of z: control_layout() for the default names."""
        if self.names == CONTROLS:
            return control_layout()
        return Layout([("controls", self.names)])

    def expr(self, z):
        """u as a CasADi expression of z (SX or MX)."""
        u = [z.__class__(float(v)) for v in self.u_base]
        for i, j in enumerate(self.index):
            u[j] = z[i]
        return ca.vertcat(*u)

    def kinematics(self, z) -> np.ndarray:
        """u of z for NumPy: (8,) -> (20,), (n, 8) -> (n, 20)."""
        z = np.asarray(z, dtype=float)
        u = np.tile(self.u_base, z.shape[:-1] + (1,))
        u[..., self.index] = z
        return u

    def controls(self, u) -> np.ndarray:
        """The control parameters of kinematics u: (..., 20) -> (..., 8)."""
        return np.asarray(u, dtype=float)[..., self.index]


def stroke_extent(amplitude, offset):
    """(forward, backward) reach of a stroke: offset + amplitude / 2 and amplitude / 2 - offset
    (rad; both must stay within the mechanical stroke_max). NumPy or CasADi."""
    return amplitude / 2 + offset, amplitude / 2 - offset


def stroke_extents(z, layout: Layout | None = None):
    """The four stroke reaches (left forward, left back, right forward, right back) of control
    parameters z (laid out as `layout`, default control_layout()), as a CasADi column or a
    NumPy array (..., 4)."""
    lay = control_layout() if layout is None else layout
    parts = []
    for w in WINGS:
        parts += stroke_extent(lay.get(z, f"amplitude_{w}"), lay.get(z, f"offset_{w}"))
    if isinstance(z, np.ndarray):
        return np.stack(parts, axis=-1)
    return ca.vertcat(*parts)


def rotation_extents(u):
    """How far each wing's rotation reaches, leading edge forward and back: rotation_offset +-
    (pi/2 - aoa_mid) (rad; within the mechanical rotation_max), left then right, of the
    kinematic parameters u (20; CasADi column or NumPy)."""
    lay = kinematics_layout()
    parts = []
    for w in WINGS:
        plateau = np.pi / 2 - lay.get(u, f"aoa_mid_{w}")
        offset = lay.get(u, f"rotation_offset_{w}")
        parts += [offset + plateau, plateau - offset]
    if isinstance(u, np.ndarray):
        return np.stack(parts, axis=-1)
    return ca.vertcat(*parts)


def kinematic_bounds(insect) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) bounds of the 20 kinematic parameters inside the mechanical stroke and
    rotation limits (the amplitude, offset pair must also satisfy stroke_extent <= stroke_max,
    and pi/2 - aoa_mid + |rotation_offset| <= rotation_max)."""
    lim = insect.limits
    one_lo = [0.0, -lim.stroke_max, 0.0, np.pi / 2 - lim.rotation_max, 0.0, -np.pi / 2,
              -lim.rotation_max, 0.0, -np.pi, -np.pi / 2]
    one_hi = [2 * lim.stroke_max, lim.stroke_max, 0.99, np.pi / 2, 20.0, np.pi / 2,
              lim.rotation_max, np.pi / 2, np.pi, np.pi / 2]
    return np.array(one_lo * 2), np.array(one_hi * 2)


def control_bounds(insect, names=None) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) bounds of the control parameters (CONTROLS or `names`; kinematic_bounds
    restricted)."""
    lo, hi = kinematic_bounds(insect)
    idx = [kinematics_layout().index(n) for n in (CONTROLS if names is None else names)]
    return lo[idx], hi[idx]
