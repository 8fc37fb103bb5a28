"""The direct-collocation transcription against closed-form optimal-control solutions."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from ocp.collocation import Collocation, OCPError

x, u, t = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("t")
DOUBLE_INTEGRATOR = ca.Function("f", [x, u, t], [ca.vertcat(x[1], u)])
ENERGY = ca.Function("L", [x, u, t], [u**2])
X0, XT, TT = ca.SX.sym("x0", 2), ca.SX.sym("xT", 2), ca.SX.sym("T")


def rest_to_rest(n, scheme="radau", degree=3):
    oc = Collocation(DOUBLE_INTEGRATOR, n, degree, scheme, horizon=1.0)
    oc.set_lagrange(ENERGY)
    oc.set_bounds(x0=([0, 0], [0, 0]), xT=([1, 0], [1, 0]))
    return oc


@pytest.mark.parametrize("scheme", ["radau", "legendre"])
def test_minimum_energy_rest_to_rest(scheme):
    """Move a unit mass by 1 in 1 s from rest to rest with minimum int u^2 (continuous optimum
    u = 6 - 12 t, cost 12). With u constant on N intervals (midpoints m_k), stationarity makes u_k
    affine in m_k; v(1) = 0 and x(1) = sum h u_k (1 - m_k) = 1 then give exactly
    u_k = N^2/(N^2 - 1) (6 - 12 m_k) and cost 12 N^2 / (N^2 - 1). The collocation (exact for this
    polynomial dynamics) must reproduce that to round-off, for both schemes."""
    for n in (10, 20):
        r = rest_to_rest(n, scheme).solve()
        mid = (r.t[:-1] + r.t[1:]) / 2
        k = n**2 / (n**2 - 1)
        assert r.success and r.residuals["max_violation"] < 1e-9
        assert np.allclose(r.u.ravel(), k * (6 - 12 * mid), atol=1e-7)
        assert r.cost == pytest.approx(12 * k, rel=1e-9)


def test_minimum_time_is_bang_bang():
    """|u| <= 1, from rest at 0 to rest at 1 in minimum time: T = 2 (accelerate, then brake)."""
    oc = Collocation(DOUBLE_INTEGRATOR, 40, 3, "radau", horizon_bounds=(0.1, 10.0))
    oc.set_mayer(ca.Function("M", [X0, XT, TT], [TT]))
    oc.set_bounds(u=(-1, 1), x0=([0, 0], [0, 0]), xT=([1, 0], [1, 0]))
    r = oc.solve(oc.initial_guess(T=3.0))
    assert r.T == pytest.approx(2.0, rel=1e-6)
    assert np.all(r.u[: 19] > 0.99) and np.all(r.u[21:] < -0.99)


def test_periodic_forced_oscillator_and_means():
    """A damped oscillator x'' + 0.2 x' + x = u, periodic over 2 pi, with the mean of x held at
    0.5 and minimum int u^2: the optimum is the constant u = 0.5 (x = 0.5 at rest), cost pi/2."""
    f = ca.Function("f", [x, u, t], [ca.vertcat(x[1], u - 0.2 * x[1] - x[0])])
    oc = Collocation(f, 24, 3, "legendre", horizon=2 * np.pi)
    oc.set_lagrange(ENERGY)
    oc.set_periodic([0, 1])
    oc.set_mean(ca.Function("m", [x, u, t], [x[0]]), 0.5, 0.5)
    r = oc.solve(oc.initial_guess(x=[0.3, 0.0], u=0.1))
    assert np.allclose(r.u, 0.5, atol=1e-7)
    assert r.cost == pytest.approx(0.25 * 2 * np.pi, rel=1e-8)
    assert r.means[0] == pytest.approx(0.5, abs=1e-10)
    assert r.residuals["violations"]["periodicity"] < 1e-10
    # the collocation polynomial interpolates the states between the boundaries
    assert np.allclose(oc.state_at(r, [1.0, 2.5])[:, 0], 0.5, atol=1e-7)


def test_warm_start_from_the_solution_takes_few_iterations():
    oc = rest_to_rest(20)
    cold = oc.solve()
    warm = oc.solve(warm=cold)
    assert warm.stats["warm_start"] and warm.stats["iterations"] <= 2
    assert warm.cost == pytest.approx(cold.cost, rel=1e-10)


def test_infeasible_problem_names_the_constraint():
    """|u| <= 1 cannot move the mass by 1 in 1 s from rest to rest (that needs T >= 2)."""
    oc = rest_to_rest(20)
    oc.set_bounds(u=(-1, 1))
    with pytest.raises(OCPError, match="no solution") as e:
        oc.solve()
    assert e.value.result is not None
    assert any(g in str(e.value) for g in ("dynamics", "continuity", "variable bounds"))


def test_bad_setup_is_refused():
    with pytest.raises(ValueError, match="horizon"):
        Collocation(DOUBLE_INTEGRATOR, 10)
    with pytest.raises(ValueError, match="scheme"):
        Collocation(DOUBLE_INTEGRATOR, 10, scheme="trapezoid", horizon=1.0)


def test_path_constraint_at_some_points_with_bounds_per_interval():
    """x' = u from x(0) = 0 to x(1) = 1 at least int u^2, with x <= 0.1 only at the end of the
    first of four intervals (points=[d], bounds per interval): the closed-form optimum is
    u = 0.4 up to t = 1/4, then u = 0.9 / 0.75 = 1.2, the constraint active exactly there and
    nowhere else."""
    x, u, t = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("t")
    oc = Collocation(ca.Function("f", [x, u, t], [u]), 4, degree=2, horizon=1.0)
    oc.set_lagrange(ca.Function("L", [x, u, t], [u**2]))
    hi = np.array([[0.1], [np.inf], [np.inf], [np.inf]])
    oc.add_path("x cap", ca.Function("g", [x, u, t], [x]), -np.inf, hi, points=[2])
    oc.set_bounds(x0=(0.0, 0.0), xT=(1.0, 1.0))
    r = oc.solve()
    np.testing.assert_allclose(r.u.ravel(), [0.4, 1.2, 1.2, 1.2], atol=1e-6)
    assert r.x[1, 0] == pytest.approx(0.1, abs=1e-7)
    with pytest.raises(ValueError, match="points"):
        oc.add_path("bad", ca.Function("g", [x, u, t], [x]), 0, 1, points=[3])


def _drift_problem():
    """x' = u + p + q(t) on [0, 1] from x(0) = a to x(1) = b at least int u^2, with p a global
    parameter and q a parameter per collocation point: u is constant (the cost is convex and
    only the integral of u is fixed), u = b - a - p - int q, cost u^2; |u| <= 5 keeps an
    inequality in the problem, so that the barrier method has work to do."""
    x, u, t, p = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("t"), ca.SX.sym("p", 2)
    oc = Collocation(ca.Function("f", [x, u, t, p], [u + p[0] + p[1]]), 10, 3, horizon=1.0,
                     n_params=1, n_point_params=1)
    oc.set_lagrange(ca.Function("L", [x, u, t], [u**2]))
    oc.set_bounds(u=(-5, 5))
    return oc


def test_resolve_with_new_parameters_and_bounds_reuses_the_solver():
    """One NLP and one warm-start solver for every re-solve: new global and point parameters
    and new initial and final states (bounds) change the optimum to the closed form each time,
    and a re-solve builds nothing and takes few IPOPT iterations. q(t) = c t is sampled at the
    collocation points; Radau quadrature of degree 3 integrates it exactly (int q = c / 2)."""
    oc = _drift_problem()
    cases = [(0.2, 0.0, 0.0, 1.0), (-0.5, 0.0, 0.0, 1.0), (0.7, 0.4, 0.0, 1.0),
             (0.1, -1.0, 0.3, 1.5)]
    r = None
    for i, (p, c, a, b) in enumerate(cases):
        oc.set_parameters(p=p, point=c * oc.point_times()[..., None])
        oc.set_bounds(x0=(a, a), xT=(b, b))
        builds = oc.solver_builds
        r = oc.solve() if r is None else oc.solve(warm=r)
        u_opt = b - a - p - c / 2
        np.testing.assert_allclose(r.u.ravel(), u_opt, atol=1e-7)
        assert r.cost == pytest.approx(u_opt**2, rel=1e-8, abs=1e-12)
        assert r.x[-1, 0] == pytest.approx(b, abs=1e-9)
        if i >= 2:  # the cold solver, then the warm-start one (its own IPOPT options)
            assert oc.solver_builds == builds and not r.stats["solver_built"]
            assert r.stats["warm_start"] and r.stats["iterations"] <= 3
    assert oc.transcriptions == 1 and oc.solver_builds == 2


def test_ipopt_options_and_path_bounds_apply_at_every_solve():
    """IPOPT options given after the first solve are honoured (a solver per option set, kept:
    going back to earlier options builds nothing), and new path bounds move the optimum of
    test_path_constraint_at_some_points_with_bounds_per_interval to its closed form without a
    new NLP: a cap c on x(1/4) gives u = 4 c, then (1 - c) / 0.75."""
    x, u, t = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("t")
    oc = Collocation(ca.Function("f", [x, u, t], [u]), 4, degree=2, horizon=1.0)
    oc.set_lagrange(ca.Function("L", [x, u, t], [u**2]))
    oc.add_path("x cap", ca.Function("g", [x, u, t], [x]), -np.inf,
                [[0.1], [np.inf], [np.inf], [np.inf]], points=[2])
    oc.set_bounds(x0=(0.0, 0.0), xT=(1.0, 1.0))
    r = oc.solve()
    short = oc.solve(ipopt_options={"max_iter": 1}, raise_on_failure=False)
    assert short.stats["return_status"] == "Maximum_Iterations_Exceeded"
    assert oc.solver_builds == 2
    for cap in (0.2, 0.05):
        oc.set_path_bounds("x cap", -np.inf, [[cap], [np.inf], [np.inf], [np.inf]])
        r = oc.solve(warm=r)
        np.testing.assert_allclose(r.u.ravel(), [4 * cap] + [(1 - cap) / 0.75] * 3, atol=1e-6)
    again = oc.solve()  # the first option set: its solver is kept
    np.testing.assert_allclose(again.u.ravel(), r.u.ravel(), atol=1e-6)
    assert oc.solver_builds == 3 and oc.transcriptions == 1
    with pytest.raises(KeyError, match="x cap"):
        oc.set_path_bounds("no such constraint", 0, 1)


def test_parameter_inputs_are_checked():
    x, u, t, p = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("t"), ca.SX.sym("p", 3)
    with pytest.raises(ValueError, match="parameter input has 3 entries"):
        Collocation(ca.Function("f", [x, u, t, p], [u]), 4, horizon=1.0, n_params=1)
