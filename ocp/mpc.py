"""Linear MPC at the wingbeat rate, with the input and torque limits as constraints.

The problem over a horizon of N wingbeats, on the design model's physical states (ocp.design;
ocp.lqr for the weights), from the estimate's error e_0 = s_0 - r (s_0 holds the previous
command v_{-1}; the reference r must be a hover, e.g. a displaced position, so that e obeys the
same dynamics):

    minimise   sum_{j<N} e_j' Q e_j + v_j' R v_j + e_N' P e_N  +  rho sum_j (eps_j + eps_j^2)
    subject to e_{j+1} = Phi e_j + Gamma v_j
               z_orbit + M v_j inside the control parameters' ranges (vifs_sym.controls),
               the stroke reach amplitude / 2 +- offset <= stroke_max on each wing,
               |u0 + Tv v_j + Tp v_{j-1}| <= margin u_max + eps_j at the torque model's phases
               for the first `torque_steps` wingbeats, eps_j >= 0 (on the side, and at the
               phases, where the hover torque is within `torque_window` of the limit)

P is the LQR's cost-to-go (ocp.lqr.LQR), so where no limit is active the MPC is the LQR. The
torque model is linearised at the orbit, and beyond ~20 deg starts its error exceeds the 5 %
margin (a 30 deg start's second command needed 10.5 of 10 uN m): each command's exact torque
(the generator at the model's phases) is therefore checked after the solve, and where it is
over torque_target x limit the QP is solved again, warm, with the torque rows' bound lowered
by the excess (the bound is a second parameter). The torque limit is softened by the slack eps
with an exact-penalty weight rho: a start whose
previous command already needs more torque than the limit must still give an answer (the least
excess), and the result says how much slack it used instead of failing.

Pre-stabilised: the unknowns are c_j in v_j = -K e_j + c_j, K the LQR gain. With the terminal
cost P the cost is then exactly e_0' P e_0 + sum_j c_j' (R + Gamma' P Gamma) c_j (the LQR's
completion of squares), a block-diagonal Hessian whatever the horizon, where the plain condensed
form has the conditioning of the open-loop unstable map over N wingbeats (OSQP needed thousands
of iterations on it). The constraints on v_j and the torque are affine in (e_0, c); c = 0 is the
optimum when none is active. The unknowns are scaled by each axis's size (ocp.lqr.AXIS_SCALES)
and the torques by the limit, so every number OSQP sees is O(1).

It is stated once with cvxpy (Parameters e_0 and the torque rows' bound; DPP), which checks
it is a convex QP and canonicalises it; the canonical data is affine in the parameters, so its
maps are taken once at construction, and in the loop only the constraint bounds change: OSQP's
own `update` and `solve`, warm-started from the previous wingbeat's solution (cvxpy's
per-solve overhead would exceed the solve). `solve_cvxpy()` solves the same problem through
cvxpy (another solver), as the reference the tests compare with.
"""

from __future__ import annotations

import time

import cvxpy as cp
import numpy as np
import osqp
import scipy.sparse as sp

from vifs_sym.controls import control_bounds, stroke_extents

from .design import DesignModel
from .lqr import AXIS_SCALES, LQR, Controller, Weights, bryson_weights


class MPCError(RuntimeError):
    """The QP solver failed (not: a limit was active; that is what the slack is for)."""


