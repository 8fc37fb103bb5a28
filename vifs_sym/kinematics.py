"""Prescribed wing motion: a ten-parameter family of periodic wing motions per wing.

Phase tau is measured in wingbeats (tau = f t). For one wing, with parameters
k = (amplitude, offset, stroke_shape, aoa_mid, rotation_shape, rotation_phase, rotation_offset,
deviation_amplitude, deviation_phase, deviation_offset):

    stroke(tau)    = offset - amplitude/2 * asin(K cos 2 pi tau) / asin(K)        K = stroke_shape
    rotation(tau)  = rotation_offset
                     + (pi/2 - aoa_mid) * tanh(C sin(2 pi tau + delta)) / tanh(C)
                                                                       C = rotation_shape
    deviation(tau) = deviation_offset
                     + deviation_amplitude * cos(2 pi N tau + deviation_phase)   N = 1 or 2

(Berman & Wang 2007, J. Fluid Mech. 582, Eq. 2.2-2.4, in our angle conventions.)

- stroke is positive forward (docs/design-notes.md); tau = 0 is the rear reversal, the
  downstroke (wing moving forward) fills 0 < tau < 1/2. K -> 0 gives a sinusoid, K -> 1 a
  triangle wave.
- rotation is the wing's pitch about its span: 0 when the wing stands perpendicular to the stroke
  plane (angle of attack 90 deg in hover), positive when the leading edge is tilted forward. In
  still-air hover the angle of attack is pi/2 - |rotation|, so aoa_mid is the angle of attack at
  mid-stroke. C -> 0 gives a sinusoid, large C a square wave (constant angle of attack with quick
  flips). delta > 0 advances the flip before stroke reversal, delta < 0 delays it.
- rotation_offset tilts the wing's mean pitch: with it > 0 the downstroke's angle of attack is
  aoa_mid - rotation_offset and the upstroke's aoa_mid + rotation_offset (in still air), the
  asymmetry forward flight needs.
- deviation is the third wing angle: the span's elevation out of the stroke plane, positive with
  the tip above it. N (the preset's kinematics.deviation_path) gives the path the tip draws over
  one wingbeat: N = 1 an oval (one up-down cycle per wingbeat), N = 2 a figure eight. The
  presets have none (deviation_amplitude = 0), and with none every result is that of the
  two-angle model to round-off (tests/test_deviation.py).

Rates come from exact symbolic differentiation in tau; d/dt = f d/dtau.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .layout import Layout

WING_PARAMS = (
    "amplitude", "offset", "stroke_shape", "aoa_mid", "rotation_shape", "rotation_phase",
    "rotation_offset", "deviation_amplitude", "deviation_phase", "deviation_offset",
)
# the attribute of the preset's Kinematics (params.Kinematics) that holds each parameter
PRESET_ATTRIBUTE = {n: {"amplitude": "stroke_amplitude", "offset": "stroke_offset"}.get(n, n)
                    for n in WING_PARAMS}
ANGLES = ("stroke", "rotation", "deviation")  # the order of q in every wing motion
DEVIATION_PATHS = {"oval": 1, "figure-eight": 2}

# Below these the shape ratios equal their limits (sine) to ~1e-9; a floor keeps 0 usable.
_SHAPE_FLOOR = 1e-4


def kinematics_layout() -> Layout:
    """Layout of the 20 kinematic parameters: left wing's ten, then the right wing's."""
    return Layout([(f"{w}", [f"{n}_{w}" for n in WING_PARAMS]) for w in ("left", "right")])


def _wing_motion_function(deviation_harmonic: int) -> ca.Function:
    tau = ca.SX.sym("tau")
    k = ca.SX.sym("k", len(WING_PARAMS))
    amplitude, offset, K, aoa_mid, C, delta, psi0, dev_amp, dev_phase, dev0 = (
        k[i] for i in range(len(WING_PARAMS)))
    K = ca.fmax(K, _SHAPE_FLOOR)
    C = ca.fmax(C, _SHAPE_FLOOR)
    two_pi = 2 * ca.pi
    stroke = offset - amplitude / 2 * ca.asin(K * ca.cos(two_pi * tau)) / ca.asin(K)
    rotation = psi0 + (ca.pi / 2 - aoa_mid) * ca.tanh(C * ca.sin(two_pi * tau + delta)) / ca.tanh(C)
    deviation = dev0 + dev_amp * ca.cos(two_pi * deviation_harmonic * tau + dev_phase)
    q = ca.vertcat(stroke, rotation, deviation)
    dq = ca.jacobian(q, tau)
    ddq = ca.jacobian(dq, tau)
    return ca.Function(
        f"wing_motion_{deviation_harmonic}", [tau, k], [q, dq, ddq], ["tau", "k"],
        ["q", "dq_dtau", "d2q_dtau2"]
    )


WING_MOTIONS = {n: _wing_motion_function(n) for n in DEVIATION_PATHS.values()}
WING_MOTION = WING_MOTIONS[DEVIATION_PATHS["figure-eight"]]


def deviation_harmonic_of(ins) -> int:
    """N of the preset's deviation path (1 oval, 2 figure eight)."""
    return DEVIATION_PATHS[ins.kinematics.deviation_path]


