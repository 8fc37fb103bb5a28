"""A maneuver plan on the exact one-wingbeat map: what the plant can fly, near what was planned.

The planner (ocp.maneuver) plans on the wingbeat-averaged model, whose lateral dynamics are not
the plant's (the sign of the differential angle-of-attack effect, the roll mode:
docs/stability.md), and in 8 control parameters the plant's 6 axes do not span; ocp.tracking
projects that plan onto the axes. For climbs, hops and 10 deg turns the projected plan is
close enough to track; a coning turn of 30 deg or more, or the saccade, is not a trajectory of
this plant inside its torque limit, and both trackers lose the vehicle (docs/control.md).

`ExactPlanProblem.solve` takes such a Plan (design coordinates) as the starting guess and as
the reference to stay near, and solves the multiple-shooting problem over the whole plan on
the plant the NMPC predicts with (ocp.nmpc.WingbeatPrediction: the full flapping model flown
through its thorax by the generator, one shooting interval per wingbeat, state xi = body,
wings and the previous command's axes):

    minimise   sum_{j<n} |xi_j - r_j|_Q^2 + |v_j - v_ref,j|_R^2 + |xi_n - r_n|_W^2
                   + rho sum_j (eps_j + eps_j^2)
    subject to xi_0 = the orbit (hover),  xi_{j+1} = (F(x_j, v_j, v_{j-1}), v_j),
               the body state at the planned end (n_plan) and at the last node = r's (hover,
               turned and moved as planned),
               z_orbit + M v_j inside the control parameters' ranges, the rotation timing's
               bound and the stroke reach (the NMPC's),
               sign_i torque_i(v_j, v_{j-1}) <= margin limit + eps_j limit, eps_j >= 0, at
               every phase i of the torque model (ocp.design.TorqueModel.exact, 32 phases x 4
               channels, every wingbeat), each on the side its sample is on,

n = n_plan + hover_beats (hover at the end state after the plan), Q, R Bryson's weights of the
NMPC (the LQR's scales, input weight 3), W heavy on the wings and the previous command at the
last node (the body there is held by equality), so that the hover the trackers take past the
plan starts where the plan ends. The torque rows are soft (the QP is always feasible): the
slack left is what the plan needs beyond margin x limit; a plan is flyable inside the margin
where it is zero, inside the limit where the peak flown torque is (the check below).

Method: Gauss-Newton SQP (the Hessian is the cost's, constant and diagonal), each step one
structured QP (HPIPM with its stage structure, mode "robust": "speed" stopped at its minimum
step on every QP with the end rows) in the scaled deviations from the current trajectory,
globalised by a line search on the exact-penalty merit f + mu |defects|_1 + rho (eps + eps^2)
(mu 1.5 x the QP's largest multiplier of the dynamics and end rows) with a second-order
correction (the Maratos effect stalled the line search near the solution), and a proximal term
and a trust region on the commands that shrink where full steps fail and grow where they are
taken. A continuation in rho: 1e4 first (the iterate becomes a trajectory of the map), then
1e6 from it (the torque comes down to what the plan needs; 1e6 from the start stalled). Stops
at a KKT point (the QP's step without the proximal term below step_tol, defects and end rows
below tol), or where feasible and the merit no longer falls, or at max_iter per stage; the
stats say which. The exact map's values and Jacobians are the NMPC's compiled ones (values in
chunks of its horizon, Jacobians node by node), the torque rows the design's torque model.

Measured (blowfly, 2 shared cores at load ~4-6, docs/control.md): the 5 mm climb in 30
wingbeats converges in 8-9 iterations, ~1-2 s; the 30 deg turn in 45 and the saccade (33 mm,
90 deg) in 80 run their 2 x 150 iterations, 2-4 min (QP ~60 %, the map and torque rows ~20 %),
ending feasible (defects < 1e-4 Bryson units) without the KKT test met.

Checks (`check_plan`, tests/test_exact_plan.py): the plan's commands flown open loop from the
orbit, wingbeat after wingbeat (no shooting: the defects and the plant's instability, |mu| =
1.05 a wingbeat, accumulate), through the exact map and, independently, through the plant's
own Simulator (vifs_sym.integrators: the compiled wingbeat of the closed loop), give the end
state flown against the planned end and the peak commanded torque over every integration step
against the limit.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from vifs_sym.body import BODY

from .design import DesignModel
from .maneuver import GROUPS
from .nmpc import MappedFunction, NonlinearMPC
from .tracking import Plan

PLAN_MODELS = ("averaged", "exact")


def sqp_outcome(converged: bool, stationary: bool) -> str:
    """How the SQP ended, in a word (ExactPlanStats' flags)."""
    return "converged" if converged else "stationary" if stationary else "NOT converged"


@dataclass
class ExactPlanStats:
    """How the SQP went: iterations, wall time and where it went, what it reached."""

    iterations: int = 0
    converged: bool = False  # a KKT point: the QP's step without the proximal term ~0
    stationary: bool = False  # feasible, and the merit no longer falls
    wall_s: float = 0.0
    model_s: float = 0.0  # the exact map's values and Jacobians, the torque rows
    qp_s: float = 0.0
    qp_iterations: int = 0
    qp_failures: int = 0
    defect_max: float = math.nan  # scaled (Bryson units)
    end_max: float = math.nan  # the end rows' mismatch, scaled
    slack_max: float = math.nan  # the torque beyond margin x limit, fraction of the limit
    history: list[dict] = field(default_factory=list)

    @property
    def outcome(self) -> str:
        return sqp_outcome(self.converged, self.stationary)

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("iterations", "converged", "stationary",
                                              "wall_s", "model_s",
                                              "qp_s", "qp_iterations", "qp_failures",
                                              "defect_max", "end_max", "slack_max")}


