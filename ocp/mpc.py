"""Linear MPC at the wingbeat rate, with the input and torque limits as constraints.

The problem over a horizon of N wingbeats, on the design model's physical states (ocp.design,
ocp.lqr for the weights), from the estimate s_0 (which holds the previous command v_{-1}):

    minimise   sum_{j<N} (s_j - r)' Q (s_j - r) + v_j' R v_j + (s_N - r)' P (s_N - r)
               + rho sum_j (e_j + e_j^2)
    subject to s_{j+1} = Phi s_j + Gamma v_j
               z_orbit + M v_j inside the control parameters' ranges (vifs_sym.controls),
               the stroke reach amplitude / 2 +- offset <= stroke_max on each wing,
               |u0 + Tv v_j + Tp v_{j-1}| <= margin u_max + e_j at the torque model's phases
               for the first `torque_steps` wingbeats, e_j >= 0

P is the LQR's cost-to-go (so the MPC is the LQR where no limit is active). The torque limit is
softened by the slack e with an exact-penalty weight rho: a start whose previous command already
needs more torque than the limit must still give an answer (the smallest excess), and the result
says how much slack it used instead of failing.

It is stated once with cvxpy (Parameters s_0 and r, DPP), which checks it is a convex QP and
canonicalises it; the canonical data is affine in the parameters, so its maps are taken once at
construction, and in the loop only q, l, u change: OSQP's own `update` and `solve`, warm-started
from the previous wingbeat's solution (cvxpy's per-solve overhead would exceed the solve).
`solve_cvxpy()` solves the same problem through cvxpy, as the reference the tests compare with.
"""

from __future__ import annotations

import time

import cvxpy as cp
import numpy as np
import osqp
import scipy.sparse as sp

from vifs_sym.controls import control_bounds, stroke_extents

from .design import DesignModel
from .lqr import LQR, Controller, Weights, bryson_weights


class MPCError(RuntimeError):
    """The QP solver failed (not: a limit was active; that is what the slack is for)."""