@dataclass(frozen=True)
class FamilyMotion:
    """The wing motion of the family, (t, frequency, k) -> (q, q_dot, q_ddot) of one wing with
    q = (stroke, rotation, deviation) and k its ten parameters; N = deviation_harmonic.
    A module-level class holding only N (its Function is looked up by it), not a closure: a
    model holding it pickles, so a design holding a model can be memoised
    (vifs_sym.cache.memoized)."""

    deviation_harmonic: int = 2

    def __post_init__(self):
        if self.deviation_harmonic not in WING_MOTIONS:
            raise ValueError(f"deviation_harmonic = {self.deviation_harmonic!r}; expected one "
                             f"of {sorted(WING_MOTIONS)}")

    def __call__(self, t, frequency, k):
        q, dq, ddq = WING_MOTIONS[self.deviation_harmonic](frequency * t, k)
        return q, frequency * dq, frequency**2 * ddq


def family_motion(deviation_harmonic: int = 2) -> FamilyMotion:
    """The family's wing motion with deviation harmonic N (FamilyMotion)."""
    return FamilyMotion(deviation_harmonic)


wing_motion = family_motion()


def nominal_parameters(ins) -> list[float]:
    """The preset's nominal kinematics as the 20-vector of kinematics_layout()."""
    one = [getattr(ins.kinematics, PRESET_ATTRIBUTE[n]) for n in WING_PARAMS]
    return one + one


# ---------------------------------------------------------------------------------------------
# Measured kinematics: a Fourier series per wing and angle


class FourierKinematics:
    """Wing kinematics as a Fourier series per wing and angle, the form in which measured
    insect kinematics are published:

        angle(tau) = a0 + sum_{n=1..N} a_n cos(2 pi n tau) + b_n sin(2 pi n tau),   tau = f t

    for the stroke, the rotation and (deviation=True) the deviation of each wing (rad inside;
    the conventions of the family above: tau = 0 the rear reversal, stroke positive forward,
    rotation 0 with the wing perpendicular to the stroke plane, deviation positive with the tip
    above it). The parameter vector is, per wing (left, then right) and per angle, a0, a1..aN,
    b1..bN; rates come from exact symbolic differentiation in tau, as the family's do."""

    def __init__(self, n_harmonics: int, deviation: bool = False):
        if int(n_harmonics) != n_harmonics or not 1 <= n_harmonics <= 200:
            raise ValueError(f"n_harmonics = {n_harmonics}; expected an integer from 1 to 200")
        self.n = int(n_harmonics)
        self.deviation = bool(deviation)
        self.angles = ANGLES if self.deviation else ANGLES[:2]
        tau = ca.SX.sym("tau")
        c = ca.SX.sym("c", self.per_wing)
        q = []
        for j in range(len(self.angles)):
            a0, a, b = self._split(c[j * self.per_angle:(j + 1) * self.per_angle])
            k = ca.DM(range(1, self.n + 1))
            q.append(a0 + ca.dot(a, ca.cos(2 * ca.pi * k * tau))
                     + ca.dot(b, ca.sin(2 * ca.pi * k * tau)))
        q = ca.vertcat(*q, *[0] * (len(ANGLES) - len(self.angles)))
        dq = ca.jacobian(q, tau)
        self.function = ca.Function(f"fourier_wing_motion_{self.n}", [tau, c],
                                    [q, dq, ca.jacobian(dq, tau)], ["tau", "c"],
                                    ["q", "dq_dtau", "d2q_dtau2"])

    @property
    def per_angle(self) -> int:
        return 1 + 2 * self.n

    @property
    def per_wing(self) -> int:
        return len(self.angles) * self.per_angle

    def _split(self, c):
        return c[0], c[1:self.n + 1], c[self.n + 1:]

    def names(self, wing: str) -> list[str]:
        return [f"{angle}_{part}{i}_{wing}" for angle in self.angles
                for part, i in [("a", 0), *[("a", n) for n in range(1, self.n + 1)],
                                *[("b", n) for n in range(1, self.n + 1)]]]

    def layout(self) -> Layout:
        """The parameters: the left wing's stroke, rotation (and deviation) coefficients, then
        the right wing's (blocks "left" and "right", as kinematics_layout)."""
        return Layout([(w, self.names(w)) for w in ("left", "right")])

    def motion(self, t, frequency, c):
        """(q, q_dot, q_ddot) of one wing at time t from its coefficients c; q = (stroke,
        rotation, deviation), the deviation 0 for a series without it."""
        q, dq, ddq = self.function(frequency * t, c)
        return q, frequency * dq, frequency**2 * ddq

    def of_family(self, k, deviation_harmonic: int = 2) -> np.ndarray:
        """The coefficients of one wing's family motion (its ten parameters k) truncated at N
        harmonics: the discrete Fourier transform of 8 N samples per wingbeat. The family's
        waveforms are analytic in tau, so the coefficients fall off geometrically and the
        series converges to the motion (quickly for gentle shapes, slower for a nearly square
        rotation)."""
        m = 8 * self.n
        tau = np.arange(m) / m
        k = np.asarray(k, float)
        if not self.deviation and (k[WING_PARAMS.index("deviation_amplitude")] != 0
                                   or k[WING_PARAMS.index("deviation_offset")] != 0):
            raise ValueError("the family motion has a deviation; expected a FourierKinematics "
                             "with deviation=True")
        q = np.array(WING_MOTIONS[deviation_harmonic].map(m)(tau[None, :],
                                                              np.tile(k[:, None], (1, m)))[0])
        out = []
        for j in range(len(self.angles)):
            F = np.fft.rfft(q[j]) / m
            out += [F[0].real, *(2 * F[1:self.n + 1].real), *(-2 * F[1:self.n + 1].imag)]
        return np.array(out)

    def nominal(self, ins) -> np.ndarray:
        """Both wings' coefficients of the preset's nominal family kinematics."""
        k = nominal_parameters(ins)[:len(WING_PARAMS)]
        one = self.of_family(k, deviation_harmonic_of(ins))
        return np.concatenate([one, one])