class ExactPlanProblem:
    """The multiple-shooting plan problem of the module docstring, for one design and one
    number of wingbeats n (its QP's structure is made once per n and kept)."""

    def __init__(self, design: DesignModel, input_weight: float = 3.0,
                 torque_margin: float = 0.95, slack_weights=(1e4, 1e6),
                 max_step: float = 10.0, compiled: bool = True, nmpc: NonlinearMPC | None = None):
        """input_weight: the weights' (Bryson's, the NMPC's default); torque_margin: the torque
        rows' bound, a fraction of the limit; slack_weights: the continuation's weights of the
        torque slack (each stage from the previous one's iterate); max_step: the commands'
        trust region, in axis scales."""
        if not 0 < torque_margin <= 1:
            raise ValueError(f"torque_margin = {torque_margin}; expected a fraction of the "
                             "limit in (0, 1]")
        if not slack_weights or min(slack_weights) <= 0:
            raise ValueError(f"slack_weights = {slack_weights!r}; expected positive weights")
        # the NMPC that tracks the plan holds every piece this problem shares with it: the
        # exact map, the weights and scales, the command ranges, the rotation-timing bound and
        # the stroke reach (a horizon of 5, cheap to build, its compiled Functions cached)
        self.nmpc = nmpc or NonlinearMPC(design, horizon=5, input_weight=input_weight,
                                         compiled=compiled, jacobian_nodes=1)
        self.design = design
        nm = self.nmpc
        self.predictor = nm.predictor
        self.ns, self.na, self.nx = nm.ns, nm.na, nm.nx
        self.Ds, self.Dv = nm.Ds, nm.Dv
        self.Q, self.R = np.diag(nm.Q).copy(), np.diag(nm.R).copy()
        if not (np.allclose(nm.Q, np.diag(self.Q)) and np.allclose(nm.R, np.diag(self.R))):
            raise ValueError("the exact plan takes diagonal weights (Bryson's)")
        self.torque_margin, self.max_step = torque_margin, max_step
        self.slack_weights = tuple(float(w) for w in slack_weights)
        self.body = [nm.xi_names.index(n) for n in BODY.names]
        self.rest = [i for i in range(self.ns) if i not in self.body]
        tq = design.torque
        self.limit = tq.limit
        na = self.na
        v, vp = ca.SX.sym("v", na), ca.SX.sym("vp", na)
        u = tq.exact(v, vp)
        self.n_t = int(u.numel())
        fn = ca.Function(f"exact_plan_torque_{design.insect.name}_{tq.n_phase}", [v, vp],
                         [u, ca.densify(ca.jacobian(u, v)), ca.densify(ca.jacobian(u, vp))])
        self.chunk = nm.N  # the predictor's mapped values take the NMPC's horizon of rows
        self._torque = MappedFunction(fn.map(self.chunk), compiled)
        self._qp = {}

    # --- evaluation in chunks of the mapped Functions' size --------------------------------

    def _rows(self, n):
        """The chunks of node indices the mapped calls take: (rows, how many are real)."""
        C = self.chunk
        for a in range(0, n, C):
            yield np.minimum(np.arange(a, a + C), n - 1), slice(a, min(a + C, n))

    def values(self, Xb, Vb) -> np.ndarray:
        """(n, nx): the exact map from each node (xi_j, v_j), n = len(Vb)."""
        nx, n = self.nx, len(Vb)
        out = np.zeros((n, nx))
        for idx, part in self._rows(n):
            out[part] = self.predictor.values(Xb[idx, :nx], Vb[idx], Xb[idx, nx:])[
                :part.stop - part.start]
        return out

    def jacobians(self, Xb, Vb):
        """(Jx, Jv, Jp) of the exact map at each node, as WingbeatPrediction.jacobians."""
        pr, nx, n = self.predictor, self.nx, len(Vb)
        Jx, Jv, Jp = (np.zeros((n, nx, nx)), np.zeros((n, nx, self.na)),
                      np.zeros((n, nx, self.na)))
        nj = pr.jacobian_nodes
        for a in range(0, n, nj):
            idx = np.minimum(np.arange(a, a + nj), n - 1)
            m = min(nj, n - a)
            jx, jv, jp = pr.jacobians(Xb[idx, :nx], Vb[idx], Xb[idx, nx:])
            Jx[a:a + m], Jv[a:a + m], Jp[a:a + m] = jx[:m], jv[:m], jp[:m]
        return Jx, Jv, Jp

    def torques(self, Vb, VP):
        """(T (n, n_t), Tv (n, n_t, na), Tp (n, n_t, na)) in N m: the torque model's samples
        of each wingbeat's command (v_j, v_{j-1}) and their Jacobians."""
        n, na, nt, C = len(Vb), self.na, self.n_t, self.chunk
        T, Tv, Tp = np.zeros((n, nt)), np.zeros((n, nt, na)), np.zeros((n, nt, na))
        for idx, part in self._rows(n):
            u, jv, jp = self._torque(Vb[idx], VP[idx])
            m = part.stop - part.start
            T[part] = u[:m]
            # the mapped Jacobians side by side, column-major: (C na, nt)
            Tv[part] = jv.reshape(C, na, nt).transpose(0, 2, 1)[:m]
            Tp[part] = jp.reshape(C, na, nt).transpose(0, 2, 1)[:m]
        return T, Tv, Tp

    # --- the QP's structure ----------------------------------------------------------------

    def _structure(self, n: int):
        if n in self._qp:
            return self._qp[n]
        ns, na, nx, nt = self.ns, self.na, self.nx, self.n_t
        nu, ng = na + 1, 12 + nt
        xo = np.array([j * (ns + nu) for j in range(n + 1)])
        uo = xo[:n] + ns
        go = np.array([j * (ns + ng) for j in range(n)])
        co = go + ns
        n_var, n_con = n * (ns + nu) + ns, n * (ns + ng)
        blocks = []  # (rows (n, r), cols (n, c)): the dense blocks of A, stage by stage

        def block(r0, rr, c0, cc):
            R = r0[:, None, None] + np.asarray(rr)[None, :, None]
            C = c0[:, None, None] + np.asarray(cc)[None, None, :]
            R, C = np.broadcast_arrays(R, C)
            blocks.append((R, C))

        ix, ia, it = np.arange(nx), np.arange(na), np.arange(nt)
        block(go, ix, xo[:n], ix)  # 0: Jx
        block(go, ix, xo[:n] + nx, ia)  # 1: Jp
        block(go, ix, uo, ia)  # 2: Jv
        block(go + nx, ia, uo, ia)  # 3: previous <- v (its diagonal used)
        block(go, np.arange(ns), xo[1:], np.arange(ns))  # 4: -I (its diagonal used)
        block(co, np.arange(8), uo, ia)  # 5: ranges
        block(co + 8, np.arange(4), uo, ia)  # 6: stroke reach
        block(co + 12, it, uo, ia)  # 7: torque, on v
        block(co + 12, it, xo[:n] + nx, ia)  # 8: torque, on the previous command
        block(co + 12, it, uo + na, [0])  # 9: slack
        diag = {3, 4}  # of these blocks only the diagonal is a nonzero
        rows, cols = [], []
        for b, (R, C) in enumerate(blocks):
            if b in diag:
                d = np.arange(R.shape[1])
                R, C = R[:, d, d], C[:, d, d]
            rows.append(R.ravel())
            cols.append(C.ravel())
        rows, cols = np.concatenate(rows), np.concatenate(cols)
        order = np.lexsort((rows, cols))  # CasADi's column-major nonzero order
        sp = ca.Sparsity.triplet(n_con, n_var, rows[order].tolist(), cols[order].tolist())
        # the Hessian: constant and diagonal (scaled variables)
        h = np.zeros(n_var)
        for j in range(n):
            h[xo[j]:xo[j] + ns] = 2 * self.Ds ** 2 * self.Q
            h[uo[j]:uo[j] + na] = 2 * self.Dv ** 2 * self.R
            h[uo[j] + na] = 2 * self.slack_weights[0]  # (set per stage in solve)
        h[xo[n]:xo[n] + ns] = 2 * self._terminal_weight()
        H = ca.DM(ca.Sparsity.diag(n_var), h)
        opts = dict(self.nmpc.qp_options)
        opts.update({"N": n, "nx": [ns] * (n + 1), "nu": [nu] * n + [0],
                     "ng": [ng] * n + [0]})
        # mode "speed" (the NMPC's) ended every QP with the end rows at its minimum step
        opts["hpipm"] = {**opts["hpipm"], "iter_max": 200, "mode": "robust"}
        solver = ca.conic(f"exact_plan_qp_{n}", "hpipm",
                          {"h": H.sparsity(), "a": sp}, opts)
        s = {"n": n, "xo": xo, "uo": uo, "go": go, "co": co, "n_var": n_var, "n_con": n_con,
             "order": order, "sp": sp, "H": H, "h": h, "solver": solver, "nu": nu, "ng": ng}
        self._qp[n] = s
        return s

    def _terminal_weight(self) -> np.ndarray:
        """Scaled weight of the last node's state beyond the body (held by equality): the wings
        and the previous command, 1e4 per typical size squared, so that the plan ends near
        the orbit's wings and a zero command, the hover the trackers take past its end
        (Plan.state). With 1 the turns ended 2-4 deg of command and ~0.1 of the wings' rate
        scale away from it, and the LQR's hover after the 80-wingbeat saccade turned 1.7 deg
        off the heading from that jump."""
        w = np.zeros(self.ns)
        w[self.rest] = 1e4
        return w

    # --- the merit ---------------------------------------------------------------------------

    def _pieces(self, Xb, Vb, r, v_ref, F=None, T=None):
        """cost, scaled defects (n, ns), the torque excess eps (n,) of a trajectory."""
        nx = self.nx
        if F is None:
            F = self.values(Xb, Vb)
        if T is None:
            T = self.torques(Vb, Xb[:-1, nx:])[0]
        e = (Xb - r) / self.Ds
        u = (Vb - v_ref) / self.Dv
        cost = float(np.sum(self.Ds ** 2 * self.Q * e[:-1] ** 2)
                     + np.sum(self.Dv ** 2 * self.R * u ** 2)
                     + np.sum(self._terminal_weight() * e[-1] ** 2))
        defects = (np.c_[F, Vb] - Xb[1:]) / self.Ds
        eps = np.maximum(0.0, np.max(np.abs(T), axis=1) / self.limit - self.torque_margin)
        return cost, defects, eps

    def _merit(self, cost, defects, end, eps, mu, rho):
        return cost + mu * (np.sum(np.abs(defects)) + np.sum(np.abs(end))) \
            + rho * float(np.sum(eps + eps ** 2))

    # --- the SQP ----------------------------------------------------------------------------

    def _ends(self, n_plan: int, n: int) -> list[tuple[int, list[int]]]:
        """The nodes held by equality and which of xi: the body at the planned end and at the
        last node. (All of xi at the last node, the wings on the orbit and the previous
        command zero, made every QP of the 5 mm climb fail: the wings are held by the
        terminal weight instead.)"""
        return [(j, self.body) for j in sorted({n_plan, n})]

    def _end_rows(self, X, r, ends) -> np.ndarray:
        return np.concatenate([(r[j, i] - X[j, i]) / self.Ds[i] for j, i in ends])

    def _trial(self, X, V, r, v_ref, ends, mu, rho):
        """(merit, pieces) of a trajectory; merit inf where the map is not finite."""
        F = self.values(X, V)
        T = self.torques(V, X[:-1, self.nx:])[0]
        if not (np.all(np.isfinite(F)) and np.all(np.isfinite(T))):
            return math.inf, None
        cost, defects, eps = self._pieces(X, V, r, v_ref, F, T)
        end = self._end_rows(X, r, ends)
        return self._merit(cost, defects, end, eps, mu, rho), (F, T, cost, defects, end, eps)

    def solve(self, plan: Plan, hover_beats: int = 3, max_iter: int = 150,
              tol: float = 1e-7, step_tol: float = 1e-5, stall_beats: int = 8,
              stall_tol: float = 1e-7, progress=None) -> ExactPlan:
        """The exact plan near `plan` (an ocp.tracking.Plan of this design, e.g. the averaged
        planner's projected onto the axes): n = plan.n_beats + hover_beats wingbeats. tol: on
        the defects and the end rows (scaled: Bryson units), step_tol: on the QP's largest
        step of a command (axis scales) without the proximal term (converged); or stopped
        where feasible to tol and the merit fell by less than stall_tol (relative) over
        stall_beats iterations (stationary). Returns the last iterate
        whether converged or not (its stats say which)."""
        if hover_beats < 0:
            raise ValueError(f"hover_beats = {hover_beats}; expected >= 0 wingbeats")
        t_start = time.perf_counter()
        nm, d = self.nmpc, self.design
        ns, na, nx = self.ns, self.na, self.nx
        n_plan = plan.n_beats
        n = n_plan + hover_beats
        S = self._structure(n)
        xo, uo, go, co = S["xo"], S["uo"], S["go"], S["co"]
        idx = nm.xi_idx
        r = nm.xi_orbit + plan.states_over(0, n + 1)[:, idx]
        v_ref = plan.commands_over(0, n)
        ends = self._ends(n_plan, n)
        # the guess: the reference's states and commands (multiple shooting: defects allowed),
        # the commands inside their ranges
        Xb, Vb = r.copy(), nm._inside(v_ref)
        Xb[0] = nm.xi_orbit
        Xb[1:, nx:] = Vb
        Ds, Dv, Dx, Dp = self.Ds, self.Dv, self.Ds[:nx], self.Ds[nx:]
        lim, nt = self.limit, self.n_t
        mixer, reach_rows = d.mixer, nm.reach_rows
        const = {3: np.broadcast_to(Dv / Dp, (n, na)), 4: -np.ones((n, ns)),
                 5: np.broadcast_to(mixer * Dv[None, :], (n, 8, na)),
                 6: np.broadcast_to(reach_rows * Dv[None, :], (n, 4, na)),
                 9: -np.ones((n, nt, 1))}
        gap_rows = np.concatenate([np.arange(gj, gj + ns) for gj in go])
        end_cols = np.concatenate([xo[j] + np.array(i) for j, i in ends])
        slack_cols = uo + na
        torque_rows = np.concatenate([np.arange(cj + 12, cj + 12 + nt) for cj in co])
        st = ExactPlanStats()
        cur = self._trial(Xb, Vb, r, v_ref, ends, 1.0, self.slack_weights[0])[1]
        if cur is None:
            raise ValueError("the plan's states and commands leave the exact map's domain")

        def set_rows(qd, defects_rhs, torque, sign):
            """The rows that change within an iteration: the defects and the torques."""
            qd["lba"][gap_rows] = qd["uba"][gap_rows] = -defects_rhs.ravel()
            for j in range(n):
                t = co[j] + 12
                qd["uba"][t:t + nt] = self.torque_margin - sign[j] * torque[j] / lim

        def qp(qd):
            t1 = time.perf_counter()
            sol = S["solver"](**qd)
            st.qp_s += time.perf_counter() - t1
            qs = S["solver"].stats()
            st.qp_iterations += int(qs.get("iter_count", 0))
            st.qp_failures += 0 if qs.get("success", False) else 1
            w = sol["x"].full().ravel()
            dX = np.array([w[xo[j]:xo[j] + ns] for j in range(n + 1)]) * Ds
            dV = np.array([w[uo[j]:uo[j] + na] for j in range(n)]) * Dv
            return w, dX, dV, sol

        for rho in self.slack_weights:
            # each slack weight from the previous one's iterate (a continuation: the first,
            # low, weight lets the iterate become a trajectory of the map first; the higher
            # ones then take the torque down to what the plan needs)
            mu, radius, prox, phis = 1.0, self.max_step, 0.0, []
            h0 = S["h"].copy()
            h0[slack_cols] = 2 * rho
            st.converged = st.stationary = False
            for it in range(1, max_iter + 1):
                F, T, cost, defects, end, eps = cur
                t0 = time.perf_counter()
                Jx, Jv, Jp = self.jacobians(Xb, Vb)
                T, Tv, Tp = self.torques(Vb, Xb[:-1, nx:])
                st.model_s += time.perf_counter() - t0
                # each torque row on the side its sample is on now: the other side is the
                # limit's full width away (one-sided rows halve the QP's time; the exact check
                # and the merit take both signs)
                sign = np.where(T >= 0, 1.0, -1.0)
                sg = sign[:, :, None] / lim
                vals = [Jx * Dx[None, None, :] / Dx[None, :, None],
                        Jp * Dp[None, None, :] / Dx[None, :, None],
                        Jv * Dv[None, None, :] / Dx[None, :, None],
                        const[3], const[4], const[5], const[6],
                        sg * Tv * Dv[None, None, :], sg * Tp * Dp[None, None, :], const[9]]
                a = ca.DM(S["sp"], np.concatenate([np.ravel(x) for x in vals])[S["order"]])
                lba, uba = np.zeros(S["n_con"]), np.zeros(S["n_con"])
                lbx, ubx = np.full(S["n_var"], -np.inf), np.full(S["n_var"], np.inf)
                g = np.zeros(S["n_var"])
                z_bar = d.z_orbit + Vb @ mixer.T
                reach = nm.reach_0 + Vb @ reach_rows.T
                for j in range(n):
                    cj, uj, xj = co[j], uo[j], xo[j]
                    lba[cj:cj + 8], uba[cj:cj + 8] = nm.lo - z_bar[j], nm.hi - z_bar[j]
                    lba[cj + 8:cj + 12], uba[cj + 8:cj + 12] = -np.inf, nm.smax - reach[j]
                    lbx[uj:uj + na], ubx[uj:uj + na] = -radius, radius
                    g[xj:xj + ns] = 2 * Ds * self.Q * (Xb[j] - r[j])
                    g[uj:uj + na] = 2 * Dv * self.R * (Vb[j] - v_ref[j])
                lba[torque_rows] = -np.inf
                lbx[slack_cols], g[slack_cols] = 0.0, rho
                g[xo[n]:xo[n] + ns] = 2 * self._terminal_weight() * (Xb[n] - r[n]) / Ds
                lbx[:ns] = ubx[:ns] = 0.0  # xi_0: the orbit
                lbx[end_cols] = ubx[end_cols] = end  # the body at the planned end

                hk = h0 + prox
                hk[slack_cols] = h0[slack_cols]
                qd = {"h": ca.DM(S["H"].sparsity(), hk), "g": g, "a": a, "lba": lba,
                      "uba": uba, "lbx": lbx, "ubx": ubx}

                set_rows(qd, defects, T, sign)
                failures = st.qp_failures
                w, dX, dV, sol = qp(qd)
                if st.qp_failures == failures:  # (an unfinished QP's multipliers are not used)
                    lam = np.r_[np.abs(sol["lam_a"].full().ravel())[gap_rows],
                                np.abs(sol["lam_x"].full().ravel())[end_cols]]
                    mu = max(mu, 1.5 * float(lam.max()))
                # the merit's decrease the QP predicts (its linearised constraints met; the
                # QP's objective holds the slack's price, rho (eps + eps^2), in full)
                phi0 = self._merit(cost, defects, end, eps, mu, rho)
                m_dec = max(phi0 - (cost + 0.5 * float(w @ (h0 * w)) + float(g @ w)), 0.0)
                qp_step = float(np.max(np.abs(dV / Dv)))
                phi, new = self._trial(Xb + dX, Vb + dV, r, v_ref, ends, mu, rho)
                alpha, how = 1.0, "full"
                if phi > phi0 - 1e-4 * m_dec and new is not None:
                    # a second-order correction (the Maratos effect of the exact penalty: a
                    # full step near the solution raises the defects at second order): the
                    # same QP with the defects and torques of the trial point, less the step's
                    # linear part
                    Tn = new[1]
                    lin_t = (np.einsum("jtk,jk->jt", Tv, dV)
                             + np.einsum("jtk,jk->jt", Tp, dX[:-1, nx:]))
                    set_rows(qd, defects + new[3], Tn - lin_t, sign)
                    _, dXc, dVc, _ = qp(qd)
                    phi, new = self._trial(Xb + dXc, Vb + dVc, r, v_ref, ends, mu, rho)
                    if phi <= phi0 - 1e-4 * m_dec:
                        dX, dV, how = dXc, dVc, "corrected"
                if how == "full" and phi > phi0 - 1e-4 * m_dec:
                    alpha, how = 0.5, "backtracked"
                    while alpha >= 1e-4:
                        phi, new = self._trial(Xb + alpha * dX, Vb + alpha * dV, r, v_ref,
                                               ends, mu, rho)
                        if phi <= phi0 - 1e-4 * alpha * m_dec:
                            break
                        alpha *= 0.5
                if new is None:  # not finite anywhere along the step: stay, damped more
                    alpha, how = 0.0, "rejected"
                else:  # (the smallest step tried where none decreased the merit)
                    Xb, Vb, cur = Xb + alpha * dX, Vb + alpha * dV, new
                probe = prox == 0.0
                # the proximal term and the trust region: smaller where full steps are taken
                if how in ("full", "corrected"):
                    prox = prox / 10 if prox > 1e-2 else 0.0
                    radius = min(self.max_step, 2 * radius)
                else:
                    prox = max(1.0, 10 * prox)
                    radius = max(0.05, 2 * alpha * radius)
                st.iterations += 1
                st.defect_max = float(np.max(np.abs(cur[3])))
                st.end_max = float(np.max(np.abs(cur[4]), initial=0.0))
                st.slack_max = float(np.max(cur[5]))
                st.history.append({"iteration": it, "slack_weight": rho, "cost": cur[2],
                                   "defect_max": st.defect_max, "end_max": st.end_max,
                                   "slack_max": st.slack_max, "alpha": alpha, "step": how,
                                   "qp_step": qp_step, "mu": mu, "prox": prox,
                                   "radius": radius})
                if progress is not None:
                    progress(st.history[-1])
                feasible = st.defect_max < tol and st.end_max < tol
                phis.append(self._merit(cur[2], cur[3], cur[4], cur[5], mu, rho))
                if feasible and len(phis) > stall_beats and \
                        phis[-stall_beats - 1] - phis[-1] <= stall_tol * abs(phis[-1]):
                    # feasible and the merit no longer falls: stationary in practice (where
                    # the torque rows are active the line search takes ever smaller steps)
                    st.stationary = True
                    break
                if feasible and qp_step < step_tol:
                    if probe:  # a QP step without the proximal term, as small: KKT
                        st.converged = True
                        break
                    prox = 0.0
        st.wall_s = time.perf_counter() - t_start
        s = np.zeros((n + 1, len(d.states)))
        s[:, idx] = Xb - nm.xi_orbit
        return ExactPlan(s=s, v=Vb.copy(), states=list(d.states), kind=plan.kind,
                         offset=plan.offset, model="exact", n_plan=n_plan,
                         torque_margin=self.torque_margin, stats=st, reference=plan)


