"""The world the insect flies in: sky light, the Earth's magnetic field, the ground, wind.

Every element is a parametrised function written in CasADi, so it works on SX inside the model
(and on plain numbers for plots). Directions are unit vectors in the inertial frame (z up);
positions are inertial (m).

Sky light I(d): the radiance seen along direction d (the reference's I(latitude, longitude), with
latitude = elevation above the horizon and longitude = azimuth from +x towards +y):
- OutdoorSky: brightest at the sun, falling monotonically with the angle gamma from it,
  I = I_min + (I_max - I_min) ((1 + cos gamma) / 2)^k.
- IndoorLamp: a lamp at a fixed position, the same law about the direction from the insect to
  the lamp, scaled by the inverse square of the distance, plus an ambient level.
- TableSky: a user table on a latitude-longitude grid, fitted by least squares with a polynomial
  of degree L in (x, y, z) of the direction (on the sphere: the spherical harmonics of degree <= L),
  which is smooth and cheap to evaluate symbolically; the fit residual is reported.

Magnetic field: B = B0 (cos I cos D, cos I sin D, -sin I), inclination I positive downward
(northern hemisphere), declination D measured from +x towards +y.

Ground: a height profile h(x, y) (a base level plus Gaussian bumps or ridges) and a luminance
texture L(x, y) (a sum of gratings with a 1/f amplitude spectrum and random phases from a seed).
`Ground.ray_hit` intersects a viewing ray with it.

Wind: the steady wind of the preset (model parameters wind_x, wind_y, wind_z) plus optional gusts:
a frozen field of sinusoidal modes travelling with the mean wind, or a "1 - cosine" discrete gust
whose numbers are parameters of the model (`Environment.param_names`), so that gusts of any
speed, direction and timing share one compiled model (a Monte Carlo draws one per run).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np


def direction(latitude, longitude):
    """Unit vector of a latitude (elevation) and longitude (azimuth), radians."""
    return ca.vertcat(ca.cos(latitude) * ca.cos(longitude),
                      ca.cos(latitude) * ca.sin(longitude), ca.sin(latitude))


# ---------------------------------------------------------------------------------------------
# Sky light


class Sky:
    def intensity(self, d, position=None):
        raise NotImplementedError


@dataclass(frozen=True)
class OutdoorSky(Sky):
    sun_elevation: float = math.pi / 2  # rad; zenith by default (a symmetric sky)
    sun_azimuth: float = 0.0
    i_max: float = 1.0
    i_min: float = 0.1
    sharpness: float = 2.0  # k: larger = light more concentrated around the sun

    def sun_direction(self):
        return np.array(direction(self.sun_elevation, self.sun_azimuth)).ravel()

    def intensity(self, d, position=None):
        cos_gamma = ca.dot(ca.DM(self.sun_direction()), d)
        return self.i_min + (self.i_max - self.i_min) * ((1 + cos_gamma) / 2) ** self.sharpness


@dataclass(frozen=True)
class IndoorLamp(Sky):
    lamp_position: tuple[float, float, float] = (0.0, 0.0, 2.0)
    i_max: float = 1.0  # at the reference distance
    reference_distance: float = 2.0
    ambient: float = 0.05
    sharpness: float = 8.0

    def intensity(self, d, position=None):
        pos = ca.DM.zeros(3) if position is None else position
        to_lamp = ca.DM(self.lamp_position) - pos
        dist = ca.sqrt(ca.dot(to_lamp, to_lamp))
        cos_gamma = ca.dot(to_lamp / dist, d)
        lamp = self.i_max * (self.reference_distance / dist) ** 2
        return self.ambient + lamp * ((1 + cos_gamma) / 2) ** self.sharpness


class TableSky(Sky):
    """A measured light field I(latitude, longitude) (degrees), smoothly fitted (see module)."""

    def __init__(self, latitude_deg, longitude_deg, values, degree: int = 6):
        lat = np.radians(np.asarray(latitude_deg, dtype=float))
        lon = np.radians(np.asarray(longitude_deg, dtype=float))
        vals = np.asarray(values, dtype=float)
        if vals.shape != (lat.size, lon.size):
            raise ValueError(f"sky table has shape {vals.shape}; expected (len(latitude), "
                             f"len(longitude)) = ({lat.size}, {lon.size})")
        if not np.all(np.isfinite(vals)):
            raise ValueError("sky table has non-finite values; expected finite intensities")
        LA, LO = np.meshgrid(lat, lon, indexing="ij")
        pts = np.stack([np.cos(LA) * np.cos(LO), np.cos(LA) * np.sin(LO), np.sin(LA)], -1)
        pts = pts.reshape(-1, 3)
        self.degree = degree
        self.exponents = [(a, b, n - a - b) for n in range(degree + 1)
                          for a in range(n + 1) for b in range(n + 1 - a)]
        A = np.stack([pts[:, 0] ** a * pts[:, 1] ** b * pts[:, 2] ** c
                      for a, b, c in self.exponents], axis=1)
        # Grid points crowd near the poles: weight each by cos(latitude) (its area on the sphere).
        w = np.sqrt(np.maximum(np.cos(LA).ravel(), 1e-3))
        self.coefficients = np.linalg.lstsq(A * w[:, None], vals.ravel() * w, rcond=1e-10)[0]
        fit = A @ self.coefficients
        self.rms_residual = float(np.sqrt(np.mean((fit - vals.ravel()) ** 2)))

    def intensity(self, d, position=None):
        return sum(float(c) * d[0] ** a * d[1] ** b * d[2] ** k
                   for c, (a, b, k) in zip(self.coefficients, self.exponents, strict=True))


# ---------------------------------------------------------------------------------------------
# Magnetic field


@dataclass(frozen=True)
class MagneticField:
    strength: float = 50e-6  # T
    inclination: float = math.radians(60.0)  # positive: field points below the horizon
    declination: float = 0.0

    def vector(self):
        ci = math.cos(self.inclination)
        return self.strength * np.array([ci * math.cos(self.declination),
                                         ci * math.sin(self.declination),
                                         -math.sin(self.inclination)])


# ---------------------------------------------------------------------------------------------
# Ground


@dataclass(frozen=True)
class Bump:
    """A Gaussian bump of `height` and standard deviation `width` centred at (x, y); y None makes
    it a ridge across the y direction (a profile in x only, as in the reference's Fig. 17)."""

    x: float
    height: float
    width: float
    y: float | None = None


@dataclass(frozen=True)
class Ground:
    level: float = 0.0
    bumps: tuple[Bump, ...] = ()
    mean_luminance: float = 1.0
    contrast: float = 0.5  # texture amplitude as a fraction of the mean (<= 1 keeps L > 0)
    n_gratings: int = 12
    shortest_wavelength: float = 2e-3  # m
    longest_wavelength: float = 50e-3
    seed: int = 1
    texture_1d: bool = False  # gratings along x only (stripes across the flight path)

    def height(self, x, y):
        h = self.level
        for b in self.bumps:
            r2 = (x - b.x) ** 2 if b.y is None else (x - b.x) ** 2 + (y - b.y) ** 2
            h = h + b.height * ca.exp(-r2 / (2 * b.width**2))
        return h

    def _gratings(self):
        rng = np.random.default_rng(self.seed)
        lam = np.geomspace(self.shortest_wavelength, self.longest_wavelength, self.n_gratings)
        ang = np.zeros_like(lam) if self.texture_1d else rng.uniform(0, np.pi, lam.size)
        phase = rng.uniform(0, 2 * np.pi, lam.size)
        amp = lam / lam.sum()  # 1/f amplitude spectrum (amplitude ~ wavelength), sum = 1
        k = 2 * np.pi / lam
        return k * np.cos(ang), k * np.sin(ang), phase, amp

    def luminance(self, x, y):
        kx, ky, ph, amp = self._gratings()
        s = 0
        for i in range(kx.size):
            s = s + amp[i] * ca.cos(kx[i] * x + ky[i] * y + ph[i])
        return self.mean_luminance * (1 + self.contrast * s)

    def ray_hit(self, origin, d, iterations: int = 3):
        """Where the ray origin + s d (d pointing down) meets the ground: s solved by fixed-point
        iterations of s = (z0 - h(x(s), y(s))) / (-d_z), exact after the first for flat ground."""
        down = ca.fmax(-d[2], 1e-3)  # a ray at or above the horizon is clipped to a far hit
        s = (origin[2] - self.level) / down
        for _ in range(iterations if self.bumps else 0):
            hx, hy = origin[0] + s * d[0], origin[1] + s * d[1]
            s = (origin[2] - self.height(hx, hy)) / down
        return origin + s * d, s


# ---------------------------------------------------------------------------------------------
# Wind


@dataclass(frozen=True)
class Gusts:
    """A frozen gust field: n sinusoidal modes of the given rms speed, wavelengths between the
    bounds, random directions and phases (seeded), advected by the steady wind."""

    rms_speed: float = 0.2  # m/s, rms of each component
    n_modes: int = 8
    shortest_wavelength: float = 0.05
    longest_wavelength: float = 2.0
    seed: int = 2

    def velocity(self, t, position, mean_wind, params=None):
        rng = np.random.default_rng(self.seed)
        lam = np.geomspace(self.shortest_wavelength, self.longest_wavelength, self.n_modes)
        u = ca.SX.zeros(3) if isinstance(position, ca.SX) else ca.DM.zeros(3)
        amp = self.rms_speed * math.sqrt(2.0 / self.n_modes)
        for i in range(self.n_modes):
            kdir = rng.normal(size=3)
            kdir /= np.linalg.norm(kdir)
            udir = rng.normal(size=3)
            udir -= kdir * (udir @ kdir)  # transverse: a divergence-free mode
            udir /= np.linalg.norm(udir)
            k = 2 * np.pi / lam[i] * kdir
            ph = rng.uniform(0, 2 * np.pi)
            arg = ca.dot(ca.DM(k), position - mean_wind * t) + ph
            u = u + amp * math.sqrt(3.0) * ca.DM(udir) * ca.sin(arg)
        return u


@dataclass(frozen=True)
class DiscreteGust:
    """A "1 - cosine" gust (the discrete gust of aircraft certification, e.g. EASA CS-25.341):
    the wind rises from zero to `speed` and falls back over `duration` seconds from `start`,
    along the inertial `direction`, the same everywhere (a gust much larger than the insect).
    Smooth (C1) in time, so a fixed-step integrator meets no kink.

    Its numbers are model parameters (PARAMS, values from `param_values`), not constants of
    the expressions: every DiscreteGust gives the same Function, compiled once, and a study
    changes the gust through p."""

    speed: float = 0.3  # m/s, peak
    direction: tuple[float, float, float] = (0.0, 1.0, 0.0)
    start: float = 0.1  # s
    duration: float = 0.05  # s

    PARAMS = ("gust_speed", "gust_direction_x", "gust_direction_y", "gust_direction_z",
              "gust_start", "gust_duration")

    def __post_init__(self):
        d = np.asarray(self.direction, dtype=float)
        if d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) == 0:
            raise ValueError(f"gust direction = {self.direction}; expected 3 finite numbers, "
                             "not all zero")
        if not (math.isfinite(self.speed) and math.isfinite(self.start)
                and math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"gust speed = {self.speed}, start = {self.start}, duration = "
                             f"{self.duration}; expected finite numbers, duration > 0")

    def param_values(self) -> list[float]:
        """The values of PARAMS: the direction as a unit vector."""
        d = np.asarray(self.direction, dtype=float)
        return [float(self.speed), *(d / np.linalg.norm(d)).tolist(), float(self.start),
                float(self.duration)]

    def velocity(self, t, position, mean_wind, params=None):
        """params: the model's parameters by name (PARAMS among them); None: this gust's own
        numbers as constants."""
        if params is None:
            params = dict(zip(self.PARAMS, self.param_values(), strict=True))
        speed, start, duration = (params[k] for k in ("gust_speed", "gust_start",
                                                      "gust_duration"))
        d = ca.vertcat(*(params[f"gust_direction_{c}"] for c in "xyz"))
        phase = (t - start) / duration
        inside = ca.logic_and(phase > 0, phase < 1)
        shape = ca.if_else(inside, 0.5 * (1 - ca.cos(2 * ca.pi * phase)), 0)
        return speed * shape * d


@dataclass(frozen=True)
class Environment:
    sky: Sky = field(default_factory=OutdoorSky)
    magnetic: MagneticField = field(default_factory=MagneticField)
    ground: Ground = field(default_factory=Ground)
    gusts: Gusts | None = None

    def param_names(self) -> list[str]:
        """The model parameters this environment adds to the vehicle's (the gust's numbers)."""
        return list(getattr(self.gusts, "PARAMS", ()))

    def param_values(self) -> list[float]:
        return self.gusts.param_values() if self.param_names() else []

    def wind(self, t, position, params):
        """Inertial wind velocity at (t, position): the preset's steady wind plus gusts."""
        steady = ca.vertcat(params["wind_x"], params["wind_y"], params["wind_z"])
        if self.gusts is None:
            return steady
        return steady + self.gusts.velocity(t, position, steady, params)
