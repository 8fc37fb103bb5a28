"""The fitted averaged model (vifs_sym.fitted) against the phase quadrature it is fitted to,
and compiled Functions with their derivatives (vifs_sym.cache.compile_function(derivatives=True))
against CasADi's own."""

import casadi as ca
import numpy as np
import pytest

import vifs_sym as vs
from vifs_sym.averaging import AveragedModel
from vifs_sym.body import BODY
from vifs_sym.cache import compile_function
from vifs_sym.controls import ControlMap
from vifs_sym.fitted import FitBox, FittedAveragedModel, FittedWrench, _features


@pytest.fixture(scope="module")
def blowfly():
    from ocp.trim import hover_trim

    ins = vs.Insect.preset("blowfly_mfi")
    return ins, hover_trim(ins)


def test_features_are_one_wings_monomials():
    # all monomials of degree <= 3 in one wing's 10 variables
    assert len(_features(3)) == 286


def test_symmetric_flight_has_no_lateral_wrench(blowfly, tmp_path, monkeypatch):
    """The full model is its own mirror image; the fit is made so: equal controls of the two
    wings and motion in the plane of symmetry give exactly no side force, roll or yaw
    torque (a polynomial fitted without the mirror gave ~1e-4 of the weight, which a climb
    turned into roll)."""
    monkeypatch.setenv("VIFS_CACHE_DIR", str(tmp_path))
    ins, trim = blowfly
    cmap = ControlMap(trim.u)
    box = FitBox.around(0.1, 5.0, np.radians([5.0, 3.0, 5.0, 5.0] * 2))
    fw = FittedWrench(ins, cmap, box, degree=2, n_fit=64, seed=1)
    zl = cmap.z_base[:4] + np.radians([3.0, -2.0, 4.0, 1.0])
    W = fw.function([0.05, 0.0, -0.03], [0.0, 2.0, 0.0], np.r_[zl, zl]).full().ravel()
    # zero to round-off (the two wings' terms cancel), against ~1e-4 of the weight unforced
    assert np.max(np.abs(W[[1, 3, 5]])) < 1e-15 * ins.weight
    assert abs(W[2]) > 0.5 * ins.weight  # and it does carry the weight
    # exact at hover (a constraint of the fit): AveragedModel's mean wrench there with the
    # fit's 64-phase rule (at rest it is within 1e-5 of the weight of 1024 phases)
    hover = fw.function([0, 0, 0], [0, 0, 0], cmap.z_base).full().ravel()
    avg = AveragedModel(ins, 64, cmap)
    x = np.zeros(BODY.size)
    ref = avg.output.get(avg.evaluate(x, cmap.z_base)["y"], "wrench")
    assert np.max(np.abs(hover - ref)) < 1e-12 * ins.weight


def test_fitted_dynamics_match_the_quadrature_inside_a_small_box(blowfly, tmp_path,
                                                                 monkeypatch):
    """A quadratic fit over a small box: the averaged body dynamics it assembles (gravity,
    damping, the rigid-body terms) against the 1024-phase AveragedModel at points of the box
    it was not fitted at, within a few times the fit's own residual."""
    monkeypatch.setenv("VIFS_CACHE_DIR", str(tmp_path))
    ins, trim = blowfly
    cmap = ControlMap(trim.u)
    box = FitBox.around(0.1, 5.0, np.radians([5.0, 3.0, 5.0, 5.0] * 2))
    model = FittedAveragedModel(ins, cmap, box, degree=2, n_fit=128, seed=3)
    ref = AveragedModel(ins, 1024, cmap)
    rng = np.random.default_rng(11)
    q = model.wrench.sample(6, rng)
    tol = 5 * float(np.max(model.wrench.fit_rms))
    for v in q:
        x = np.array(trim.x, float)
        x[BODY.indices("velocity")], x[BODY.indices("angular_velocity")] = v[:3], v[3:6]
        x[BODY.indices(["roll", "pitch"])] += rng.uniform(-0.3, 0.3, 2)
        fast = model.dynamics(x, v[6:], model.p0, 0).full().ravel()
        slow = ref.dynamics(x, v[6:], ref.p0, 0).full().ravel()
        # the kinematic rows (position, attitude) do not depend on the wrench: exact
        assert np.allclose(fast[:6], slow[:6], rtol=0, atol=1e-12)
        g, L = ins.environment.gravity, ins.wing.length
        acc = np.abs(fast[6:9] - slow[6:9]) / g  # force error / weight
        assert acc.max() < tol, (acc, tol)
        ang = np.abs(fast[9:] - slow[9:]) * np.array(ins.body.inertia) / (ins.weight * L)
        assert ang.max() < tol, (ang, tol)


def test_the_fit_is_kept_and_reused(blowfly, tmp_path, monkeypatch):
    monkeypatch.setenv("VIFS_CACHE_DIR", str(tmp_path))
    ins, trim = blowfly
    cmap = ControlMap(trim.u)
    box = FitBox.around(0.05, 2.0, np.radians([2.0] * 8))
    a = FittedWrench(ins, cmap, box, degree=1, n_fit=32)
    kept = list(tmp_path.glob("fitted_wrench_*.npz"))
    assert len(kept) == 1
    b = FittedWrench(ins, cmap, box, degree=1, n_fit=32)
    assert np.array_equal(a.coef, b.coef)
    kept[0].write_bytes(b"not an npz")  # unreadable: fitted again, not an error
    c = FittedWrench(ins, cmap, box, degree=1, n_fit=32)
    assert np.allclose(a.coef, c.coef)


def test_compiled_derivatives_are_casadis(tmp_path, monkeypatch):
    monkeypatch.setenv("VIFS_CACHE_DIR", str(tmp_path))
    x, z = ca.SX.sym("x", 3), ca.SX.sym("z", 2)
    f = ca.Function("jac_check", [x, z], [ca.vertcat(ca.sin(x[0]) * z[1], x[1] * x[2] ** 2,
                                                     ca.exp(z[0]) + x[0] * z[1])])
    fc = compile_function(f, ("-O1",), derivatives=True)
    assert fc.class_name() == "External"  # compiled, not the interpreted fallback
    X, Z = ca.MX.sym("X", 3, 4), ca.MX.sym("Z", 2, 4)
    args = [np.random.default_rng(0).normal(size=(3, 4)), np.ones((2, 4))]
    J = [ca.Function("J", [X, Z], [ca.jacobian(fn.map(4)(X, Z), ca.veccat(X, Z))])(*args)
         for fn in (f, fc)]
    assert float(ca.mmax(ca.fabs(J[0] - J[1]))) < 1e-12
    # the Lagrangian's Hessian, as an NLP asks for it (forward over reverse, through the
    # library's adj1_ and jac_adj1_), against CasADi's own differentiation of the SX Function
    lam = np.random.default_rng(1).normal(size=(3, 4))
    H = [ca.Function("H", [X, Z], [ca.hessian(ca.sum1(ca.sum2(ca.DM(lam) * fn.map(4)(X, Z))),
                                              ca.veccat(X, Z))[0]])(*args) for fn in (f, fc)]
    assert float(ca.mmax(ca.fabs(H[0] - H[1]))) < 1e-12
    assert float(ca.mmax(ca.fabs(H[0]))) > 0.1