def _body_error(x, target) -> dict:
    """The body state x against the target, per block of the maneuvers' reports
    (ocp.maneuver.GROUPS: position m, attitude rad, velocity m/s, rate rad/s), each the
    largest component."""
    e = np.asarray(x, float) - np.asarray(target, float)
    return {f"{g}_{unit}": float(np.max(np.abs(BODY.get(e, block))))
            for block, (g, unit) in GROUPS.items()}


def check_plan(design: DesignModel, plan: Plan, n_plan: int | None = None,
               problem: ExactPlanProblem | None = None, simulator=None) -> dict:
    """A plan's commands flown open loop from the orbit, outside the optimiser: wingbeat after
    wingbeat through the exact map (problem: an ExactPlanProblem, whose map it is; the plan's
    states are not used but to compare with) and through the plant's own Simulator
    (vifs_sym.integrators, the compiled wingbeat of the closed loop: another code path), each
    compared with the plan's states at the planned end (n_plan, default the last node) and at
    the last node, and the peak commanded torque over every integration step against the limit
    (the Simulator's). Returns the figures (SI; errors: the largest component of each block)."""
    from vifs_sym.generator import TORQUE_COMMAND, CommandedModel
    from vifs_sym.integrators import Simulator

    n = plan.n_beats
    n_plan = n if n_plan is None else n_plan
    bare = CommandedModel(design.insect, design.model.controls.u_base)
    names = list(bare.state.names)
    idx = design.index(names)
    st = design.model.state
    x0 = design.x_orbit[[st.index(m) for m in names]]
    target = x0 + plan.s[:, idx]  # the plan's states, absolute
    body = [names.index(m) for m in BODY.names]
    out = {"n_beats": n, "n_plan": n_plan}
    if problem is not None:
        x, vp = x0.copy(), np.zeros(len(design.axes))
        xs = [x]
        for k in range(n):
            x = problem.values(np.r_[x, vp][None, :], plan.v[k][None, :])[0]
            vp = plan.v[k]
            xs.append(x)
        out["map"] = {"end": _body_error(xs[n_plan][body], target[n_plan, body]),
                      "last": _body_error(xs[n][body], target[n, body])}
    sim = simulator or Simulator(bare, design.steps_per_beat)
    cols = [bare.output.index(c) for c in TORQUE_COMMAND]
    T = design.period
    x, z_prev, peak, clipped = x0.copy(), design.z_orbit.copy(), 0.0, 0
    xs = [x]
    for k in range(n):
        z, c = design.feasible_command(plan.v[k])
        clipped += int(c)
        x = sim.step(x, bare.command(z, z_prev, k * T), t0=k * T, check=True)
        peak = max(peak, float(np.abs(sim.beat_outputs[:, cols]).max()))
        z_prev = z
        xs.append(x)
    out["simulator"] = {"end": _body_error(xs[n_plan][body], target[n_plan, body]),
                        "last": _body_error(xs[n][body], target[n, body]),
                        "peak_torque_Nm": peak, "torque_limit_Nm": design.torque.limit,
                        "commands_clipped": clipped}
    out["definition"] = ("the plan's commands flown open loop from the orbit through the exact "
                         "map (map) and the plant's Simulator (simulator); errors against the "
                         "plan's states at the planned end (end) and at the last node (last), "
                         "largest component per block; the peak commanded torque over every "
                         "integration step")
    return out


@dataclass
class ExactPlan(Plan):
    """A Plan (ocp.tracking) solved on the exact one-wingbeat map by ExactPlanProblem (module
    docstring): the plan's n_plan wingbeats, then hover_beats of hover at its end, every
    wingbeat a command the plant's 6 axes take. stats: the SQP's; reference: the Plan it was
    solved near (the averaged planner's, projected); check: ExactPlanProblem.check's figures
    where it was run."""

    n_plan: int = 0
    torque_margin: float = 0.95  # the torque rows' bound, a fraction of the limit
    stats: ExactPlanStats | None = None
    reference: Plan | None = field(default=None, repr=False)

    def to_dict(self) -> dict:
        out = super().to_dict()
        out.update({"n_plan": self.n_plan, "torque_margin": self.torque_margin,
                    "solve": None if self.stats is None else self.stats.to_dict()})
        return out


__all__ = ["PLAN_MODELS", "ExactPlan", "ExactPlanProblem", "ExactPlanStats", "check_plan",
           "sqp_outcome"]
