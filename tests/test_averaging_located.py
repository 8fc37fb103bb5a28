"""Wingbeat means split at the rotational force's jumps (vifs_sym.averaging.located_*).

Independent checks: the piecewise Gauss rule on a periodic function with jumps whose integral is
known in closed form; the flow reversals are zeros of the model's chordwise air velocity; the
located means against the converged rectangle rule (2048 phases) at fast body motion, where the
rectangle rule with the same number of evaluations is far off; the symmetric hover (mirror-image
reversals, no lateral wrench, lift = weight of the trim).
"""

from __future__ import annotations

import numpy as np
import pytest

import vifs_sym as vs
from vifs_sym.averaging import (
    flow_reversals,
    gauss_legendre_pieces,
    located_phase_rule,
    located_wingbeat_means,
    phase_samples,
    proportional_counts,
)
from vifs_sym.body import BODY
from vifs_sym.kinematics import kinematics_layout

WRENCH = ["force_x", "force_y", "force_z", "torque_x", "torque_y", "torque_z"]


def test_pieces_integrate_a_periodic_function_with_jumps():
    """f = (1 + cos 2 pi t) s(t), s = +1 on [a, b) and -1 elsewhere: the integral over a period
    is 2 [(b - a) + (sin 2 pi b - sin 2 pi a) / 2 pi] - 1. Split at the jumps, Gauss-Legendre
    is exact to round-off with 40 points; the rectangle rule with 40 is off by ~1e-3."""
    a, b = 0.137, 0.61
    exact = 2 * ((b - a) + (np.sin(2 * np.pi * b) - np.sin(2 * np.pi * a)) / (2 * np.pi)) - 1

    def f(t):
        return (1 + np.cos(2 * np.pi * t)) * np.where((t >= a) & (t < b), 1.0, -1.0)

    breaks = [0.0, a, b, 1.0]
    counts = proportional_counts(breaks, 40)
    assert counts.sum() == pytest.approx(40, abs=2) and counts.min() >= 1
    t, w = gauss_legendre_pieces(breaks, counts)
    assert w.sum() == pytest.approx(1.0, abs=1e-14)
    assert abs(f(t) @ w - exact) < 1e-13
    uniform = f(np.arange(40) / 40).mean()
    assert abs(uniform - exact) > 1e-4
    with pytest.raises(ValueError, match="at least one point per piece"):
        gauss_legendre_pieces(breaks, [2, 0, 2])


def _moving_points(trim):
    """Three states and kinematics from the maneuver envelope: fast rates, body velocity,
    rotation timing and amplitude away from the hover's (differential too)."""
    lay = kinematics_layout()
    pts = []
    for v, w, dt, da in (((0.6, -0.4, 0.3), (8.0, -5.0, 15.0), (0.25, -0.1), (0.1, -0.05)),
                         ((-0.8, 0.5, -0.2), (-12.0, 4.0, -18.0), (-0.3, 0.2), (-0.15, 0.1)),
                         ((0.2, 0.9, 0.5), (3.0, 16.0, 6.0), (0.05, 0.3), (0.0, 0.2))):
        x = np.array(trim.x, float)
        x[BODY.indices(["vx", "vy", "vz", "wx", "wy", "wz"])] = [*v, *w]
        u = np.array(trim.u, float)
        for side, d_t, d_a in zip(("left", "right"), dt, da, strict=True):
            u[lay.index(f"rotation_phase_{side}")] += d_t
            u[lay.index(f"amplitude_{side}")] += d_a
        pts.append((x, u))
    return pts


def test_flow_reversals_are_zeros_of_the_chord_velocity(blowfly, trim):
    m = vs.FlightModel(blowfly, drive="prescribed")
    f = blowfly.kinematics.frequency
    pts = _moving_points(trim)
    X, U = np.array([x for x, _ in pts]).T, np.array([u for _, u in pts]).T
    found = flow_reversals(m, X, U, m.p0)
    for (x, u), rev in zip(pts, found, strict=True):
        assert np.all((rev >= 0) & (rev < 1))
        for tau in rev:
            uc = m.chord_velocity(x, u, m.p0, tau / f).full().ravel()
            assert np.min(np.abs(uc)) < 1e-8  # m/s; the wing speed is ~5 m/s
        # as many as the sign changes of u_c on a 4096-phase grid, both wings together
        t = np.arange(4096) / 4096
        uc = m.chord_velocity.map(t.size)(np.repeat(x[:, None], t.size, 1),
                                          np.repeat(u[:, None], t.size, 1),
                                          np.repeat(m.p0[:, None], t.size, 1), t[None, :] / f)
        uc = uc.full()
        assert rev.size == int(np.sum(np.sign(uc) != np.sign(np.roll(uc, -1, axis=1))))
    assert sum(r.size for r in found) >= 2
    with pytest.raises(ValueError, match="prescribed"):
        flow_reversals(vs.FlightModel(blowfly, drive="actuator"), X, U, m.p0)


def test_located_means_against_the_converged_rectangle_rule(blowfly, trim):
    """At fast body motion the means with ~32 evaluations, split at the flow reversals, agree
    with the 2048-phase rectangle rule to within 1e-3 of the weight (measured over the envelope:
    4e-4); the rectangle rule with 32 phases is off by ~1e-2 here."""
    m = vs.FlightModel(blowfly, drive="prescribed")
    scale = np.r_[[blowfly.weight] * 3, [blowfly.weight * blowfly.wing.length] * 3]
    idx = m.output.indices(WRENCH)
    pts = _moving_points(trim)
    X, U = np.array([x for x, _ in pts]).T, np.array([u for _, u in pts]).T
    Y, _ = located_wingbeat_means(m, X, U, m.p0, n=32)
    err_located, err_uniform = 0.0, 0.0
    for i, (x, u) in enumerate(pts):
        ref = phase_samples(m, x, u, m.p0, 2048)[1].mean(axis=0)[idx] / scale
        coarse = phase_samples(m, x, u, m.p0, 32)[1].mean(axis=0)[idx] / scale
        err_located = max(err_located, np.abs(Y[idx, i] / scale - ref).max())
        err_uniform = max(err_uniform, np.abs(coarse - ref).max())
    assert err_located < 1e-3
    assert err_uniform > 5 * err_located


def test_symmetric_hover(blowfly, trim):
    """Symmetric kinematics, body at rest: the reversals of the two wings coincide, the lateral
    wrench vanishes, the lift is the weight (the trim's 48-phase balance: within 1e-4), and
    xdot_mean's vertical acceleration is that lift over the mass less g."""
    m = vs.FlightModel(blowfly, drive="prescribed")
    rev = flow_reversals(m, trim.x, trim.u, m.p0)[0]
    assert rev.size % 2 == 0
    np.testing.assert_allclose(rev[0::2], rev[1::2], atol=1e-9)  # left and right in pairs
    t, w = located_phase_rule(rev, 32)
    assert np.all(np.diff(t) > 0) and w.sum() == pytest.approx(1.0, abs=1e-14)
    Y, XDOT = located_wingbeat_means(m, trim.x, trim.u, m.p0, n=32)
    wrench = dict(zip(WRENCH, Y[m.output.indices(WRENCH), 0], strict=True))
    W = blowfly.weight
    for k in ("force_y", "torque_x", "torque_z"):
        assert abs(wrench[k]) < 1e-12 * W
    assert wrench["force_z"] / W == pytest.approx(1.0, abs=1e-4)
    g = blowfly.environment.gravity
    assert XDOT[BODY.index("vz"), 0] == pytest.approx(wrench["force_z"] / blowfly.body.mass - g,
                                                      abs=1e-9 * g)
