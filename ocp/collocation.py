"""Direct collocation: one transcription of an optimal-control problem for a CasADi dynamics.

    minimise    mayer(x(0), x(T), T) + int_0^T lagrange(x, u, t) dt
    subject to  x' = f(x, u, t)                       (collocation at Radau or Legendre points)
                g_lo <= path(x, u, t) <= g_hi        (at every collocation point, or at some)
                m_lo <= (1/T) int_0^T mean(x, u, t) dt <= m_hi      (wingbeat means, e.g.)
                b_lo <= boundary(x(0), x(T), T) <= b_hi
                x(T)[i] = x(0)[i] for the periodic states i
                bounds on x, u (and T when the horizon is free)

The horizon [0, T] is cut into N intervals of equal length; on each, the state is the polynomial
of degree d through its start value and d collocation points (Radau: the last point is the
interval's end; Legendre: Gauss points, with the end value extrapolated); the control is constant
per interval, so a fixed-step integrator can replay it exactly with a whole number of steps per
interval. Quadratures use the collocation weights, exact for polynomials of degree 2d - 1 (Legendre)
or 2d - 2 (Radau).

`Collocation.solve()` returns a CollocationResult: states at the interval boundaries and collocation
points, controls, T, the cost, IPOPT's statistics, and residuals recomputed from the solution
(dynamics defects, periodicity, path, mean and boundary constraints). A problem that ends without
a solution raises OCPError naming the constraint group that is violated most. A result can warm
start a later solve (its primal and dual values are kept).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

SCHEMES = ("radau", "legendre")
FAILED = {"Infeasible_Problem_Detected", "Restoration_Failed", "Error_In_Step_Computation",
          "Maximum_Iterations_Exceeded", "Invalid_Number_Detected", "Not_Enough_Degrees_Of_Freedom",
          "Search_Direction_Becomes_Too_Small", "Maximum_CpuTime_Exceeded",
          "Diverging_Iterates"}


class OCPError(RuntimeError):
    """The optimiser found no solution; the message says which constraints it could not meet."""

    def __init__(self, message: str, result: CollocationResult | None = None):
        super().__init__(message)
        self.result = result


@dataclass
class CollocationResult:
    t: np.ndarray  # (N+1,) interval boundaries
    x: np.ndarray  # (N+1, nx) states at the boundaries
    u: np.ndarray  # (N, nu) controls, constant per interval
    xc: np.ndarray  # (N, d, nx) states at the collocation points
    tc: np.ndarray  # (N, d) times of the collocation points
    T: float
    cost: float
    means: np.ndarray  # (1/T) int mean(x, u, t) dt at the solution
    stats: dict
    residuals: dict
    w: np.ndarray = field(repr=False, default=None)
    lam_g: np.ndarray = field(repr=False, default=None)
    lam_x: np.ndarray = field(repr=False, default=None)

    @property
    def success(self) -> bool:
        return self.stats.get("return_status") in ("Solve_Succeeded", "Solved_To_Acceptable_Level")

    def to_dict(self) -> dict:
        return {"T_s": self.T, "cost": self.cost, "means": self.means.tolist(),
                "t_s": self.t.tolist(), "x": self.x.tolist(), "u": self.u.tolist(),
                "solver": self.stats, "residuals": self.residuals}


class Collocation:
    def __init__(self, f: ca.Function, n_intervals: int, degree: int = 3,
                 scheme: str = "radau", horizon: float | None = None,
                 horizon_bounds: tuple[float, float] | None = None):
        """f: (x, u, t) -> x' (a CasADi Function). Give `horizon` for a fixed T, or
        `horizon_bounds` (lo, hi) for a free T (then T is a decision variable)."""
        if scheme not in SCHEMES:
            raise ValueError(f"scheme = {scheme!r}; expected one of {SCHEMES}")
        if n_intervals < 1 or degree < 1:
            raise ValueError(f"n_intervals = {n_intervals}, degree = {degree}; expected >= 1")
        if (horizon is None) == (horizon_bounds is None):
            raise ValueError("give either horizon (fixed T) or horizon_bounds (free T)")
        self.f, self.N, self.d, self.scheme = f, n_intervals, degree, scheme
        self.nx, self.nu = f.size1_in(0), f.size1_in(1)
        self.horizon, self.horizon_bounds = horizon, horizon_bounds
        tau = np.append(0.0, ca.collocation_points(degree, scheme))
        self.tau = tau
        # C[j, r]: d/dtau of the j-th Lagrange basis at tau_r; D[j]: basis at 1; B[j]: weights
        self.C = np.zeros((degree + 1, degree + 1))
        self.D = np.zeros(degree + 1)
        self.B = np.zeros(degree + 1)
        for j in range(degree + 1):
            p = np.poly1d([1.0])
            for r in range(degree + 1):
                if r != j:
                    p *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
            self.D[j] = p(1.0)
            dp = np.polyder(p)
            for r in range(degree + 1):
                self.C[j, r] = dp(tau[r])
            self.B[j] = np.polyint(p)(1.0)
        self.lagrange = None
        self.mayer = None
        self.path: list[tuple[str, ca.Function, np.ndarray, np.ndarray, list[int]]] = []
        self.mean = None
        self.mean_bounds = (None, None)
        self.boundary: list[tuple[str, ca.Function, np.ndarray, np.ndarray]] = []
        self.periodic: list[int] = []
        self.x_bounds = (-np.inf * np.ones(self.nx), np.inf * np.ones(self.nx))
        self.u_bounds = (-np.inf * np.ones(self.nu), np.inf * np.ones(self.nu))
        self.x0_bounds = None
        self.xT_bounds = None
        self._built = False

    # --- problem statement -------------------------------------------------------------------

    def set_lagrange(self, L: ca.Function):
        """Running cost (x, u, t) -> scalar, integrated over [0, T]."""
        self.lagrange = L
        self._built = False

    def set_mayer(self, M: ca.Function):
        """End cost (x0, xT, T) -> scalar."""
        self.mayer = M
        self._built = False

    def add_path(self, name: str, g: ca.Function, lo, hi, points=None):
        """lo <= g(x, u, t) <= hi at the collocation points of every interval; points (indices
        1..degree) restricts it to those points of each interval, e.g. a constraint that only
        needs checking once per interval, or one split over the points. lo, hi: scalars, (n,)
        or (N, n) for bounds that differ between intervals."""
        n = g.size1_out(0)
        points = list(range(1, self.d + 1)) if points is None else list(points)
        if not points or any(j < 1 or j > self.d for j in points):
            raise ValueError(f"points = {points}; expected indices in 1..{self.d}")
        lo, hi = (np.broadcast_to(np.asarray(v, float), (self.N, n)) for v in (lo, hi))
        self.path.append((name, g, lo, hi, points))
        self._built = False

    def set_mean(self, h: ca.Function, lo, hi):
        """lo <= (1/T) int_0^T h(x, u, t) dt <= hi."""
        n = h.size1_out(0)
        self.mean = h
        self.mean_bounds = (np.broadcast_to(lo, (n,)).astype(float),
                            np.broadcast_to(hi, (n,)).astype(float))
        self._built = False

    def add_boundary(self, name: str, b: ca.Function, lo, hi):
        """lo <= b(x0, xT, T) <= hi."""
        n = b.size1_out(0)
        self.boundary.append((name, b, np.broadcast_to(lo, (n,)).astype(float),
                              np.broadcast_to(hi, (n,)).astype(float)))
        self._built = False

    def set_periodic(self, indices):
        self.periodic = list(indices)
        self._built = False

    def set_bounds(self, x=None, u=None, x0=None, xT=None):
        """(lo, hi) pairs for every state, every control, the initial and the final state."""
        if x is not None:
            self.x_bounds = tuple(np.broadcast_to(v, (self.nx,)).astype(float) for v in x)
        if u is not None:
            self.u_bounds = tuple(np.broadcast_to(v, (self.nu,)).astype(float) for v in u)
        if x0 is not None:
            self.x0_bounds = tuple(np.broadcast_to(v, (self.nx,)).astype(float) for v in x0)
        if xT is not None:
            self.xT_bounds = tuple(np.broadcast_to(v, (self.nx,)).astype(float) for v in xT)
        self._built = False

    # --- transcription -----------------------------------------------------------------------

    def _build(self, ipopt_options: dict):
        N, d, nx, nu = self.N, self.d, self.nx, self.nu
        X = ca.MX.sym("X", nx, N + 1)
        XC = ca.MX.sym("XC", nx, N * d)
        U = ca.MX.sym("U", nu, N)
        free_T = self.horizon is None
        Tsym = ca.MX.sym("T") if free_T else ca.MX(self.horizon)
        h = Tsym / N
        # all collocation points at once through map: one call of f per point, one graph
        t_c = ca.vertcat(*[(k + self.tau[j]) for k in range(N) for j in range(1, d + 1)]).T * h
        U_c = ca.horzcat(*[U[:, k] for k in range(N) for _ in range(d)])
        F = self.f.map(N * d)
        XDOT = F(XC, U_c, t_c)
        g, lbg, ubg, groups = [], [], [], []

        def add(name, expr, lo, hi):
            n0 = sum(int(e.numel()) for e in g)
            g.append(ca.vec(expr))
            lbg.append(np.broadcast_to(lo, (int(expr.numel()),)).astype(float).ravel())
            ubg.append(np.broadcast_to(hi, (int(expr.numel()),)).astype(float).ravel())
            groups.append((name, slice(n0, n0 + int(expr.numel()))))

        defects, continuity = [], []
        quad_L = 0
        quad_m = 0
        if self.lagrange is not None:
            Lc = self.lagrange.map(N * d)(XC, U_c, t_c)
        if self.mean is not None:
            Mc = self.mean.map(N * d)(XC, U_c, t_c)
        for k in range(N):
            pts = [X[:, k]] + [XC[:, k * d + j] for j in range(d)]
            for j in range(1, d + 1):
                xp = sum(self.C[r, j] * pts[r] for r in range(d + 1))
                defects.append(h * XDOT[:, k * d + j - 1] - xp)
            x_end = sum(self.D[r] * pts[r] for r in range(d + 1))
            continuity.append(X[:, k + 1] - x_end)
            for j in range(1, d + 1):
                if self.lagrange is not None:
                    quad_L += self.B[j] * h * Lc[:, k * d + j - 1]
                if self.mean is not None:
                    quad_m += self.B[j] * h * Mc[:, k * d + j - 1]
        add("dynamics", ca.horzcat(*defects), 0, 0)
        add("continuity", ca.horzcat(*continuity), 0, 0)
        for name, fn, lo, hi, points in self.path:
            cols = [k * d + j - 1 for k in range(N) for j in points]
            vals = fn.map(len(cols))(XC[:, cols], U_c[:, cols], t_c[:, cols])
            # vals is (n, columns), vectorised column by column: bounds in the same order
            add(name, vals, np.repeat(lo, len(points), axis=0).ravel(),
                np.repeat(hi, len(points), axis=0).ravel())
        if self.mean is not None:
            add("means", quad_m / Tsym, *self.mean_bounds)
        if self.periodic:
            idx = self.periodic
            add("periodicity", X[idx, N] - X[idx, 0], 0, 0)
        for name, fn, lo, hi in self.boundary:
            add(name, fn(X[:, 0], X[:, N], Tsym), lo, hi)
        cost = 0
        if self.lagrange is not None:
            cost += quad_L
        if self.mayer is not None:
            cost += self.mayer(X[:, 0], X[:, N], Tsym)
        w = ca.vertcat(ca.vec(X), ca.vec(XC), ca.vec(U), *( [Tsym] if free_T else []))
        # variable bounds
        lo_x = np.tile(self.x_bounds[0], N + 1).reshape(N + 1, nx)
        hi_x = np.tile(self.x_bounds[1], N + 1).reshape(N + 1, nx)
        if self.x0_bounds is not None:
            lo_x[0], hi_x[0] = self.x0_bounds
        if self.xT_bounds is not None:
            lo_x[N], hi_x[N] = self.xT_bounds
        lbw = [lo_x.ravel(), np.tile(self.x_bounds[0], N * d), np.tile(self.u_bounds[0], N)]
        ubw = [hi_x.ravel(), np.tile(self.x_bounds[1], N * d), np.tile(self.u_bounds[1], N)]
        if free_T:
            lbw.append([self.horizon_bounds[0]])
            ubw.append([self.horizon_bounds[1]])
        self._lbw, self._ubw = np.concatenate(lbw), np.concatenate(ubw)
        self._lbg, self._ubg = np.concatenate(lbg), np.concatenate(ubg)
        self._groups = groups
        gg = ca.vertcat(*g)
        self._nlp = {"x": w, "f": cost, "g": gg}
        self._ipopt = {"print_level": 0, "sb": "yes", "max_iter": 500, "tol": 1e-8,
                       **ipopt_options}
        self._cold = None  # the solvers are made when first needed
        self._warm = None
        self._built = True
        self._unpack = ca.Function("unpack", [w], [X, XC, U, Tsym, quad_m / Tsym
                                                   if self.mean is not None else ca.MX(0, 1)])
        self._g = ca.Function("g", [w], [gg])
        self._nw = int(w.numel())

    def initial_guess(self, x=None, u=None, T=None) -> np.ndarray:
        """A primal starting point: x (N+1, nx) or (nx,), u (N, nu) or (nu,), T; states at the
        collocation points are interpolated linearly between the boundary values."""
        N, d, nx, nu = self.N, self.d, self.nx, self.nu
        xs = np.zeros((N + 1, nx)) if x is None else np.broadcast_to(
            np.asarray(x, float), (N + 1, nx))
        us = np.zeros((N, nu)) if u is None else np.broadcast_to(np.asarray(u, float), (N, nu))
        xc = np.array([xs[k] + self.tau[j] * (xs[k + 1] - xs[k])
                       for k in range(N) for j in range(1, d + 1)])
        parts = [xs.ravel(), xc.ravel(), us.ravel()]
        if self.horizon is None:
            parts.append([np.mean(self.horizon_bounds) if T is None else T])
        return np.concatenate(parts)

    def solve(self, guess=None, warm: CollocationResult | None = None,
              ipopt_options: dict | None = None, raise_on_failure: bool = True
              ) -> CollocationResult:
        """Solve from a primal guess (initial_guess()), or warm-started from an earlier result of
        the same problem (primal and dual values)."""
        if not self._built:
            self._build(ipopt_options or {})
        args = {"lbx": self._lbw, "ubx": self._ubw, "lbg": self._lbg, "ubg": self._ubg}
        if warm is not None:
            if warm.w is None or warm.w.size != self._nw:
                raise ValueError(f"warm start from a result with {getattr(warm.w, 'size', 0)} "
                                 f"variables; this problem has {self._nw}")
            args.update(x0=warm.w, lam_g0=warm.lam_g, lam_x0=warm.lam_x)
            solver = self._warm_solver()
        else:
            args["x0"] = self.initial_guess() if guess is None else guess
            if self._cold is None:
                self._cold = ca.nlpsol("collocation", "ipopt", self._nlp,
                                       {"ipopt": self._ipopt, "print_time": False})
            solver = self._cold
        t0 = time.perf_counter()
        sol = solver(**args)
        wall = time.perf_counter() - t0
        st = solver.stats()
        stats = {"return_status": st["return_status"], "iterations": st["iter_count"],
                 "wall_s": wall, "warm_start": warm is not None,
                 "n_variables": self._nw, "n_constraints": int(self._lbg.size)}
        res = self._result(sol, stats)
        if raise_on_failure and (st["return_status"] in FAILED or not st["success"]):
            worst = max(res.residuals["violations"].items(), key=lambda kv: kv[1])
            raise OCPError(
                f"no solution ({st['return_status']} after {st['iter_count']} iterations): the "
                f"constraint that cannot be met is '{worst[0]}' (violated by {worst[1]:.3g})",
                res)
        return res

    def _warm_solver(self):
        """The same NLP, with IPOPT told to start from the given primal-dual point: a small
        barrier parameter and no pushing of the variables away from their bounds."""
        if self._warm is None:
            opts = {**self._ipopt, "warm_start_init_point": "yes", "mu_init": 1e-6,
                    "warm_start_bound_push": 1e-9, "warm_start_mult_bound_push": 1e-9}
            self._warm = ca.nlpsol("collocation_warm", "ipopt", self._nlp,
                                   {"ipopt": opts, "print_time": False})
        return self._warm

    def _result(self, sol, stats) -> CollocationResult:
        N, d = self.N, self.d
        w = sol["x"].full().ravel()
        X, XC, U, T, means = (v.full() for v in self._unpack(w))
        T = float(T.ravel()[0]) if np.size(T) else float(self.horizon)
        gval = self._g(w).full().ravel()
        viol = {}
        for name, sl in self._groups:
            lo, hi = self._lbg[sl], self._ubg[sl]
            v = np.maximum(np.maximum(lo - gval[sl], gval[sl] - hi), 0)
            viol[name] = float(v.max()) if v.size else 0.0
        xb_viol = np.maximum(np.maximum(self._lbw - w, w - self._ubw), 0)
        viol["variable bounds"] = float(xb_viol.max()) if xb_viol.size else 0.0
        h = T / N
        tc = np.array([[(k + self.tau[j]) * h for j in range(1, d + 1)] for k in range(N)])
        return CollocationResult(
            t=np.linspace(0, T, N + 1), x=X.T, u=U.T, xc=XC.T.reshape(N, d, self.nx), tc=tc,
            T=T, cost=float(sol["f"]), means=means.ravel(), stats=stats,
            residuals={"violations": viol, "max_violation": max(viol.values())},
            w=w, lam_g=sol["lam_g"].full().ravel(), lam_x=sol["lam_x"].full().ravel())

    def state_at(self, result: CollocationResult, t) -> np.ndarray:
        """The collocation polynomial of the state at times t (for plots and replay)."""
        t = np.atleast_1d(np.asarray(t, float))
        h = result.T / self.N
        out = np.zeros((t.size, self.nx))
        for i, ti in enumerate(t):
            k = min(int(ti // h), self.N - 1)
            s = ti / h - k
            pts = [result.x[k]] + [result.xc[k, j] for j in range(self.d)]
            for j in range(self.d + 1):
                lj = np.prod([(s - self.tau[r]) / (self.tau[j] - self.tau[r])
                              for r in range(self.d + 1) if r != j])
                out[i] += lj * pts[j]
        return out
