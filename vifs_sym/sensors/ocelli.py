"""Ocelli: four photoreceptors that compare sky light pairwise (reference Sec. VII A, Eq. 21).

Geometry (body frame: x forward, y left, z up). The four receptor axes share the latitude lambda
(elevation above the body x-y plane) and sit at body azimuths beta = 90, 270, 180, 0 deg:

    P1 left  a1 = ( 0,  cos l, sin l)     P2 right a2 = ( 0, -cos l, sin l)
    P3 rear  a3 = (-cos l, 0,  sin l)     P4 front a4 = ( cos l, 0,  sin l)

so their axes form a pyramid with its apex at the head. Outputs (Eq. 21), times `gain`:

    y1 = I(P1) - I(P2),   y2 = I(P3) - I(P4),   plus the four raw intensities I1..I4.

Signs. With R = Rz(yaw) Ry(pitch) Rx(roll): a positive roll phi (right wing down) lifts the left
axis to elevation lambda + phi and drops the right one to lambda - phi (the z component of R a1 is
sin(lambda + phi)); a positive pitch theta (nose down) lifts the rear axis to lambda + theta and
drops the front one to lambda - theta. A sky that is brightest at the zenith and falls off
monotonically with the angle from it therefore gives y1 ~ k_o roll and y2 ~ k_o pitch with k_o > 0,
as the reference states. For a point receptor (half-angle 0) under OutdoorSky with the sun at the
zenith, I(e) = I_min + dI ((1 + sin e)/2)^k, and k_o = dI k cos(lambda) ((1 + sin lambda)/2)^(k-1).

Cone integration. Each receptor reports the mean radiance over the cone of half-angle alpha about
its axis, weighted by solid angle (an ideal photodiode with a flat acceptance inside the cone):

    I(P) = 1/Omega int_cone I(d) dOmega,   dOmega = sin(theta) dtheta dphi = -d(cos theta) dphi.

The rule is fixed, so the output stays a closed SX expression: n_polar Gauss-Legendre nodes in
u = cos(theta) on [cos alpha, 1] (uniform in u is uniform in solid angle, so no extra weight) times
n_azimuth equally spaced azimuths (phi_j = 2 pi j / n_azimuth, the rule that is exact for
trigonometric polynomials of degree < n_azimuth). The rule integrates a sky that is a polynomial of
degree <= min(2 n_polar - 1, n_azimuth - 1) in the direction's components exactly (OutdoorSky with
an integer sharpness k is one of degree k). Default 3 x 8 = 24 points per receptor: exact for
degree <= 5. The local frame of each cone is built from its azimuth beta, so the four cones are
exact rotated copies of one another about the body z axis (the sensor is symmetric by
construction, to round-off, whatever the order).

Default geometry (an estimate; the reference gives no numbers): latitude 55 deg, half-angle
30 deg, so upright the cones span elevations 25-85 deg: above the horizon, and clear of the
zenith, where a zenith-peaked sky is flat and a tilt would change little. Under the default
OutdoorSky (sun at the zenith, sharpness 2) this gives k_o = 0.823 per rad (closed form from
the cap moments in tests/test_ocelli.py), and y1 rises monotonically with roll up to 64 deg
(62.3 deg for point receptors). `ocelli_gain` returns k_o for any sensor and sky.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..environment import OutdoorSky, Sky
from ..frames import euler_to_rotation
from .base import Sensor, SensorContext, merged_params

# body azimuths of the axes: P1 left, P2 right, P3 rear, P4 front
RECEPTOR_AZIMUTHS = (math.pi / 2, 3 * math.pi / 2, math.pi, 0.0)


@dataclass(frozen=True)
class OcelliParams:
    latitude: float = math.radians(55.0)  # rad, elevation of every axis above the body x-y plane
    half_angle: float = math.radians(30.0)  # rad, acceptance cone; 0 = ideal point receptor
    n_polar: int = 3  # Gauss-Legendre nodes in cos(theta)
    n_azimuth: int = 8  # equally spaced azimuths about the axis
    gain: float = 1.0  # photoreceptor responsivity (output per unit radiance)
    noise_std: float = 0.0  # std of the additive noise on every output

    def __post_init__(self):
        if not 0.0 <= self.half_angle < math.pi / 2:
            raise ValueError(f"half_angle = {self.half_angle}; expected 0 <= half_angle < pi/2")
        if not -math.pi / 2 < self.latitude < math.pi / 2:
            raise ValueError(f"latitude = {self.latitude}; expected |latitude| < pi/2")
        if self.n_polar < 1 or self.n_azimuth < 1:
            raise ValueError(f"n_polar = {self.n_polar}, n_azimuth = {self.n_azimuth}; "
                             "expected >= 1")
        if self.noise_std < 0:
            raise ValueError(f"noise_std = {self.noise_std}; expected >= 0")


def _cone_rule(half_angle: float, n_polar: int, n_azimuth: int):
    """(u = cos theta nodes, azimuth nodes, weights (n_polar * n_azimuth,), summing to 1)."""
    if half_angle == 0.0:
        return np.array([1.0]), np.array([0.0]), np.array([1.0])
    x, w = np.polynomial.legendre.leggauss(n_polar)
    c = math.cos(half_angle)
    u = 0.5 * (1 + c) + 0.5 * (1 - c) * x  # [-1, 1] -> [cos alpha, 1]
    phi = 2 * np.pi * np.arange(n_azimuth) / n_azimuth
    weights = np.repeat(w / w.sum(), n_azimuth) / n_azimuth
    return u, phi, weights


class Ocelli(Sensor):
    """Four-photoreceptor ocelli (see the module docstring). No states."""

    def __init__(self, params: OcelliParams | None = None, name: str = "ocelli",
                 raw_outputs: bool = True, **overrides):
        """params: geometry and quadrature (default OcelliParams()); overrides: fields of it,
        e.g. Ocelli(half_angle=0.0). raw_outputs: also output the four intensities."""
        self.params = merged_params(OcelliParams, params, overrides, "ocelli")
        self.name = name
        self.raw_outputs = raw_outputs
        self._directions, self._weights = self._body_directions()

    # ---- geometry

    def axes(self) -> np.ndarray:
        """(4, 3) unit axes of P1..P4 in the body frame."""
        lat = self.params.latitude
        return np.array([[math.cos(lat) * math.cos(b), math.cos(lat) * math.sin(b), math.sin(lat)]
                         for b in RECEPTOR_AZIMUTHS])

    def _body_directions(self):
        """Per receptor, the (n, 3) body-frame quadrature directions; the (n,) weights."""
        p = self.params
        u, phi, weights = _cone_rule(p.half_angle, p.n_polar, p.n_azimuth)
        s = np.sqrt(np.maximum(1 - u**2, 0.0))
        lat = p.latitude
        dirs = []
        for beta, a in zip(RECEPTOR_AZIMUTHS, self.axes(), strict=True):
            e_az = np.array([-math.sin(beta), math.cos(beta), 0.0])
            e_el = np.array([-math.sin(lat) * math.cos(beta), -math.sin(lat) * math.sin(beta),
                             math.cos(lat)])
            d = [ui * a + si * (math.cos(f) * e_el + math.sin(f) * e_az)
                 for ui, si in zip(u, s, strict=True) for f in phi]
            dirs.append(np.array(d))
        return dirs, weights

    # ---- the measurement

    def response(self, R, position, sky: Sky):
        """(y1, y2, I1, I2, I3, I4) times gain, SX (or DM), for the body rotation R and position."""
        intensities = []
        for dirs in self._directions:
            D = R @ ca.DM(dirs.T)  # all of the cone's directions in the inertial frame, 3 x n
            acc = 0
            for j, w in enumerate(self._weights):
                acc = acc + float(w) * sky.intensity(D[:, j], position)
            intensities.append(acc)
        i1, i2, i3, i4 = intensities
        out = [i1 - i2, i3 - i4]
        if self.raw_outputs:
            out += intensities
        return self.params.gain * ca.vertcat(*out)

    def function(self, sky: Sky | None = None) -> ca.Function:
        """(euler = (roll, pitch, yaw), position) -> the outputs, for one sky: build once, then
        evaluate or .map() over many attitudes (cheaper than repeated `measure` calls)."""
        sky = OutdoorSky() if sky is None else sky
        euler, pos = ca.SX.sym("euler", 3), ca.SX.sym("position", 3)
        R = euler_to_rotation(euler[0], euler[1], euler[2])
        return ca.Function(self.name, [euler, pos], [self.response(R, pos, sky)],
                           ["euler", "position"], ["y"])

    def measure(self, roll, pitch, yaw, sky: Sky | None = None, position=(0.0, 0.0, 0.0)):
        """The outputs as a NumPy array at one attitude (numbers in, numbers out)."""
        sky = OutdoorSky() if sky is None else sky
        R = euler_to_rotation(ca.DM(roll), ca.DM(pitch), ca.DM(yaw))
        return np.array(ca.DM(self.response(R, ca.DM(list(position)), sky))).ravel()

    # ---- Sensor interface

    def output_names(self) -> list[str]:
        names = ["y1", "y2"] + (["I1", "I2", "I3", "I4"] if self.raw_outputs else [])
        return [f"{self.name}_{n}" for n in names]

    def primary_outputs(self) -> list[str]:
        """y1 and y2 (roll and pitch), under this sensor's own name; not the raw intensities."""
        return [f"{self.name}_{n}" for n in ("y1", "y2")]

    def equations(self, ctx: SensorContext):
        return ca.SX(0, 1), self.response(ctx.R, ctx.position, ctx.environment.sky)

    def noise_std(self) -> np.ndarray:
        return np.full(len(self.output_names()), self.params.noise_std)


def ocelli_jacobian(sensor: Ocelli, sky: Sky | None = None, position=(0.0, 0.0, 0.0),
                    yaw: float = 0.0) -> np.ndarray:
    """d(y1, y2)/d(roll, pitch) at roll = pitch = 0 (exact, by CasADi differentiation)."""
    sky = OutdoorSky() if sky is None else sky
    ang = ca.SX.sym("ang", 2)
    R = euler_to_rotation(ang[0], ang[1], yaw)
    y = sensor.response(R, ca.DM(position), sky)[0:2]
    J = ca.Function("J", [ang], [ca.jacobian(y, ang)])
    return np.array(J([0.0, 0.0]))


def ocelli_gain(sensor: Ocelli, sky: Sky | None = None, position=(0.0, 0.0, 0.0)) -> float:
    """k_o: the small-angle slope dy1/droll at upright (for a sky symmetric about the zenith it
    equals dy2/dpitch, by the sensor's symmetry)."""
    return float(ocelli_jacobian(sensor, sky, position)[0, 0])
