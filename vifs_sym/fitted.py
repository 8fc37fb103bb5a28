"""A fast averaged model: the wingbeat-mean aerodynamic wrench as a fitted polynomial.

Why (docs/design-notes.md, "The fitted averaged model"): the maneuver NLP spends its time in the
derivatives of the phase quadrature (16 phases of the full model at each collocation point), and
the quadrature is also what makes it hard to solve: the rotational force turns over where a
wing's chordwise air velocity changes sign, smoothed over 1 cm/s only, so wherever that sign
change passes a quadrature node the averaged model's derivatives jump. Yet the wingbeat mean
itself is a smooth function of the body's air velocity v, its rates w and the control
parameters z, and of each wing's own controls only (there is no wake interaction in the
quasi-steady model), and the vehicle is its own mirror image: the right wing's mean wrench is
the left wing's at the mirrored motion, mirrored (M flips the y component of a vector, the x and
z components of an axial vector: w, the torque), so the mean wrench is

    W(v, w, z) = g(v, w, z_left) + M g(M v, M w, z_right).

`FittedWrench` fits g as a polynomial of total degree `degree` in its 10 scaled variables (each
in [-1, 1] over the box) by least squares on the rectangle-rule means (n_fit phases) at random
points of the box: symmetric flight then has exactly no lateral wrench, as the full model has
none (checked at construction: a preset that is not its own mirror image is refused). Its error
against converged means is measured by benchmarks/averaged_model.py (--fitted): over the
maneuvers' box, degree 4, 7.3e-3 of the weight RMS (4.5e-2 at most) where the 16-phase rule is
1.4e-2 (1.5e-1), and a polynomial has smooth derivatives. Outside the box it is not to be
trusted: the maneuver NLP bounds the velocities and controls to the box (the rates already
are).

`FittedAveragedModel` is the averaged body dynamics with that wrench: the wingbeat mean of the
full model's body derivative at a frozen body state is the body derivative under the mean wrench
(it is affine in the wrench), gravity and the body's damping added as the full model does.

Fitting costs seconds (n_points x n_fit model evaluations), so the coefficients are kept in the
per-user cache (vifs_sym.cache.cache_dir) under a digest of everything they depend on.
"""

from __future__ import annotations

import hashlib
import itertools
import os
import tempfile
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .body import BODY, rigid_body_derivative
from .controls import CONTROLS, control_bounds, control_layout, stroke_extents
from .frames import euler_to_rotation
from .model import FlightModel

# bump when the fit's definition changes: old coefficients in the cache are then not used
_FORMAT = "fitted-wrench-3"
WRENCH = ("force_x", "force_y", "force_z", "torque_x", "torque_y", "torque_z")


@dataclass(frozen=True)
class FitBox:
    """Where the fit holds: |v_i| <= speed (m/s), |w_i| <= rate (rad/s), and each control
    parameter between base - below and base + above (rad, CONTROLS order), inside their
    mechanical ranges and the stroke reach."""

    speed: float
    rate: float
    below: tuple[float, ...]
    above: tuple[float, ...]

    @classmethod
    def around(cls, speed: float, rate: float, half_widths) -> FitBox:
        w = tuple(float(v) for v in half_widths)
        return cls(float(speed), float(rate), w, w)

    @classmethod
    def for_maneuvers(cls, insect, max_rate: float) -> FitBox:
        """The maneuvers' envelope: half a wing length per wingbeat of speed (0.8 m/s for the
        blowfly, advance ratio ~0.15), the maneuvers' rate bound, and per wing amplitude from
        50 deg less to 85 deg more (the stroke reach of +-90 deg caps it there), offset +-15
        deg, mid-stroke angle of attack from 40 deg less to 50 deg more, rotation timing
        +-20 deg (what the minimum-time climb and hop use on the quadrature model: amplitude
        -44..+67 deg, angle of attack -17..+50 deg, timing at its 20 deg bound)."""
        below = tuple(np.radians([50.0, 15.0, 40.0, 20.0] * 2))
        above = tuple(np.radians([85.0, 15.0, 50.0, 20.0] * 2))
        return cls(0.5 * insect.wing.length * insect.kinematics.frequency, float(max_rate),
                   below, above)