class LinearMPC(Controller):
    name = "mpc"

    def __init__(self, design: DesignModel, horizon: int = 10, weights: Weights | None = None,
                 position: bool = True, input_weight: float = 3.0, torque_steps: int = 2,
                 torque_phases: int = 32, torque_margin: float = 0.95,
                 torque_window: float = 0.5, integral: bool = False,
                 torque_target: float | None = 0.98, max_torque_rounds: int = 3,
                 slack_weight: float = 1e4, osqp_settings: dict | None = None):
        if horizon < 1:
            raise ValueError(f"horizon = {horizon}; expected >= 1 wingbeat")
        self.design, self.N = design, horizon
        self.weights = weights or bryson_weights(design, position, input_weight)
        # the LQR's (augmented, with integral action) model, gain and cost-to-go
        self.lqr = LQR(design, self.weights, integral=integral)
        self.idx = self.lqr.idx
        n, m, N = len(self.lqr.states), len(design.axes), horizon
        B = self.lqr.B
        K, P = self.lqr.K, self.lqr.P
        Acl = self.lqr.closed_loop_design
        Dv = np.array([AXIS_SCALES[a] for a in design.axes])
        prev = [self.weights.states.index(f"{a}_previous") for a in design.axes]
        # v_j = -K e_j + Dv c_j, e_j = Acl^j e_0 + sum_{i<j} Acl^(j-1-i) B Dv c_i: the commands
        # as affine maps of (e_0, c), V = F0 e_0 + Fc c (rows: wingbeat j, then axis)
        F0, Fc = np.zeros((N * m, n)), np.zeros((N * m, N * m))
        E0, Ec = np.eye(n), np.zeros((n, N * m))  # e_j = E0 e_0 + Ec c
        BDv = B * Dv[None, :]
        for j in range(N):
            rows = slice(j * m, (j + 1) * m)
            F0[rows] = -K @ E0
            Fc[rows] = -K @ Ec
            Fc[rows, rows] += np.diag(Dv)
            E0, Ec = Acl @ E0, Acl @ Ec
            Ec[:, rows] += BDv
        W = np.diag(Dv) @ (self.weights.R + B.T @ P @ B) @ np.diag(Dv)

        self.e0 = cp.Parameter(n, name="error")
        # the torque rows' bound (fraction of the limit): torque_margin, lowered by the exact
        # check in step() where the linear torque model was too optimistic
        self.margin = cp.Parameter(name="torque_margin", value=torque_margin)
        c = cp.Variable(N * m, name="c")
        tq = design.torque
        n_t = min(torque_steps, N)
        # the slack in units of 1 / slack_weight of the limit: its exact penalty is then a unit
        # linear cost and its bound's dual O(1) (in units of the limit that dual would be
        # slack_weight, 1e4, where every other number is O(1), and OSQP crawled)
        slack = cp.Variable(n_t, name="slack")  # >= 0 below (an attribute would rename it)
        lo, hi = control_bounds(design.insect)
        smax = design.insect.limits.stroke_max
        M = design.mixer
        reach_rows, reach_0 = stroke_reach_rows(design.z_orbit, M)
        # the torque rows that can bind: at each modelled phase and channel only the limit on
        # the side the hover torque is on, and only where it is within `torque_window` of
        # the limit (rows further off would need a change of more than that; the predicted
        # torque at every phase is checked after each solve, stats["predicted_torque"])
        keep = [r for r in phase_rows(tq.n_phase, torque_phases)
                if abs(tq.u0[r]) >= (1 - torque_window) * tq.limit]
        sign = np.sign(tq.u0[keep])[:, None]
        Tv, Tp = sign * tq.Tv[keep] / tq.limit, sign * tq.Tp[keep] / tq.limit
        u0 = sign.ravel() * tq.u0[keep] / tq.limit
        V = F0 @ self.e0 + Fc @ c
        cons = [slack >= 0]
        for j in range(N):
            v_j = V[j * m:(j + 1) * m]
            z = design.z_orbit + M @ v_j
            cons += [z >= lo, z <= hi, reach_0 + reach_rows @ v_j <= smax]
            if j < n_t:
                v_prev = self.e0[prev] if j == 0 else V[(j - 1) * m:j * m]
                u = u0 + Tv @ v_j + Tp @ v_prev
                excess = slack[j] / slack_weight
                cons.append(u <= self.margin + excess)
        cost = (cp.quad_form(c, np.kron(np.eye(N), W))
                + cp.sum(slack) + cp.sum_squares(slack) / slack_weight)
        self.problem = cp.Problem(cp.Minimize(cost), cons)
        if not self.problem.is_dpp():
            raise MPCError("the MPC problem is not DPP (the parameter must enter affinely)")
        self._c, self._slack, self._F0, self._Fc, self._m = c, slack, F0, Fc, m
        self._slack_weight, self._prev = slack_weight, prev
        self.torque_margin = torque_margin
        self.torque_target, self.max_torque_rounds = torque_target, max_torque_rounds
        self._setup(osqp_settings or {})
        self.stats: list[dict] = []

    # --- the QP in OSQP form ---------------------------------------------------------------

    def _data(self, theta):
        """The canonical QP at the parameters theta = (e_0, torque margin)."""
        self.e0.value, self.margin.value = theta[:-1], theta[-1]
        data, _, _ = self.problem.get_problem_data(cp.OSQP)
        A = sp.vstack([data["A"], data["F"]]).tocsc()
        l = np.concatenate([data["b"], -np.inf * np.ones(data["G"].shape)])
        u = np.concatenate([data["b"], data["G"]])
        return data, A, l, u

    def _setup(self, settings: dict):
        n = self.e0.size + 1  # theta = (e_0, margin)
        data, A, l0, u0 = self._data(np.zeros(n))
        # the bounds are affine in theta (cost and matrices are not touched by it): their map
        # from unit changes of each entry, checked against a random theta below
        finite = np.isfinite(l0)
        cols = []
        for k in range(n):
            e = np.zeros(n)
            e[k] = 1.0
            _, Ak, lk, uk = self._data(e)
            if (Ak != A).nnz or not np.array_equal(lk[~finite], l0[~finite]):
                raise MPCError("the QP's matrix or its lower bounds moved with the parameter")
            cols.append(uk - u0)
        self._u0, self._Gu = u0, np.array(cols).T
        self._l0, self._eq = l0, finite  # equality rows: l = u
        e = np.random.default_rng(0).standard_normal(n)
        if not np.allclose(self._data(e)[3], self._bounds(e)[1], rtol=1e-9, atol=1e-9):
            raise MPCError("the QP's bounds are not affine in the parameter")
        pp = data["param_prob"]
        col = pp.var_id_to_col
        self._c_cols = slice(col[self._c.id], col[self._c.id] + self._c.size)
        self._s_cols = slice(col[self._slack.id], col[self._slack.id] + self._slack.size)
        opts = {"warm_starting": True, "verbose": False,
                "eps_abs": 1e-3, "eps_rel": 1e-3, "rho": 0.1, "polishing": True,
                "check_termination": 5,
                "max_iter": 20000, **settings}
        self._rho = opts["rho"]
        self.solver = osqp.OSQP()
        self.solver.setup(P=_csc(sp.triu(data["P"])), q=data["q"], A=_csc(A), l=l0, u=u0,
                          **opts)
        self.n_variables, self.n_constraints = A.shape[1], A.shape[0]

    def _bounds(self, theta):
        u = self._u0 + self._Gu @ theta
        return np.where(self._eq, u, self._l0), u

    def _error(self, estimate, reference):
        return self.lqr.error(estimate, reference)

    def step(self, estimate, reference=None):
        """The first command of the QP's solution. With torque_target set, the generator's
        exact torque of that command (TorqueModel.exact, at the model's phases, the previous
        command known) is checked: where it exceeds torque_target x limit the linear torque
        model was too optimistic (it is linearised at the orbit; beyond ~20 deg starts its
        error exceeds the 5 % margin), and the QP is solved again, warm, with the torque
        rows' bound lowered by the excess, at most max_torque_rounds times."""
        e0 = self._error(estimate, reference)
        self.lqr.advance(e0)
        tq = self.design.torque
        margin, wall, iterations = self.torque_margin, 0.0, 0
        for rounds in range(1, self.max_torque_rounds + 1):
            l, u = self._bounds(np.r_[e0, margin])
            t0 = time.perf_counter()
            self.solver.update(l=l, u=u)
            res = self.solver.solve(raise_error=False)  # the status is checked below
            wall += time.perf_counter() - t0
            iterations += int(res.info.iter)
            status = res.info.status
            if status not in ("solved", "solved inaccurate"):
                raise MPCError(f"OSQP: {status} after {res.info.iter} iterations (the QP has "
                               "a solution for every start, so this is a solver failure)")
            c = res.x[self._c_cols]
            v = (self._F0 @ e0 + self._Fc @ c)[:self._m]
            if self.torque_target is None or tq.exact is None:
                exact = None
                break
            exact = float(np.abs(tq.exact(v, e0[self._prev]).full()).max())
            excess = exact / tq.limit - self.torque_target
            if excess <= 0 or rounds == self.max_torque_rounds:
                break
            margin -= excess
        slack = res.x[self._s_cols] / self._slack_weight * tq.limit
        predicted = np.abs(tq.u0 + tq.Tv @ v + tq.Tp @ e0[self._prev]).max()
        self.stats.append({"wall_s": wall, "iterations": iterations, "status": status,
                           "slack_Nm": float(np.max(slack)) if slack.size else 0.0,
                           "active": bool(np.max(np.abs(c)) > 1e-6),
                           "predicted_torque_Nm": float(predicted),
                           "exact_torque_Nm": exact, "torque_rounds": rounds,
                           "torque_margin": float(margin)})
        return v

    def reset(self):
        """A fresh start: no warm start, and OSQP's step size back at its setting (its adaptive
        rho can have run off to 1e6 on a previous flight's QPs, where the slack's exact penalty
        makes one dual ~1e4; left there, a QP whose optimum is the LQR's command took 20000
        iterations and failed)."""
        self.solver.warm_start(x=np.zeros(self.n_variables), y=np.zeros(self.n_constraints))
        self.solver.update_settings(rho=self._rho)
        self.lqr.reset()
        self.stats = []

    def warm_start(self, x=None, y=None):
        self.solver.warm_start(x=x, y=y)

    def solve_cvxpy(self, estimate, reference=None, solver: str = "CLARABEL",
                    margin: float | None = None) -> np.ndarray:
        """The same problem solved through cvxpy (an interior-point solver by default): the
        reference for the OSQP path. margin: the torque rows' bound (default torque_margin;
        step() may have lowered it, stats[-1]["torque_margin"])."""
        e0 = self._error(estimate, reference)
        self.e0.value = e0
        self.margin.value = self.torque_margin if margin is None else margin
        self.problem.solve(solver=solver)
        return (self._F0 @ e0 + self._Fc @ self._c.value)[:self._m]


def phase_rows(n_phase: int, used: int) -> list[int]:
    """The rows (4 channels a phase) of `used` of the torque model's n_phase phases, equally
    spaced (every one where used >= n_phase)."""
    step = max(1, n_phase // max(used, 1))
    return [4 * j + c for j in range(0, n_phase, step) for c in range(4)]


def _csc(M) -> sp.csc_matrix:
    """CSC with the 32-bit indices OSQP's interface takes (scipy may build 64-bit ones)."""
    M = sp.csc_matrix(M)
    return sp.csc_matrix((M.data, M.indices.astype(np.int32), M.indptr.astype(np.int32)),
                         shape=M.shape)


def stroke_reach_rows(z_orbit, M):
    """(rows, offset): the four stroke reaches of z = z_orbit + M v as offset + rows @ v
    (they are linear in z)."""
    base = stroke_extents(np.asarray(z_orbit, float))
    rows = np.array([stroke_extents(np.asarray(z_orbit, float) + M[:, j]) - base
                     for j in range(M.shape[1])]).T
    return rows, base