class LinearMPC(Controller):
    name = "mpc"

    def __init__(self, design: DesignModel, horizon: int = 10, weights: Weights | None = None,
                 position: bool = True, input_weight: float = 3.0, torque_steps: int = 3,
                 torque_margin: float = 0.98, slack_weight: float = 1e4,
                 osqp_settings: dict | None = None):
        self.design, self.N = design, horizon
        self.weights = weights or bryson_weights(design, position, input_weight)
        self.idx = design.index(self.weights.states)
        n, m = len(self.idx), len(design.axes)
        A = design.Phi[np.ix_(self.idx, self.idx)]
        B = design.Gamma[self.idx, :]
        Q, R = self.weights.Q, self.weights.R
        P = LQR(design, self.weights).P
        prev = [self.weights.states.index(f"{a}_previous") for a in design.axes]

        self.s0, self.r = cp.Parameter(n, name="s0"), cp.Parameter(n, name="reference")
        S, V = cp.Variable((horizon + 1, n), name="s"), cp.Variable((horizon, m), name="v")
        tq = design.torque
        n_t = min(torque_steps, horizon)
        E = cp.Variable((n_t, 1), nonneg=True, name="slack")
        Md = design.mixer
        lo, hi = control_bounds(design.insect)
        smax = design.insect.limits.stroke_max
        # the stroke reach of z = z_orbit + M v is affine in v: one row per wing and direction
        reach_rows, reach_0 = _stroke_reach_rows(design.z_orbit, Md)
        cons = [S[0] == self.s0]
        cost = 0
        for j in range(horizon):
            cons.append(S[j + 1] == A @ S[j] + B @ V[j])
            z = design.z_orbit + Md @ V[j]
            cons += [z >= lo, z <= hi, reach_0 + reach_rows @ V[j] <= smax]
            cost += cp.quad_form(S[j] - self.r, Q) + cp.quad_form(V[j], R)
            if j < n_t:
                v_prev = S[0][prev] if j == 0 else V[j - 1]
                u = tq.u0 + tq.Tv @ V[j] + tq.Tp @ v_prev
                bound = torque_margin * tq.limit + E[j, 0]
                cons += [u <= bound, -u <= bound]
        cost += cp.quad_form(S[horizon] - self.r, P)
        scale = 1.0 / tq.limit  # the slack in N m: penalise it per unit of the limit
        cost += slack_weight * (cp.sum(E) * scale + cp.sum_squares(E * scale))
        self.problem = cp.Problem(cp.Minimize(cost), cons)
        if not self.problem.is_dpp():
            raise MPCError("the MPC problem is not DPP (parameters must enter affinely)")
        self._V, self._E = V, E
        self._setup(osqp_settings or {})
        self.stats: list[dict] = []
        self.torque_margin = torque_margin

    # --- the QP in OSQP form ---------------------------------------------------------------

    def _data(self, s0, r):
        self.s0.value, self.r.value = s0, r
        data, _, _ = self.problem.get_problem_data(cp.OSQP)
        A = sp.vstack([data["A"], data["F"]]).tocsc()
        l = np.concatenate([data["b"], -np.inf * np.ones(data["G"].shape)])
        u = np.concatenate([data["b"], data["G"]])
        return data, data["P"], data["q"], A, l, u

    def _setup(self, settings: dict):
        n = self.s0.size
        zero = np.zeros(n)
        data, P, q0, A, l0, u0 = self._data(zero, zero)
        # q, l, u are affine in (s0, r): their maps from unit changes of each parameter
        cols_q, cols_b = [], []
        finite = np.isfinite(l0)
        for k in range(2 * n):
            e = np.zeros(2 * n)
            e[k] = 1.0
            _, _, qk, _, lk, uk = self._data(e[:n], e[n:])
            cols_q.append(qk - q0)
            cols_b.append(uk - u0)
            if not np.allclose(lk[~finite], l0[~finite]):
                raise MPCError("an inequality's lower bound moved with the parameters")
        self._q0, self._Gq = q0, np.array(cols_q).T
        self._u0, self._Gb = u0, np.array(cols_b).T
        self._l0, self._eq = l0, finite  # equality rows: l = u
        pp = data["param_prob"]
        self._v_cols = slice(pp.var_id_to_col[self._V.id],
                             pp.var_id_to_col[self._V.id] + self._V.size)
        self._e_cols = slice(pp.var_id_to_col[self._E.id],
                             pp.var_id_to_col[self._E.id] + self._E.size)
        opts = {"warm_starting": True, "polishing": False, "verbose": False,
                "eps_abs": 1e-6, "eps_rel": 1e-6, "max_iter": 4000, **settings}
        self.solver = osqp.OSQP()
        self.solver.setup(P=sp.csc_matrix(sp.triu(P)), q=q0, A=A, l=l0, u=u0, **opts)
        self.n_variables, self.n_constraints = A.shape[1], A.shape[0]

    def _vectors(self, s0, r):
        theta = np.r_[s0, r]
        q = self._q0 + self._Gq @ theta
        u = self._u0 + self._Gb @ theta
        l = np.where(self._eq, u, self._l0)
        return q, l, u

    def step(self, estimate, reference=None):
        s0 = np.asarray(estimate, float)[self.idx]
        r = np.zeros_like(s0) if reference is None else np.asarray(reference, float)[self.idx]
        q, l, u = self._vectors(s0, r)
        t0 = time.perf_counter()
        self.solver.update(q=q, l=l, u=u)
        res = self.solver.solve()
        wall = time.perf_counter() - t0
        status = res.info.status
        if status not in ("solved", "solved inaccurate"):
            raise MPCError(f"OSQP: {status} after {res.info.iter} iterations (the QP has a "
                           "solution for every start, so this is a solver failure)")
        V = res.x[self._v_cols].reshape(self._V.shape, order="F")
        slack = res.x[self._e_cols]
        self.stats.append({"wall_s": wall, "iterations": res.info.iter, "status": status,
                           "slack_Nm": float(np.max(slack)) if slack.size else 0.0})
        return V[0]

    def reset(self):
        self.solver.warm_start(x=np.zeros(self.n_variables), y=np.zeros(self.n_constraints))
        self.stats = []

    def warm_start(self, x=None, y=None):
        self.solver.warm_start(x=x, y=y)

    def solve_cvxpy(self, estimate, reference=None) -> np.ndarray:
        """The same problem solved through cvxpy (the reference for the OSQP path)."""
        self.s0.value = np.asarray(estimate, float)[self.idx]
        self.r.value = (np.zeros(self.s0.size) if reference is None
                        else np.asarray(reference, float)[self.idx])
        self.problem.solve(solver=cp.OSQP, eps_abs=1e-9, eps_rel=1e-9, max_iter=100000)
        return self._V.value[0]


def _stroke_reach_rows(z_orbit, M):
    """(rows, offset): the four stroke reaches of z = z_orbit + M v as offset + rows @ v
    (they are linear in z)."""
    base = stroke_extents(np.asarray(z_orbit, float))
    rows = np.array([stroke_extents(np.asarray(z_orbit, float) + M[:, j]) - base
                     for j in range(M.shape[1])]).T
    return rows, base
