"""Direct collocation: one parametric transcription of an optimal-control problem, solved again
and again.

    minimise    mayer(x(0), x(T), T[, p]) + int_0^T lagrange(x, u, t[, p]) dt
    subject to  x' = f(x, u, t[, p])                  (collocation at Radau or Legendre points)
                g_lo <= path(x, u, t[, p]) <= g_hi   (at every collocation point, or at some)
                m_lo <= (1/T) int_0^T mean(x, u, t[, p]) dt <= m_hi      (wingbeat means, e.g.)
                b_lo <= boundary(x(0), x(T), T[, p]) <= b_hi
                x(T)[i] = x(0)[i] for the periodic states i
                bounds on x, u, x(0), x(T) (and T when the horizon is free)

The horizon [0, T] is cut into N intervals of equal length; on each, the state is the polynomial
of degree d through its start value and d collocation points (Radau: the last point is the
interval's end; Legendre: Gauss points, with the end value extrapolated); the control is constant
per interval, so a fixed-step integrator can replay it exactly with a whole number of steps per
interval. Quadratures use the collocation weights, exact for polynomials of degree 2d - 1 (Legendre)
or 2d - 2 (Radau).

Parameters. A problem may have NLP parameters: `n_params` global ones (one value for the whole
horizon: a reference, a vehicle constant) and `n_point_params` per collocation point (a
correction of the dynamics there, a time-varying reference). A function of the dynamics, path,
Lagrange or mean terms that takes a fourth input gets the parameters at its collocation point
there: the global ones, then the point's own; the Mayer and boundary functions get the global
ones. `set_parameters` changes their values between solves.

Re-solving. The transcription (one NLP, with its parameters) is made once; what changes between
solves without making it again: the parameter values, every bound (state, control, initial and
final state, horizon, path, mean and boundary bounds are all solver arguments), the IPOPT
options and the starting point. One IPOPT solver is built per distinct option set and kept (a
warm start is its own option set: IPOPT starts from the given primal and dual values with a small
barrier parameter); `solver_builds` counts the solvers built, `transcriptions` the NLPs made.
Changing the structure (adding a path constraint, a cost, periodicity) makes the NLP again.

`Collocation.solve()` returns a CollocationResult: states at the interval boundaries and collocation
points, controls, T, the cost, IPOPT's statistics, and residuals recomputed from the solution
(dynamics defects, periodicity, path, mean and boundary constraints). A problem that ends without
a solution raises OCPError naming the constraint group that is violated most. A result can warm
start a later solve of the same problem (its primal and dual values are kept).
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
IPOPT_DEFAULTS = {"print_level": 0, "sb": "yes", "max_iter": 500, "tol": 1e-8}
# a warm start: IPOPT takes the given primal-dual point as it is (small barrier parameter, no
# pushing of the variables away from their bounds)
WARM_START = {"warm_start_init_point": "yes", "mu_init": 1e-6, "warm_start_bound_push": 1e-9,
              "warm_start_mult_bound_push": 1e-9}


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
    p: np.ndarray = field(repr=False, default=None)  # the NLP parameter values solved with

    @property
    def success(self) -> bool:
        return self.stats.get("return_status") in ("Solve_Succeeded", "Solved_To_Acceptable_Level")

    def to_dict(self) -> dict:
        return {"T_s": self.T, "cost": self.cost, "means": self.means.tolist(),
                "t_s": self.t.tolist(), "x": self.x.tolist(), "u": self.u.tolist(),
                "solver": self.stats, "residuals": self.residuals}


def _pair(lo, hi, shape) -> tuple[np.ndarray, np.ndarray]:
    return tuple(np.array(np.broadcast_to(np.asarray(v, float), shape)) for v in (lo, hi))


class _IterationCallback(ca.Callback):
    """IPOPT's per-iteration hook (nlpsol's iteration_callback) for progress reports: calls
    `hook()` once an iteration. An exception in the hook (Ctrl-C while IPOPT runs lands there,
    in the only Python code that runs) must not be swallowed by IPOPT as a user stop: it is
    kept, the solve is stopped, and Collocation.solve raises it again."""

    def __init__(self, name: str, nw: int, ng: int, np_: int):
        ca.Callback.__init__(self)
        self.sizes = {"x": nw, "lam_x": nw, "g": ng, "lam_g": ng, "lam_p": np_, "f": 1}
        self.hook = None
        self.error: BaseException | None = None
        self.construct(name, {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "stop"

    def get_sparsity_in(self, i):
        n = ca.nlpsol_out(i)
        return ca.Sparsity.dense(self.sizes[n]) if n in self.sizes else ca.Sparsity(0, 0)

    def eval(self, arg):
        if self.hook is not None and self.error is None:
            try:
                self.hook()
            except BaseException as e:  # re-raised by Collocation.solve
                self.error = e
        return [1 if self.error is not None else 0]


class Collocation:
    def __init__(self, f: ca.Function, n_intervals: int, degree: int = 3,
                 scheme: str = "radau", horizon: float | None = None,
                 horizon_bounds: tuple[float, float] | None = None,
                 n_params: int = 0, n_point_params: int = 0):
        """f: (x, u, t) -> x', or (x, u, t, p) -> x' with p the parameters at the collocation
        point (n_params global ones, then n_point_params of the point's own). Give `horizon`
        for a fixed T, or `horizon_bounds` (lo, hi) for a free T (a decision variable)."""
        if scheme not in SCHEMES:
            raise ValueError(f"scheme = {scheme!r}; expected one of {SCHEMES}")
        if n_intervals < 1 or degree < 1:
            raise ValueError(f"n_intervals = {n_intervals}, degree = {degree}; expected >= 1")
        if (horizon is None) == (horizon_bounds is None):
            raise ValueError("give either horizon (fixed T) or horizon_bounds (free T)")
        if n_params < 0 or n_point_params < 0:
            raise ValueError(f"n_params = {n_params}, n_point_params = {n_point_params}; "
                             "expected >= 0")
        self.N, self.d, self.scheme = n_intervals, degree, scheme
        self.nx, self.nu = f.size1_in(0), f.size1_in(1)
        self.n_params, self.n_point_params = n_params, n_point_params
        self.f = self._checked("dynamics", f, point=True)
        self.horizon = horizon
        self.horizon_bounds = None if horizon_bounds is None else tuple(
            float(v) for v in horizon_bounds)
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
        self.p_global = np.zeros(n_params)
        self.p_point = np.zeros((n_intervals, degree, n_point_params))
        self._nlp = None  # made on the first solve after a change of structure
        self._solvers: dict[tuple, ca.Function] = {}
        self._iteration_cb = None  # made with the NLP, for solves that report progress
        self.solver_builds = 0
        self.transcriptions = 0

    def _checked(self, role: str, fn: ca.Function, point: bool) -> ca.Function:
        """fn takes three inputs, or a fourth of the parameters its role gets: global and
        point parameters (point=True), or the global ones only."""
        n = self.n_params + (self.n_point_params if point else 0)
        if fn.n_in() == 4 and fn.numel_in(3) != n:
            raise ValueError(f"{role} function {fn.name()!r}: its parameter input has "
                             f"{fn.numel_in(3)} entries; this problem gives it {n}")
        if fn.n_in() not in (3, 4):
            raise ValueError(f"{role} function {fn.name()!r} takes {fn.n_in()} inputs; "
                             "expected 3, or 4 with the parameters")
        return fn

    def _changed(self):
        """The structure changed: the NLP and its solvers are made again when next needed."""
        self._nlp = None
        self._solvers = {}

    # --- problem statement: structure (changing it makes the NLP again) ----------------------

    def set_lagrange(self, L: ca.Function):
        """Running cost (x, u, t[, p]) -> scalar, integrated over [0, T]."""
        self.lagrange = self._checked("Lagrange", L, point=True)
        self._changed()

    def set_mayer(self, M: ca.Function):
        """End cost (x0, xT, T[, p global]) -> scalar."""
        self.mayer = self._checked("Mayer", M, point=False)
        self._changed()

    def add_path(self, name: str, g: ca.Function, lo, hi, points=None):
        """lo <= g(x, u, t[, p]) <= hi at the collocation points of every interval; points
        (indices 1..degree) restricts it to those points of each interval, e.g. a constraint
        that only needs checking once per interval, or one split over the points. lo, hi:
        scalars, (n,) or (N, n) for bounds that differ between intervals (set_path_bounds
        changes them later)."""
        n = g.size1_out(0)
        points = list(range(1, self.d + 1)) if points is None else list(points)
        if not points or any(j < 1 or j > self.d for j in points):
            raise ValueError(f"points = {points}; expected indices in 1..{self.d}")
        self.path.append((name, self._checked("path", g, point=True),
                          *_pair(lo, hi, (self.N, n)), points))
        self._changed()

    def set_mean(self, h: ca.Function, lo, hi):
        """lo <= (1/T) int_0^T h(x, u, t[, p]) dt <= hi."""
        self.mean = self._checked("mean", h, point=True)
        self.mean_bounds = _pair(lo, hi, (h.size1_out(0),))
        self._changed()

    def add_boundary(self, name: str, b: ca.Function, lo, hi):
        """lo <= b(x0, xT, T[, p global]) <= hi."""
        self.boundary.append((name, self._checked("boundary", b, point=False),
                              *_pair(lo, hi, (b.size1_out(0),))))
        self._changed()

    def set_periodic(self, indices):
        self.periodic = list(indices)
        self._changed()

    # --- problem data: values (changing them keeps the NLP and its solvers) -----------------

    def set_bounds(self, x=None, u=None, x0=None, xT=None):
        """(lo, hi) pairs for every state, every control, the initial and the final state."""
        if x is not None:
            self.x_bounds = _pair(*x, (self.nx,))
        if u is not None:
            self.u_bounds = _pair(*u, (self.nu,))
        if x0 is not None:
            self.x0_bounds = _pair(*x0, (self.nx,))
        if xT is not None:
            self.xT_bounds = _pair(*xT, (self.nx,))

    def set_horizon_bounds(self, lo: float, hi: float):
        """(lo, hi) of the free horizon T."""
        if self.horizon is not None:
            raise ValueError("the horizon is fixed; horizon bounds need a free-horizon problem")
        self.horizon_bounds = (float(lo), float(hi))

    def set_path_bounds(self, name: str, lo, hi):
        """New bounds (scalars, (n,) or (N, n)) for every path constraint called `name`."""
        found = False
        for i, (nm, g, _, _, points) in enumerate(self.path):
            if nm == name:
                self.path[i] = (nm, g, *_pair(lo, hi, (self.N, g.size1_out(0))), points)
                found = True
        if not found:
            raise KeyError(f"no path constraint {name!r}; expected one of "
                           f"{sorted({p[0] for p in self.path})}")

    def set_mean_bounds(self, lo, hi):
        if self.mean is None:
            raise ValueError("no mean constraint (set_mean) to bound")
        self.mean_bounds = _pair(lo, hi, (self.mean.size1_out(0),))

    def set_boundary_bounds(self, name: str, lo, hi):
        for i, (nm, b, _, _) in enumerate(self.boundary):
            if nm == name:
                self.boundary[i] = (nm, b, *_pair(lo, hi, (b.size1_out(0),)))
                return
        raise KeyError(f"no boundary constraint {name!r}; expected one of "
                       f"{[b[0] for b in self.boundary]}")

    def set_parameters(self, p=None, point=None):
        """Values of the global parameters p (n_params,) and of the point parameters: (N, d,
        n_point_params), (N d, n_point_params) in the order of the points in time, or
        anything that broadcasts to (N, d, n_point_params), e.g. one (n_point_params,) for
        all points."""
        if p is not None:
            self.p_global = np.array(np.broadcast_to(np.asarray(p, float), (self.n_params,)))
        if point is not None:
            shape = (self.N, self.d, self.n_point_params)
            v = np.asarray(point, float)
            if v.ndim == 2 and v.shape == (self.N * self.d, self.n_point_params):
                v = v.reshape(shape)
            self.p_point = np.array(np.broadcast_to(v, shape))

    def parameter_values(self) -> np.ndarray:
        """The solver's parameter vector: the global parameters, then each collocation point's
        own in time order."""
        return np.concatenate([self.p_global, self.p_point.ravel()])

    # --- transcription -----------------------------------------------------------------------

    def _call(self, fn: ca.Function, n: int, X, U, t, P):
        """fn over n points (columns), with the parameters if it takes them."""
        mapped = fn.map(n)
        return mapped(X, U, t, P) if fn.n_in() == 4 else mapped(X, U, t)

    def _transcribe(self):
        """The NLP: variables w = (X, XC, U[, T]), parameters (global, then per point),
        constraints in groups; the bounds are filled in at each solve (_constraint_bounds)."""
        N, d, nx, nu = self.N, self.d, self.nx, self.nu
        X = ca.MX.sym("X", nx, N + 1)
        XC = ca.MX.sym("XC", nx, N * d)
        U = ca.MX.sym("U", nu, N)
        P = ca.MX.sym("P", self.n_params)
        Q = ca.MX.sym("Q", self.n_point_params, N * d)
        free_T = self.horizon is None
        Tsym = ca.MX.sym("T") if free_T else ca.MX(self.horizon)
        h = Tsym / N
        # all collocation points at once through map: one call of f per point, one graph
        t_c = ca.vertcat(*[(k + self.tau[j]) for k in range(N) for j in range(1, d + 1)]).T * h
        U_c = ca.horzcat(*[U[:, k] for k in range(N) for _ in range(d)])
        PQ = ca.vertcat(ca.repmat(P, 1, N * d), Q)  # the parameters at each point
        XDOT = self._call(self.f, N * d, XC, U_c, t_c, PQ)
        g, groups = [], []  # groups: (name, slice, where its bounds come from)

        def add(name, expr, source):
            n0 = sum(int(e.numel()) for e in g)
            g.append(ca.vec(expr))
            groups.append((name, slice(n0, n0 + int(expr.numel())), source))

        defects, continuity = [], []
        quad_L = 0
        quad_m = 0
        if self.lagrange is not None:
            Lc = self._call(self.lagrange, N * d, XC, U_c, t_c, PQ)
        if self.mean is not None:
            Mc = self._call(self.mean, N * d, XC, U_c, t_c, PQ)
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
        add("dynamics", ca.horzcat(*defects), ("zero",))
        add("continuity", ca.horzcat(*continuity), ("zero",))
        for i, (name, fn, _, _, points) in enumerate(self.path):
            cols = [k * d + j - 1 for k in range(N) for j in points]
            # (n, columns), vectorised column by column: the bounds go in the same order
            add(name, self._call(fn, len(cols), XC[:, cols], U_c[:, cols], t_c[:, cols],
                                 PQ[:, cols]), ("path", i))
        means = quad_m / Tsym if self.mean is not None else ca.MX(0, 1)
        if self.mean is not None:
            add("means", means, ("mean",))
        if self.periodic:
            idx = self.periodic
            add("periodicity", X[idx, N] - X[idx, 0], ("zero",))
        ends = (X[:, 0], X[:, N], Tsym)
        for i, (name, fn, _, _) in enumerate(self.boundary):
            add(name, fn(*ends, P) if fn.n_in() == 4 else fn(*ends), ("boundary", i))
        cost = 0
        if self.lagrange is not None:
            cost += quad_L
        if self.mayer is not None:
            cost += self.mayer(*ends, P) if self.mayer.n_in() == 4 else self.mayer(*ends)
        w = ca.vertcat(ca.vec(X), ca.vec(XC), ca.vec(U), *([Tsym] if free_T else []))
        p_all = ca.vertcat(P, ca.vec(Q))
        gg = ca.vertcat(*g)
        self._nlp = {"x": w, "p": p_all, "f": cost, "g": gg}
        self._groups = groups
        self._ng = int(gg.numel())
        self._unpack = ca.Function("unpack", [w, p_all], [X, XC, U, Tsym, means])
        self._g = ca.Function("g", [w, p_all], [gg])
        self._nw = int(w.numel())
        self._solvers = {}
        self._iteration_cb = None
        self.transcriptions += 1

    def _variable_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        N, d = self.N, self.d
        lo_x = np.tile(self.x_bounds[0], (N + 1, 1))
        hi_x = np.tile(self.x_bounds[1], (N + 1, 1))
        if self.x0_bounds is not None:
            lo_x[0], hi_x[0] = self.x0_bounds
        if self.xT_bounds is not None:
            lo_x[N], hi_x[N] = self.xT_bounds
        lbw = [lo_x.ravel(), np.tile(self.x_bounds[0], N * d), np.tile(self.u_bounds[0], N)]
        ubw = [hi_x.ravel(), np.tile(self.x_bounds[1], N * d), np.tile(self.u_bounds[1], N)]
        if self.horizon is None:
            lbw.append([self.horizon_bounds[0]])
            ubw.append([self.horizon_bounds[1]])
        return np.concatenate(lbw), np.concatenate(ubw)

    def _constraint_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lbg, ubg = np.zeros(self._ng), np.zeros(self._ng)
        for _, sl, source in self._groups:
            if source[0] == "path":
                _, _, lo, hi, points = self.path[source[1]]
                lo, hi = (np.repeat(v, len(points), axis=0).ravel() for v in (lo, hi))
            elif source[0] == "mean":
                lo, hi = self.mean_bounds
            elif source[0] == "boundary":
                lo, hi = self.boundary[source[1]][2:4]
            else:
                lo = hi = 0.0
            lbg[sl], ubg[sl] = lo, hi
        return lbg, ubg

    def _solver(self, options: dict, report: bool = False) -> tuple[ca.Function, bool]:
        """The IPOPT solver of this NLP for an option set (report: with the per-iteration
        callback), built the first time it is asked for; (solver, built now)."""
        key = (tuple(sorted((k, repr(v)) for k, v in options.items())), report)
        if key in self._solvers:
            return self._solvers[key], False
        opts = {"ipopt": options, "print_time": False}
        if report:
            if self._iteration_cb is None:
                self._iteration_cb = _IterationCallback(
                    f"iterations_{self.transcriptions}", self._nw, self._ng,
                    int(self._nlp["p"].numel()))
            opts["iteration_callback"] = self._iteration_cb
        solver = ca.nlpsol(f"collocation_{len(self._solvers)}", "ipopt", self._nlp, opts)
        self._solvers[key] = solver
        self.solver_builds += 1
        return solver, True

    def point_times(self, T: float | None = None) -> np.ndarray:
        """(N, d) times of the collocation points over a horizon T (default the fixed one):
        where point parameters are sampled."""
        T = self.horizon if T is None else T
        if T is None:
            raise ValueError("the horizon is free: give T")
        return (np.arange(self.N)[:, None] + self.tau[None, 1:]) * (T / self.N)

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
              ipopt_options: dict | None = None, raise_on_failure: bool = True,
              on_iteration=None) -> CollocationResult:
        """Solve from a primal guess (initial_guess()), or warm-started from an earlier result of
        a problem of the same structure (its primal and dual values), with the current
        parameters, bounds and ipopt_options (over IPOPT_DEFAULTS). on_iteration: called with
        no argument after every IPOPT iteration (progress reports); without it the solver has
        no callback at all."""
        t_build = time.perf_counter()
        if self._nlp is None:
            self._transcribe()
        options = {**IPOPT_DEFAULTS, **(ipopt_options or {})}
        args = {"p": self.parameter_values()}
        args["lbx"], args["ubx"] = self._variable_bounds()
        args["lbg"], args["ubg"] = self._constraint_bounds()
        if warm is not None:
            sizes = (getattr(warm.w, "size", 0), getattr(warm.lam_g, "size", 0))
            if sizes != (self._nw, self._ng):
                raise ValueError(f"warm start from a result with {sizes[0]} variables and "
                                 f"{sizes[1]} constraints; this problem has {self._nw} and "
                                 f"{self._ng}")
            args.update(x0=warm.w, lam_g0=warm.lam_g, lam_x0=warm.lam_x)
            options.update(WARM_START)
        else:
            args["x0"] = self.initial_guess() if guess is None else guess
        solver, built = self._solver(options, report=on_iteration is not None)
        t0 = time.perf_counter()
        if on_iteration is not None:
            cb = self._iteration_cb
            cb.hook, cb.error = on_iteration, None
            try:
                sol = solver(**args)
            finally:
                cb.hook = None
            if cb.error is not None:
                error, cb.error = cb.error, None
                raise error
        else:
            sol = solver(**args)
        wall = time.perf_counter() - t0
        st = solver.stats()
        stats = {"return_status": st["return_status"], "iterations": st["iter_count"],
                 "wall_s": wall, "warm_start": warm is not None,
                 "solver_built": built, "build_s": t0 - t_build,
                 "n_variables": self._nw, "n_constraints": self._ng}
        res = self._result(sol, stats, args)
        if raise_on_failure and (st["return_status"] in FAILED or not st["success"]):
            worst = max(res.residuals["violations"].items(), key=lambda kv: kv[1])
            raise OCPError(
                f"no solution ({st['return_status']} after {st['iter_count']} iterations): the "
                f"constraint that cannot be met is '{worst[0]}' (violated by {worst[1]:.3g})",
                res)
        return res

    def _result(self, sol, stats, args) -> CollocationResult:
        N, d = self.N, self.d
        w, p = sol["x"].full().ravel(), args["p"]
        X, XC, U, T, means = (v.full() for v in self._unpack(w, p))
        T = float(T.ravel()[0]) if np.size(T) else float(self.horizon)
        gval = self._g(w, p).full().ravel()
        viol = {}
        for name, sl, _ in self._groups:  # groups of one name (split path constraints) merge
            v = np.maximum(np.maximum(args["lbg"][sl] - gval[sl], gval[sl] - args["ubg"][sl]), 0)
            viol[name] = max(viol.get(name, 0.0), float(v.max()) if v.size else 0.0)
        xb_viol = np.maximum(np.maximum(args["lbx"] - w, w - args["ubx"]), 0)
        viol["variable bounds"] = float(xb_viol.max()) if xb_viol.size else 0.0
        return CollocationResult(
            t=np.linspace(0, T, N + 1), x=X.T, u=U.T, xc=XC.T.reshape(N, d, self.nx),
            tc=self.point_times(T), T=T, cost=float(sol["f"]), means=means.ravel(), stats=stats,
            residuals={"violations": viol, "max_violation": max(viol.values())},
            w=w, lam_g=sol["lam_g"].full().ravel(), lam_x=sol["lam_x"].full().ravel(),
            p=np.array(p))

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