# the mirror image y -> -y of (v, w) and of the wrench (force, torque)
MIRROR_MOTION = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])
MIRROR_WRENCH = MIRROR_MOTION


def _features(degree: int) -> list[tuple[int, ...]]:
    """Monomials (sorted variable indices) of total degree <= degree in one wing's 10 scaled
    variables (v 0-2, w 3-5, the wing's 4 controls 6-9)."""
    return [c for d in range(degree + 1)
            for c in itertools.combinations_with_replacement(range(10), d)]


def _monomials(s, features):
    """The monomials of s (numbers, (n, 10), or an SX 10-vector), each one product from its
    prefix: one multiplication per feature."""
    sx = isinstance(s, ca.SX)
    done = {(): ca.SX(1.0) if sx else np.ones(s.shape[0])}
    for c in features:
        if c not in done:
            done[c] = done[c[:-1]] * (s[c[-1]] if sx else s[:, c[-1]])
    return ca.vertcat(*[done[c] for c in features]) if sx else np.column_stack(
        [done[c] for c in features])


class FittedWrench:
    """The wingbeat-mean aerodynamic wrench (body frame, N and N m) as a polynomial in
    (v, w, z), fitted to the rectangle-rule means over the box (module docstring).

    insect, controls (a vifs_sym.controls.ControlMap: z's base and the shapes held), box
    (FitBox), degree (total), n_fit (phases of the fitting data's rectangle rule), n_points
    (fitting points; default 4 times the features), seed (of the sample)."""

    def __init__(self, insect, controls, box: FitBox, degree: int = 4, n_fit: int = 256,
                 n_points: int | None = None, seed: int = 0, cache: bool = True):
        if degree < 1:
            raise ValueError(f"degree = {degree}; expected >= 1")
        self.insect, self.controls, self.box, self.degree = insect, controls, box, degree
        self.full = FlightModel(insect, drive="prescribed")
        p = self.full.p0
        if np.any(p[self.full.param.indices(["wind_x", "wind_y", "wind_z"])] != 0):
            raise ValueError(f"{insect.name}: the fitted averaged model is made for still air; "
                             "this preset has a steady wind (environment.wind_*)")
        self.features = _features(degree)
        self.n_fit, self.seed = n_fit, seed
        self.n_points = 4 * len(self.features) if n_points is None else int(n_points)
        below, above = np.asarray(box.below), np.asarray(box.above)
        self.center = np.r_[np.zeros(6), controls.z_base + (above - below) / 2]
        self.half = np.r_[[box.speed] * 3, [box.rate] * 3, (above + below) / 2]
        self.weight_scale = np.r_[[insect.weight] * 3, [insect.weight * insect.wing.length] * 3]
        self._check_mirror()
        key = hashlib.sha256(b"".join([
            _FORMAT.encode(), np.asarray(p, float).tobytes(),
            np.asarray(controls.u_base, float).tobytes(), self.half.tobytes(),
            repr((degree, n_fit, self.n_points, seed, self.full.param.names)).encode(),
        ])).hexdigest()[:20]
        self.coef = self._load(key) if cache else None
        if self.coef is None:
            self.coef, self.fit_rms = self._fit()
            if cache:
                self._store(key)
        v, w, z = ca.SX.sym("v", 3), ca.SX.sym("w", 3), ca.SX.sym("z", len(CONTROLS))
        left, right = self._wing_variables(ca.vertcat(v, w, z))
        C = ca.DM(self.coef.T)  # (6, features)
        W = (ca.mtimes(C, _monomials(left, self.features))
             + ca.DM(MIRROR_WRENCH) * ca.mtimes(C, _monomials(right, self.features)))
        self.function = ca.Function("fitted_wrench", [v, w, z], [W * ca.DM(self.weight_scale)],
                                    ["v", "w", "z"], ["wrench"])

    def _wing_variables(self, q):
        """Each wing's 10 scaled variables of points q ((n, 14) numbers or an SX 14-vector):
        the left wing's (v, w, z_left), the right wing's at the mirrored motion (M v, M w,
        z_right)."""
        if isinstance(q, ca.SX):
            scaled = (q - ca.DM(self.center)) / ca.DM(self.half)
            motion = scaled[:6]
            return (ca.vertcat(motion, scaled[6:10]),
                    ca.vertcat(motion * ca.DM(MIRROR_MOTION), scaled[10:14]))
        scaled = (q - self.center) / self.half
        motion = scaled[:, :6]
        return (np.c_[motion, scaled[:, 6:10]],
                np.c_[motion * MIRROR_MOTION, scaled[:, 10:14]])

    def _check_mirror(self):
        """The fit's form assumes the vehicle is its own mirror image: two points and their
        mirror images (motion mirrored, the wings' controls swapped) must give mirrored means."""
        q = self.sample(2, np.random.default_rng(0))
        qm = np.c_[q[:, :6] * MIRROR_MOTION, q[:, 10:14], q[:, 6:10]]
        a, b = self.quadrature_means(q, 16), self.quadrature_means(qm, 16)
        if np.max(np.abs(b - a * MIRROR_WRENCH)) > 1e-9 * max(1.0, np.max(np.abs(a))):
            raise ValueError(f"{self.insect.name}: the fitted averaged model needs a vehicle "
                             "that is its own mirror image (left and right wing alike, hinges "
                             "on the centre line); use the quadrature model "
                             "(ManeuverProblem(model='quadrature'))")

    # --- the fit --------------------------------------------------------------------------

    def sample(self, n: int, rng) -> np.ndarray:
        """(n, 14) points (v, w, z) of the box, inside the controls' ranges and the stroke
        reach."""
        lo, hi = control_bounds(self.insect)
        pts = []
        for _ in range(100):
            if len(pts) >= n:
                break
            s = rng.uniform(-1, 1, (2 * n, 14))
            q = self.center + s * self.half
            z = q[:, 6:]
            ok = (np.all(z >= lo, axis=1) & np.all(z <= hi, axis=1)
                  & np.all(stroke_extents(z) <= self.insect.limits.stroke_max, axis=1))
            pts.extend(q[ok])
        if len(pts) < n:
            raise ValueError(f"{self.insect.name}: the fit's box holds almost no controls inside "
                             "their mechanical ranges and the stroke reach (its base is outside "
                             "them?)")
        return np.array(pts[:n])

    def quadrature_means(self, q: np.ndarray, n_phase: int, batch: int = 256) -> np.ndarray:
        """(n, 6): the n_phase rectangle-rule means of the aerodynamic wrench at points q
        (n, 14), scaled by the weight (forces / m g, torques / m g L)."""
        f = self.insect.kinematics.frequency
        p = self.full.p0
        out = []
        fn = None
        for i in range(0, len(q), batch):
            b = q[i:i + batch]
            k = len(b) * n_phase
            if fn is None or fn.size2_in(0) != k:
                fn = self.full.function.map(k, "thread", max(1, os.cpu_count() or 1))
            X = np.zeros((BODY.size, len(b)))
            X[BODY.indices("velocity")] = b[:, :3].T
            X[BODY.indices("angular_velocity")] = b[:, 3:6].T
            U = self.controls.kinematics(b[:, 6:]).T
            T = np.tile(np.arange(n_phase) / (n_phase * f), len(b))
            res = fn.call({"x": np.repeat(X, n_phase, 1), "u": np.repeat(U, n_phase, 1),
                           "p": np.repeat(p[:, None], k, 1), "t": T[None, :]})
            wr = res["wrench"].full() / self.weight_scale[:, None]
            out.append(wr.reshape(6, len(b), n_phase).mean(axis=2).T)
        return np.vstack(out)

    def design_matrices(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(monomials of the left wing's variables, of the right wing's) at points q."""
        left, right = self._wing_variables(q)
        return _monomials(left, self.features), _monomials(right, self.features)

    def _fit(self):
        rng = np.random.default_rng(self.seed)
        q = self.sample(self.n_points, rng)
        y = self.quadrature_means(q, self.n_fit)
        ml, mr = self.design_matrices(q)
        coef = np.zeros((len(self.features), 6))
        rms = np.zeros(6)
        # exact at hover (the body at rest, the base controls; there the rectangle rule is
        # spectrally accurate): the wrench there is a constraint of the fit, not one more point,
        # so the hover trim stays an equilibrium of the fitted model
        hover = np.r_[np.zeros(6), self.controls.z_base][None, :]
        hl, hr = self.design_matrices(hover)
        y_hover = self.quadrature_means(hover, self.n_fit)[0]
        for k, sign in enumerate(MIRROR_WRENCH):  # component k = g_k(left) +- g_k(right)
            A, a = ml + sign * mr, (hl + sign * hr)[0]
            if not np.any(a):  # a lateral component at hover: zero by the mirror, exactly
                coef[:, k] = np.linalg.lstsq(A, y[:, k], rcond=None)[0]
            else:  # least squares with a . c = y_hover: eliminate along a
                P = np.eye(len(a)) - np.outer(a, a) / (a @ a)
                c0 = a * y_hover[k] / (a @ a)
                d = np.linalg.lstsq(A @ P, y[:, k] - A @ c0, rcond=None)[0]
                coef[:, k] = c0 + P @ d
            rms[k] = np.sqrt(np.mean((A @ coef[:, k] - y[:, k]) ** 2))
        return coef, rms

    def predict(self, q: np.ndarray) -> np.ndarray:
        """(n, 6) fitted means at points q (n, 14), scaled as quadrature_means."""
        ml, mr = self.design_matrices(np.atleast_2d(q))
        return ml @ self.coef + (mr @ self.coef) * MIRROR_WRENCH

    # --- the cache --------------------------------------------------------------------------

    def _path(self, key: str):
        from .cache import cache_dir

        try:
            return cache_dir() / f"fitted_wrench_{key}.npz"
        except OSError:
            return None

    def _load(self, key: str):
        path = self._path(key)
        if path is None or not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as data:
                coef, self.fit_rms = data["coef"], data["fit_rms"]
        except (OSError, ValueError, KeyError):
            return None  # unreadable: fit again (and overwrite it)
        if coef.shape != (len(self.features), 6) or not np.all(np.isfinite(coef)):
            return None
        return coef

    def _store(self, key: str):
        path = self._path(key)
        if path is None:
            return
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".fit-", suffix=".npz")
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez(fh, coef=self.coef, fit_rms=self.fit_rms)
            os.replace(tmp, path)
        except OSError:
            if os.path.exists(tmp):
                os.unlink(tmp)


class FittedAveragedModel:
    """The wingbeat-averaged body dynamics with the fitted mean wrench (FittedWrench), with
    the interface of vifs_sym.averaging.AveragedModel with a ControlMap: state (the 12 body
    states), input (the 8 control parameters), param, x0, u0, p0, dynamics(x, u, p, t) -> xdot.
    The wrench is the fit at the nominal parameters p0; from p the body's mass, inertia,
    damping and gravity are read."""

    def __init__(self, insect, controls, box: FitBox, **fit_options):
        self.wrench = FittedWrench(insect, controls, box, **fit_options)
        self.full = self.wrench.full
        self.insect, self.controls, self.box = insect, controls, box
        self.n_phase = None
        self.drive = f"fitted{self.wrench.degree}z"
        self.state, self.input, self.param = self.full.state, control_layout(), self.full.param
        self.p0, self.u0, self.x0 = self.full.p0, controls.z_base.copy(), np.zeros(BODY.size)
        x, u = ca.SX.sym("x", BODY.size), ca.SX.sym("u", len(CONTROLS))
        p, t = ca.SX.sym("p", self.param.size), ca.SX.sym("t")
        P = {n: p[i] for i, n in enumerate(self.param.names)}
        v, w = BODY.get(x, "velocity"), BODY.get(x, "angular_velocity")
        W = self.wrench.function(v, w, u)
        att = BODY.get(x, "attitude")
        R = euler_to_rotation(att[0], att[1], att[2])
        xdot = rigid_body_derivative(x, R, W[:3], W[3:], P, v)  # still air
        self.dynamics = ca.Function(f"fitted_dynamics_{self.wrench.degree}", [x, u, p, t],
                                    [xdot], ["x", "u", "p", "t"], ["xdot"])

    @property
    def nx(self) -> int:
        return self.state.size

    @property
    def nu(self) -> int:
        return self.input.size
