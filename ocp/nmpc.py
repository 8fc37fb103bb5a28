"""Nonlinear MPC at the wingbeat rate: a real-time iteration on multiple shooting.

Behind the same interface as ocp.lqr.LQR and ocp.mpc.LinearMPC (`step(estimate)` once per
wingbeat, `reset()`), on the plant the design model linearises (ocp.design): the full flapping
model flown through its actuators by the wing-trajectory generator, state xi = (body and wing
states, the previous command's axes v_{k-1}), since the generator blends from the previous
command. One shooting interval per wingbeat, N of them:

    minimise   sum_{j<N} |xi_j - r_j|_Q^2 + |v_j - v_ref,j|_R^2 + |xi_N - r_N|_P^2
                   + rho sum_j (eps_j + eps_j^2 / rho)
    subject to xi_0 = the estimate,  xi_{j+1} = (F(x_j, v_j, v_{j-1}), v_j),
               z_orbit + M v_j inside the control parameters' ranges and the stroke reach,
               |torque(v_j, v_{j-1})| <= margin u_max + eps_j at the torque model's phases for
               the first `torque_steps` wingbeats (default the whole horizon), eps_j >= 0,

Q, R by Bryson's rule and P the LQR's cost-to-go (ocp.lqr, the same weights), r_j, v_ref,j a
planned maneuver (ocp.tracking.Plan; past its end, hover at its end state) or hover at the orbit.
Each wingbeat does one Gauss-Newton SQP step (the real-time iteration): the previous solution
shifted by one wingbeat is the linearisation trajectory (its first node the new estimate), the
map's values at the N nodes and its Jacobians at the first ones (jacobian_nodes; the others
shifted with their nodes) come from mapped, compiled calls, the QP in the
deviations from that trajectory is solved once by HPIPM (a Riccati-based interior-point method
that takes the stage structure: no condensing, so the open-loop unstable map over the horizon
does not enter its conditioning, where the linear MPC had to pre-stabilise for OSQP), and the
trajectory is moved by the full step. Where the linearisation is at the periodic orbit and no
constraint is active the QP is the LQR's problem over the horizon: with the terminal cost P its
first command is the LQR's (tests/test_nmpc.py checks it).

The step is split as the real-time iteration intends, and timed so (stats: preparation_s,
feedback_s): the preparation, from the shifted trajectory alone, evaluates the map at the nodes
after the first, their Jacobians and torque rows, and assembles the whole QP (A's ~7000
nonzeros by one gather from index maps fixed at construction, into NumPy arrays bound once to a
FunctionBuffer of the conic: no DM conversions); the feedback phase, from the estimate to the
command, linearises the first node at the estimate (its value, Jacobians and torque rows, into
the QP's data in place), solves the QP and checks the first command's exact torque. The first
node is linearised at the estimate itself rather than at the shifted trajectory with the
estimate as its deviation (the usual initial-value embedding): that left the first wingbeat's
linearisation error uncorrected, and the 5 + 5 deg start no longer recovered in 0.3 s (293 ms
before). The flights are those of the unsplit step to the last bit (checked on the three
prediction models' closed loops), which matters: the RTI's closed loop amplifies a last-bit
difference about tenfold a wingbeat.

The torque limit: the generator's commanded torque at the torque model's phases
(ocp.design.TorqueModel.exact, LinearMPC's rows), linearised at each shooting node of
the whole horizon, softened by an exact-penalty slack (rho = 1e6 per unit of the limit), and,
as LinearMPC does, the first command's exact torque is checked after the QP; over
torque_target x limit the QP is solved again with the torque rows' bound lowered by the excess
(at most max_torque_rounds solves). Each of these was measured necessary from a 10 + 10 deg
truth start (tests/test_nmpc.py): with LinearMPC's 2 wingbeats of rows and its price (1e4) the
flown torque reached 12-24 uN m: the slack's price was below the tracking cost's multipliers,
and a command inside the limit left the next one outside.
Later commands are also held in a trust region of max_step axis scales around the shifted
guess, and the rotation timing within max_rotation_timing of the orbit's (as the planner).

Prediction models (`prediction=`):
- "wingbeat": the exact one-wingbeat map of the design plant (vifs_sym.integrators'
  integrator: the same RK4 steps, the nominal vehicle), and its Jacobians by the chain rule
  through the steps (each step's SX Jacobian, J_{i+1} = A_i J_i + B_i, a mapaccum), compiled
  (vifs_sym.cache.compile_function, -O1 for this CPU type without fused multiply-adds: -O3 was
  no faster, at many times the compile time) and mapped over the nodes: one call. Right
  laterally by construction.
- "averaged": the wingbeat-averaged model (vifs_sym.averaging.AveragedModel, n_phase phases, the
  prescribed kinematics of the trim; its input z_trim + M v) for the body rows of the Jacobians,
  its one-wingbeat flow by RK4 over `averaged_steps` steps at the averaged state (the phase-0
  state less the orbit's offset from the trim, ocp.tracking); the wing rows from the exact map
  at the orbit (the averaged model has no wings; the design model's averaged kind does the same).
  correct=True (default): the map's values at the nodes are the exact map's, so the QP's
  prediction is exact along the shooting trajectory and only its sensitivities are the averaged
  model's (a corrected averaged prediction; the iterates converge to trajectories of the exact
  map). correct=False: the averaged model alone (its lateral modes are wrong: docs/stability.md).
The averaged model is built through `averaged_model` so that a faster one can be given.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from vifs_sym.averaging import AveragedModel
from vifs_sym.body import BODY
from vifs_sym.cache import compile_function, native_flags
from vifs_sym.controls import ControlMap, control_bounds, control_layout
from vifs_sym.generator import CommandedModel
from vifs_sym.integrators import bind_buffer, explicit_rk_step

from .design import PREVIOUS, DesignModel
from .lqr import AXIS_SCALES, LQR, Controller, Weights, bryson_weights, state_scales
from .mpc import phase_rows, stroke_reach_rows

PREDICTIONS = ("wingbeat", "averaged")
QP_SOLVERS = ("hpipm",)


class MappedFunction:
    """A compiled Function of N columns of inputs called through a buffer bound once to NumPy
    arrays: inputs (N, n_i) C-order arrays (CasADi's column-major (n_i, N)), outputs likewise.
    cpu: compiled for this machine's CPU type (vifs_sym.cache.native_flags), else plain -O1."""

    def __init__(self, fn: ca.Function, compiled: bool, cpu: bool = False):
        flags = native_flags() if cpu else ("-O1",)
        self.fn = compile_function(fn, flags) if compiled else fn
        self.args = [np.zeros((fn.size2_in(i), fn.size1_in(i))) for i in range(fn.n_in())]
        self.res = [np.zeros((fn.size2_out(i), fn.size1_out(i))) for i in range(fn.n_out())]
        self._buf, self._eval = bind_buffer(self.fn, self.args, self.res)

    def __call__(self, *inputs):
        for a, x in zip(self.args, inputs, strict=True):
            a[...] = x
        self._eval()
        return self.res


class WingbeatPrediction:
    """The exact one-wingbeat map of the design plant without its sensors (they never act on
    the body) at N nodes: (x, v, v_prev) -> x(T), and the Jacobians d x(T) / d (x, v, v_prev)."""

    kind = "wingbeat"

    def __init__(self, design: DesignModel, horizon: int, compiled: bool = True,
                 method: str = "rk4", jacobian_nodes: int | None = None):
        ins = design.insect
        self.model = bare = CommandedModel(ins, design.model.controls.u_base)
        self.names = list(bare.state.names)
        nx, na, S = bare.nx, len(design.axes), design.steps_per_beat
        self.nx, self.na = nx, na
        self.jacobian_nodes = nj = horizon if jacobian_nodes is None else jacobian_nodes
        step = explicit_rk_step(bare.dynamics, method)
        x, v, vp, t = ca.SX.sym("x", nx), ca.SX.sym("v", na), ca.SX.sym("vp", na), ca.SX.sym("t")
        J = ca.SX.sym("J", nx, nx + 2 * na)
        h = 1.0 / (ins.kinematics.frequency * S)
        M, z0 = ca.DM(design.mixer), ca.DM(design.z_orbit)
        u = ca.vertcat(z0 + M @ v, z0 + M @ vp, 0)  # the wingbeat starts at t = 0
        xn = step(x, u, bare.p0, t, h)
        # one step and its Jacobian carried along: J_{i+1} = A_i J_i + [0, B_i]
        A, B = ca.jacobian(xn, x), ca.jacobian(xn, ca.vertcat(v, vp))
        chain = ca.Function("nmpc_step_jac", [x, J, v, vp, t],
                            [xn, A @ J + ca.horzcat(ca.SX.zeros(nx, nx), B)])
        value = ca.Function("nmpc_step", [x, v, vp, t], [xn])
        times = h * ca.DM(np.arange(S)).T
        X0, V, VP = ca.MX.sym("x", nx), ca.MX.sym("v", na), ca.MX.sym("vp", na)
        XX, JJ = chain.mapaccum("nmpc_beat_jac_acc", S, 2)(
            X0, ca.horzcat(ca.DM.eye(nx), ca.DM.zeros(nx, 2 * na)), V, VP, times)
        XV = value.mapaccum("nmpc_beat_acc", S)(X0, V, VP, times)
        tag = f"{ins.name}_{S}"
        with_jac = ca.Function(f"nmpc_wingbeat_jac_{tag}", [X0, V, VP],
                               [XX[:, -1], ca.densify(JJ[:, -(nx + 2 * na):])])
        only = ca.Function(f"nmpc_wingbeat_{tag}", [X0, V, VP], [XV[:, -1]])
        self.single_jacobian = with_jac  # one node, uncompiled: for checks
        self._jac = MappedFunction(with_jac.map(nj), compiled, cpu=True) if nj else None
        # one node (the NMPC's feedback phase): the same library where nj == 1
        self._jac1 = (None if not nj else self._jac if nj == 1 else
                      MappedFunction(with_jac.map(1), compiled, cpu=True))
        self._val = MappedFunction(only.map(horizon), compiled, cpu=True)

    def values(self, X, V, VP) -> np.ndarray:
        """(N, nx): x(T) from each node's (x, v, v_prev) rows."""
        return self._val(X, V, VP)[0].copy()

    def jacobians(self, X, V, VP):
        """(Jx (n, nx, nx), Jv (n, nx, na), Jp (n, nx, na)) at the n <= jacobian_nodes rows
        given (fewer rows are repeated into the mapped call's)."""
        _, J = self._jac(X, V, VP)
        n, nx, na = X.shape[0], self.nx, self.na
        J = J.reshape(self.jacobian_nodes, nx + 2 * na, nx)[:n].transpose(0, 2, 1)
        return J[:, :, :nx].copy(), J[:, :, nx:nx + na].copy(), J[:, :, nx + na:].copy()

    def first_node(self, x, v, v_prev):
        """(x(T) (nx,), its Jacobian (nx, nx + 2 na) in (x, v, v_prev)) at one node."""
        F, J = self._jac1(x, v, v_prev)
        return F[0].copy(), J.T.copy()


def averaged_model(insect, n_phase: int, controls) -> AveragedModel:
    """The averaged prediction model (input: the 8 control parameters); the one place to swap
    in a faster averaged model."""
    return AveragedModel(insect, n_phase, controls)


class AveragedPrediction:
    """The averaged model's one-wingbeat flow for the body rows, the exact map's linearisation
    at the orbit for the wing rows; values from the exact map where correct=True (module
    docstring)."""

    kind = "averaged"

    def __init__(self, design: DesignModel, horizon: int, n_phase: int = 16,
                 steps: int = 4, correct: bool = True, compiled: bool = True,
                 exact: WingbeatPrediction | None = None):
        ins, trim = design.insect, design.trim
        self.exact = exact or WingbeatPrediction(design, horizon, compiled, jacobian_nodes=0)
        self.names, self.nx, self.na = self.exact.names, self.exact.nx, self.exact.na
        self.jacobian_nodes = horizon  # cheap: all of them
        self.correct = correct
        controls = ControlMap(trim.u)
        self.averaged = avg = averaged_model(ins, n_phase, controls)
        nb, na = BODY.size, self.na
        xb, v = ca.SX.sym("xb", nb), ca.SX.sym("v", na)
        z = ca.DM(controls.z_base) + ca.DM(design.mixer) @ v
        T = 1.0 / ins.kinematics.frequency
        self.period = T
        h = T / steps
        y = xb
        for _ in range(steps):  # RK4 of the averaged dynamics over one wingbeat, z held
            k1 = avg.dynamics(y, z, avg.p0, 0)
            k2 = avg.dynamics(y + h / 2 * k1, z, avg.p0, 0)
            k3 = avg.dynamics(y + h / 2 * k2, z, avg.p0, 0)
            k4 = avg.dynamics(y + h * k3, z, avg.p0, 0)
            y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        # the sensitivities: the continuous Jacobians at the node, held over the wingbeat
        # (zero-order hold, as the averaged design discretises its A, B): expm([[A, B], [0, 0]]
        # T) by a 12-term Taylor series of a quarter of it, squared twice (|A T / 4| < 1 at
        # these rates: error < 1e-9), inside the compiled Function; scipy's expm per node
        # took ms on the shared machine (multi-threaded BLAS on 18 x 18 matrices). The SX
        # Jacobian through the RK4 steps of the 16-phase quadrature took ~10 min to compile
        # and ~1 ms a node to evaluate, more than the exact map's
        xdot = avg.dynamics(xb, z, avg.p0, 0)
        aug = ca.vertcat(ca.horzcat(ca.jacobian(xdot, xb), ca.jacobian(xdot, v)),
                         ca.SX.zeros(na, nb + na)) * (T / 4)
        E, term = ca.SX.eye(nb + na), ca.SX.eye(nb + na)
        for i in range(1, 13):
            term = term @ aug / i
            E = E + term
        E = E @ E
        E = E @ E
        flow = ca.Function(f"nmpc_averaged{n_phase}_{steps}_{ins.name}", [xb, v], [y])
        jac = ca.Function(f"nmpc_averaged{n_phase}_zoh_{ins.name}", [xb, v],
                          [ca.densify(E[:nb, :nb]), ca.densify(E[:nb, nb:])])
        self._flow = MappedFunction(flow.map(horizon), compiled) if not correct else None
        self._jac = MappedFunction(jac.map(horizon), compiled)
        st = design.model.state
        self.body = [self.names.index(n) for n in BODY.names]
        self.wings = [i for i, n in enumerate(self.names) if n not in BODY.names]
        # the orbit's phase-0 body state less the trim state: the averaged state is the
        # phase-0 state less this (ocp.tracking; position does not enter the dynamics)
        self.delta = st.get(design.x_orbit, BODY.names) - trim.x
        cols = [design.states.index(n) for n in self.names]
        prev = design.index(PREVIOUS)
        wr = [design.states.index(self.names[i]) for i in self.wings]
        self.x_orbit = design.x_orbit[[st.index(n) for n in self.names]]
        self.W_x = design.Phi[np.ix_(wr, cols)]
        self.W_p = design.Phi[np.ix_(wr, prev)]
        self.W_v = design.Gamma[wr]

    def values(self, X, V, VP) -> np.ndarray:
        if self.correct:
            return self.exact.values(X, V, VP)
        out = np.zeros_like(X)
        out[:, self.body] = self._flow(X[:, self.body] - self.delta, V)[0] + self.delta
        dx = X - self.x_orbit
        out[:, self.wings] = (self.x_orbit[self.wings] + dx @ self.W_x.T + VP @ self.W_p.T
                              + V @ self.W_v.T)
        return out

    def jacobians(self, X, V, VP):
        N, nx, na, nb = X.shape[0], self.nx, self.na, len(self.body)
        Ad, Bd = self._jac(X[:, self.body] - self.delta, V)
        Jx, Jv, Jp = np.zeros((N, nx, nx)), np.zeros((N, nx, na)), np.zeros((N, nx, na))
        Jx[np.ix_(range(N), self.body, self.body)] = Ad.reshape(N, nb, nb).transpose(0, 2, 1)
        Jv[:, self.body, :] = Bd.reshape(N, na, nb).transpose(0, 2, 1)
        Jx[:, self.wings, :] = self.W_x
        Jv[:, self.wings, :] = self.W_v
        Jp[:, self.wings, :] = self.W_p
        return Jx, Jv, Jp

    def first_node(self, x, v, v_prev):
        """As WingbeatPrediction.first_node, through the mapped calls (rows repeated)."""
        X, V, VP = (np.repeat(np.asarray(a, float)[None], self.jacobian_nodes, axis=0)
                    for a in (x, v, v_prev))
        Jx, Jv, Jp = self.jacobians(X, V, VP)
        return self.values(X, V, VP)[0], np.concatenate([Jx[0], Jv[0], Jp[0]], axis=1)


class NonlinearMPC(Controller):
    """The real-time-iteration NMPC (module docstring). plan: an ocp.tracking.Plan to track
    (None: hover at the orbit); the wingbeat count since reset() indexes it."""

    name = "nmpc"

    def __init__(self, design: DesignModel, horizon: int = 5, prediction: str = "wingbeat",
                 weights: Weights | None = None, position: bool = True,
                 input_weight: float = 3.0, plan=None, torque_steps: int = 5,
                 torque_phases: int = 32, torque_margin: float = 0.95,
                 torque_window: float = 0.5, torque_target: float | None = 0.98,
                 max_torque_rounds: int = 5, slack_weight: float = 1e6,
                 qp_solver: str = "hpipm", qp_options: dict | None = None,
                 compiled: bool = True, n_phase: int = 16, correct: bool = True,
                 averaged_steps: int = 4, jacobian_nodes: int | None = None,
                 max_rotation_timing: float = np.radians(20.0), max_step: float = 3.0,
                 predictor=None):
        if horizon < 1:
            raise ValueError(f"horizon = {horizon}; expected >= 1 wingbeat")
        if prediction not in PREDICTIONS:
            raise ValueError(f"prediction = {prediction!r}; expected one of {PREDICTIONS}")
        if qp_solver not in QP_SOLVERS:
            raise ValueError(f"qp_solver = {qp_solver!r}; expected one of {QP_SOLVERS}")
        if design.kind != "wingbeat":
            raise ValueError(f"design = {design.kind!r}: the NMPC takes the exact (wingbeat) "
                             "design; its prediction model is the option prediction=")
        self.design, self.N, self.plan = design, horizon, plan
        self.prediction_kind = prediction
        if predictor is not None:
            self.predictor = predictor
        elif prediction == "wingbeat":
            if jacobian_nodes is not None and not 1 <= jacobian_nodes <= horizon:
                raise ValueError(f"jacobian_nodes = {jacobian_nodes}; expected 1 to the "
                                 f"horizon ({horizon})")
            self.predictor = WingbeatPrediction(design, horizon, compiled,
                                                jacobian_nodes=jacobian_nodes)
        else:
            self.predictor = AveragedPrediction(design, horizon, n_phase, averaged_steps,
                                                correct, compiled)
        pr = self.predictor
        self.weights = weights or bryson_weights(design, position, input_weight)
        self.lqr = LQR(design, self.weights)  # the terminal cost P (and the test's reference)
        # xi = (the predictor's states, previous command), as names of the design's s
        self.xi_names = pr.names + PREVIOUS
        self.xi_idx = design.index(self.xi_names)
        ns, na, N = len(self.xi_names), len(design.axes), horizon
        self.ns, self.na, self.nx = ns, na, pr.nx
        st = design.model.state
        self.xi_orbit = np.r_[design.x_orbit[[st.index(n) for n in pr.names]], np.zeros(na)]
        self.Ds = state_scales(design, self.xi_names)
        self.Dv = np.array([AXIS_SCALES[a] for a in design.axes])
        Q = np.zeros((ns, ns))
        wi = [self.xi_names.index(n) for n in self.weights.states]
        Q[np.ix_(wi, wi)] = self.weights.Q
        P = np.zeros((ns, ns))
        li = [self.xi_names.index(n) for n in self.lqr.states]
        P[np.ix_(li, li)] = self.lqr.P
        self.Q, self.P, self.R = Q, P, self.weights.R
        names = self.xi_names
        self._yaw = names.index("yaw") if "yaw" in names else None
        self._xy = [names.index(n) for n in ("x", "y")] if "x" in names else []
        self.slack_weight = slack_weight
        self.torque_margin, self.torque_target = torque_margin, torque_target
        self.max_torque_rounds = max_torque_rounds

        # the torque rows (as LinearMPC keeps them) and their linearisation along the nodes
        tq = design.torque
        self.n_t = min(torque_steps, N)
        # LinearMPC's rows: on the side, and at the phases, where the hover torque is within
        # torque_window of the limit (both signs at every phase made the QP 4x larger and
        # held the limit no better: the flown peak is checked exactly below)
        keep = [r for r in phase_rows(tq.n_phase, torque_phases)
                if abs(tq.u0[r]) >= (1 - torque_window) * tq.limit]
        self.keep, self.sign = keep, np.sign(tq.u0[keep])
        vs_, vps = ca.SX.sym("v", na), ca.SX.sym("vp", na)
        u = tq.exact(vs_, vps)[keep]
        # compiled and called through buffers: in CasADi's virtual machine the torque rows'
        # Jacobians and the exact check took ~1.5 ms a wingbeat
        torque = ca.Function(f"nmpc_torque_{design.insect.name}_{len(keep)}", [vs_, vps],
                             [u, ca.densify(ca.jacobian(u, vs_)),
                              ca.densify(ca.jacobian(u, vps))])
        self._torque_n = (MappedFunction(torque.map(self.n_t), compiled, cpu=True) if self.n_t
                          else None)
        # the first node's alone, from the estimate's previous command (the feedback phase)
        self._torque_1 = ((self._torque_n if self.n_t == 1 else
                           MappedFunction(torque, compiled, cpu=True)) if self.n_t else None)
        peak = ca.Function(f"nmpc_torque_peak_{design.insect.name}", [vs_, vps],
                           [ca.mmax(ca.fabs(tq.exact(vs_, vps)))])
        self._peak = MappedFunction(peak, compiled)
        self.lo, self.hi = control_bounds(design.insect)
        # the rotation timing within max_rotation_timing of the orbit's, as the planner bounds
        # it: the axis moves the mean wrench little per radian, and an unbounded QP took it to
        # -2 rad from a 10 deg start, where its linearisation was long gone
        lay = control_layout()
        for w in ("left", "right"):
            i = lay.index(f"rotation_phase_{w}")
            self.lo[i] = max(self.lo[i], design.z_orbit[i] - max_rotation_timing)
            self.hi[i] = min(self.hi[i], design.z_orbit[i] + max_rotation_timing)
        # a trust region of each later command's change per iteration, in axis scales: the
        # linearisation of a full Gauss-Newton step of 20 deg of amplitude over 5 wingbeats
        # was off by hundreds of rad/s of roll rate at the horizon's end. Not on the first
        # command: a bad guess there kept it out of the torque limit's reach (12 uN m)
        self.max_step = max_step
        self._mixer_pinv = np.linalg.pinv(design.mixer)
        self._stroke_pairs = [(lay.index(f"amplitude_{w}"), lay.index(f"offset_{w}"))
                              for w in ("left", "right")]
        self.smax = design.insect.limits.stroke_max
        self.reach_rows, self.reach_0 = stroke_reach_rows(design.z_orbit, design.mixer)
        self._build_qp(qp_options or {})
        self.reset()

    # --- the QP's structure -----------------------------------------------------------------

    def _build_qp(self, options: dict):
        ns, na, N, n_t, nx = self.ns, self.na, self.N, self.n_t, self.nx
        nk = len(self.keep)
        nu = [na + (1 if j < n_t else 0) for j in range(N)]
        ng = [8 + 4 + (nk if j < n_t else 0) for j in range(N)] + [0]
        # variable offsets: [xi_0, u_0, xi_1, u_1, ..., xi_N]
        xo, uo, pos = [], [], 0
        for j in range(N):
            xo.append(pos)
            pos += ns
            uo.append(pos)
            pos += nu[j]
        xo.append(pos)
        pos += ns
        self.n_var = pos
        go, co, row = [], [], 0  # gap and lincon row offsets
        for j in range(N):
            go.append(row)
            row += ns
            co.append(row)
            row += ng[j]
        self.n_con = row
        self.xo, self.uo, self.go, self.co, self.nu_stage, self.ng = xo, uo, go, co, nu, ng
        # A's entries: constant (A0), or coef x one number of the source vector the
        # preparation fills ([the nodes' Jacobians (N, nx, nJ), the torque rows' Jacobians
        # in v and in v_prev as the mapped call writes them (n_t, na, nk) each, 0]); src -1
        # where constant. One gather a wingbeat instead of a loop of block assignments
        nJ = nx + 2 * na  # a node's Jacobian columns: (x, v, v_prev)
        tv0 = N * nx * nJ
        tp0 = tv0 + n_t * na * nk
        self._src = np.zeros(tp0 + n_t * na * nk + 1)  # the last stays 0
        self._src_J = self._src[:tv0].reshape(N, nx, nJ)
        self._src_Tv = self._src[tv0:tp0]
        self._src_Tp = self._src[tp0:-1]
        mask = np.zeros((self.n_con, self.n_var), bool)
        A0 = np.zeros((self.n_con, self.n_var))
        src = np.full((self.n_con, self.n_var), -1)
        # entry = src x m1 x m2 / m3, in the order of the block assignments this replaced
        # (J D_col / D_row; sign / limit x T x D_col): the same numbers to the last bit, since
        # the closed loop of the RTI amplifies a change in the last bit tenfold a wingbeat
        m1, m2, m3 = (np.ones((self.n_con, self.n_var)) for _ in range(3))
        lbx0, ubx0 = np.full(self.n_var, -np.inf), np.full(self.n_var, np.inf)
        Dv, Dp, Dx = self.Dv, self.Ds[nx:], self.Ds[:nx]
        ix, ia, ik = np.arange(nx), np.arange(na), np.arange(nk)
        sg = self.sign / self.design.torque.limit
        for j in range(N):
            g, x, u, xn, c = go[j], xo[j], uo[j], xo[j + 1], co[j]
            block = (g + ix)[:, None]
            node = j * nx * nJ + ix[:, None] * nJ  # row starts of node j's Jacobian
            # F's rows on xi_j (state, previous command) and on v_j, scaled
            src[block, x + ix] = node + ix
            m1[block, x + ix], m3[block, x + ix] = Dx[None, :], Dx[:, None]
            src[block, x + nx + ia] = node + nx + na + ia
            m1[block, x + nx + ia], m3[block, x + nx + ia] = Dp[None, :], Dx[:, None]
            src[block, u + ia] = node + nx + ia
            m1[block, u + ia], m3[block, u + ia] = Dv[None, :], Dx[:, None]
            mask[block, x + np.arange(ns)] = mask[block, u + ia] = True
            A0[g + nx + ia, u + ia] = Dv / Dp  # previous <- v_j
            A0[g + np.arange(ns), xn + np.arange(ns)] = -1.0
            A0[c:c + 8, u:u + na] = self.design.mixer * Dv[None, :]  # ranges
            A0[c + 8:c + 12, u:u + na] = self.reach_rows * Dv[None, :]  # stroke reach
            mask[g + nx + ia, u + ia] = mask[g + np.arange(ns), xn + np.arange(ns)] = True
            mask[c:c + 12, u:u + na] = True
            if j < n_t:
                rows = (c + 12 + ik)[:, None]
                # the mapped torque Jacobians: column-major (nk, na) per node, side by side
                src[rows, u + ia] = tv0 + (j * na + ia)[None, :] * nk + rows - c - 12
                m1[rows, u + ia], m2[rows, u + ia] = sg[:, None], Dv[None, :]
                src[rows, x + nx + ia] = tp0 + (j * na + ia)[None, :] * nk + rows - c - 12
                m1[rows, x + nx + ia], m2[rows, x + nx + ia] = sg[:, None], Dp[None, :]
                A0[c + 12 + ik, u + na] = -1.0  # the slack
                mask[rows, u + ia] = mask[rows, x + nx + ia] = True
                mask[c + 12 + ik, u + na] = True
                lbx0[u + na] = 0.0
            if j:  # a trust region on later commands; the first's torque is checked exactly
                lbx0[u:u + na], ubx0[u:u + na] = -self.max_step, self.max_step
        lbx0[:ns] = ubx0[:ns] = 0.0  # xi_0 is the estimate: the linearisation point itself
        r, c = np.nonzero(mask.T)  # column-major: CasADi's nonzero order
        self._a_rows, self._a_cols = c, r
        self.A_sp = ca.Sparsity.triplet(self.n_con, self.n_var, c.tolist(), r.tolist())
        a_src = src[c, r]
        self._a_const = A0[c, r]
        self._a_m = [m[c, r] for m in (m1, m2, m3)]
        self._a_src = np.where(a_src < 0, len(self._src) - 1, a_src)
        # the entries the first node's Jacobians and torque rows fill (_first_node)
        first = (a_src >= 0) & (a_src < nx * nJ)
        if n_t:
            first |= (a_src >= tv0) & (a_src < tv0 + na * nk)
            first |= (a_src >= tp0) & (a_src < tp0 + na * nk)
        self._a_first = np.flatnonzero(first)
        # where the preparation writes the gradient, the row bounds and reads the step
        self._ix_x = np.array(xo)[:, None] + np.arange(ns)  # (N + 1, ns)
        self._ix_u = np.array(uo)[:, None] + ia  # (N, na)
        self._ix_s = np.array(uo[:n_t], int) + na  # the slacks
        self._ix_gap = np.array(go)[:, None] + np.arange(ns)
        self._ix_rng = np.array(co)[:, None] + np.arange(8)
        self._ix_reach = np.array(co)[:, None] + 8 + np.arange(4)
        self._ix_tq = (np.array(co[:n_t], int)[:, None] + 12 + ik).reshape(n_t, nk)
        # the Gauss-Newton Hessian: constant
        Hd = np.zeros((self.n_var, self.n_var))
        Qs = self.Ds[:, None] * self.Q * self.Ds[None, :]
        Rs = self.Dv[:, None] * self.R * self.Dv[None, :]
        Ps = self.Ds[:, None] * self.P * self.Ds[None, :]
        for j in range(N):
            Hd[xo[j]:xo[j] + ns, xo[j]:xo[j] + ns] = 2 * Qs
            Hd[uo[j]:uo[j] + na, uo[j]:uo[j] + na] = 2 * Rs
            if j < n_t:
                Hd[uo[j] + na, uo[j] + na] = 2.0 * self.slack_weight
        Hd[xo[N]:, xo[N]:] = 2 * Ps
        Hd = 0.5 * (Hd + Hd.T)
        # the terminal block dense in the sparsity, its nonzeros' places kept: the cost-to-go
        # is turned into the reference's heading each wingbeat (_terminal_cost)
        mask = Hd != 0
        mask[xo[N]:, xo[N]:] = True
        col, row = np.nonzero(mask.T)  # column-major, CasADi's order of the nonzeros
        sp = ca.Sparsity.triplet(self.n_var, self.n_var, row.tolist(), col.tolist())
        self._H = H = ca.DM(sp, Hd[row, col])
        where = {(i, j): k for k, (i, j) in enumerate(zip(row, col, strict=True))}
        self._h_terminal = np.array([[where[(xo[N] + i, xo[N] + j)] for j in range(ns)]
                                     for i in range(ns)])
        self._terminal_key, self._terminal = 0.0, self.P
        opts = {"N": N, "nx": [ns] * (N + 1), "nu": nu + [0], "ng": ng, "error_on_fail": False,
                "hpipm": {"iter_max": 100, "mode": "speed",
                          # its default residual tolerances (1e-8 on the gradient) are not
                          # reached at this problem's scale (the terminal cost's entries are
                          # ~1e3): the iterate matched qrqp's solution to 1e-12 but was not
                          # declared converged in 300 iterations
                          "res_g_max": 1e-5, "res_b_max": 1e-7, "res_d_max": 1e-7,
                          "res_m_max": 1e-7, **options}}
        self.solver = ca.conic("nmpc_qp", "hpipm", {"h": H.sparsity(), "a": self.A_sp}, opts)
        self.qp_options = opts
        # The QP's data in NumPy arrays bound once to a FunctionBuffer of the conic: the
        # ordinary call converted them to DM every wingbeat (~0.4 ms for A's ~7000 nonzeros,
        # more than the rest of the assembly). Every input must be bound: an unbound one is
        # a null pointer, which the conic reads as zeros (lbx = ubx = 0: HPIPM failed on QPs
        # the ordinary call solved in 8 iterations) or crashes on. These arrays are written
        # in place only (the buffer holds raw pointers into them)
        g0 = np.zeros(self.n_var)
        g0[self._ix_s] = self.slack_weight
        lba0, uba0 = np.zeros(self.n_con), np.zeros(self.n_con)
        lba0[self._ix_reach] = -np.inf
        lba0[self._ix_tq] = -np.inf
        self._g0, self._lba0, self._uba0 = g0, lba0, uba0
        self._qp_in = {"h": np.array(H.nonzeros()), "g": g0.copy(),
                       "a": self._a_const.copy(), "lba": lba0.copy(), "uba": uba0.copy(),
                       "lbx": lbx0, "ubx": ubx0, "x0": np.zeros(self.n_var),
                       "lam_x0": np.zeros(self.n_var), "lam_a0": np.zeros(self.n_con),
                       "q": np.zeros(0), "p": np.zeros(0)}
        S = self.solver
        self._qp_out = {S.name_out(i): np.zeros(S.nnz_out(i)) for i in range(S.n_out())}
        self._qp_buffer, self._qp_eval_bound = bind_buffer(
            S, [self._qp_in[S.name_in(i)] for i in range(S.n_in())],
            [self._qp_out[S.name_out(i)] for i in range(S.n_out())])
        self._qp_res = [memoryview(self._qp_out[S.name_out(i)]) for i in range(S.n_out())]

    def _qp_eval(self):
        """HPIPM on the bound QP data, the solution into self._qp_out. The conic's evaluation
        does not keep the result pointers it is given: through a buffer bound once, only the
        first call wrote its solution (CasADi 3.8, measured: later calls solved the new data,
        by their iteration counts, and left the outputs as they were), so they are bound again
        before each call."""
        for i, res in enumerate(self._qp_res):
            self._qp_buffer.set_res(i, res)
        self._qp_eval_bound()

    # --- the real-time iteration ------------------------------------------------------------

    def reset(self):
        """A fresh start: the trajectory is initialised from the reference at the next step."""
        self.k = 0
        self.xi_bar = None
        self.v_bar = None
        self._J = None
        self.stats: list[dict] = []

    def reference(self, k: int):
        """(r (N+1, ns), v_ref (N, na)): the reference over the horizon from wingbeat k, in xi
        (absolute: orbit + the plan's deviation)."""
        if self.plan is None:
            r = np.tile(self.xi_orbit, (self.N + 1, 1))
            return r, np.zeros((self.N, self.na))
        s = self.plan.states_over(k, self.N + 1)[:, self.xi_idx]
        return self.xi_orbit + s, self.plan.commands_over(k, self.N)

    def xi_of(self, estimate) -> np.ndarray:
        return self.xi_orbit + np.asarray(estimate, float)[self.xi_idx]

    def step(self, estimate, reference=None):
        """The next command from the estimate; the reference is the plan's (reference, the
        interface's single-wingbeat one, is not used: the NMPC needs the horizon's)."""
        v = self.iterate(self.xi_of(estimate), shift=True)
        self.k += 1
        return v

    def converge(self, estimate, iterations: int = 10) -> np.ndarray:
        """Several SQP iterations at the same wingbeat (no shift, no time advance): the fixed
        point of the RTI for this estimate (tests)."""
        xi0 = self.xi_of(estimate)
        v = self.iterate(xi0, shift=self.xi_bar is not None)
        for _ in range(iterations - 1):
            v = self.iterate(xi0, shift=False)
        return v

    def _inside(self, V: np.ndarray) -> np.ndarray:
        """Commands V (rows) moved into the control parameters' ranges and the stroke reach,
        as DesignModel.feasible_command does, with this controller's rotation-timing bound."""
        d = self.design
        Z = np.clip(d.z_orbit + V @ d.mixer.T, self.lo, self.hi)
        for a, o in self._stroke_pairs:
            Z[:, a] = np.minimum(Z[:, a], 2 * (self.smax - np.abs(Z[:, o])))
        return (Z - d.z_orbit) @ self._mixer_pinv.T

    def _rollout(self, xi0, r, v_ref):
        """The predictor's trajectory from xi0 under the reference's commands: a cold start
        without defects (N sequential map evaluations, once), its commands where the
        reference's are. (The LQR's tracking law instead started a 10 deg start at 20 deg of
        amplitude, out of the trust region's reach of the torque limit.)"""
        N, nx = self.N, self.nx
        Xb, Vb = np.zeros((N + 1, self.ns)), np.array(v_ref, float).copy()
        Xb[0] = xi0
        for j in range(N):
            rows = np.repeat(Xb[j:j + 1], N, axis=0)
            vv = np.repeat(Vb[j:j + 1], N, axis=0)
            Xb[j + 1, :nx] = self.predictor.values(rows[:, :nx], vv, rows[:, nx:])[0]
            Xb[j + 1, nx:] = Vb[j]
        return Xb, Vb

    def _prepare(self, cold: bool, check: bool = True) -> float | None:
        """The RTI's preparation, from the linearisation trajectory (xi_bar, v_bar) alone (it
        could run before the estimate arrives): the map's values and Jacobians at the nodes
        after the first, the torque rows, and the QP's data but the first node's (_first_node).
        Its model time, or None where check and the map's values are not finite (a guess gone
        wild)."""
        N, nx = self.N, self.nx
        pr = self.predictor
        nj = pr.jacobian_nodes
        self._r, v_ref = r, _ = self.reference(self.k)
        # the guess's commands into the ranges: the trust region is centred on them, and a
        # guess outside the rotation-timing bound by more than its radius made the QP
        # infeasible (a 5 + 5 deg start, HPIPM's minimum step)
        self.v_bar[:] = self._inside(self.v_bar)
        Xb, Vb = self.xi_bar, self.v_bar
        X, VP = Xb[:N, :nx], Xb[:N, nx:]
        t0 = time.perf_counter()
        F = self._F = pr.values(X, Vb, VP)  # row 0: the first node's, replaced in _first_node
        if check and not np.all(np.isfinite(F[1:])):
            return None
        J = self._src_J  # (N, nx, x | v | v_prev); row 0 in _first_node
        if cold:  # every node's after the first, in chunks of the mapped call's size
            for a in range(1, N, nj):
                rows = np.minimum(np.arange(a, a + nj), N - 1)
                b = min(a + nj, N)
                Jx, Jv, Jp = pr.jacobians(X[rows], Vb[rows], VP[rows])
                J[a:b] = np.concatenate([Jx, Jv, Jp], axis=2)[:b - a]
        else:
            J[nj:] = self._J[nj:]  # the previous iteration's, shifted (iterate)
            if nj > 1:
                J[1:nj] = np.concatenate(pr.jacobians(X[:nj], Vb[:nj], VP[:nj]), axis=2)[1:]
        t_model = time.perf_counter() - t0
        Ds, Dv, lim = self.Ds, self.Dv, self.design.torque.limit
        q = self._qp_in
        g, lba, uba = q["g"], q["lba"], q["uba"]
        self.defects = np.hstack((F, Vb)) - Xb[1:]  # of the linearisation trajectory
        if self.n_t:
            Tu, Tv, Tp = self._torque_n(Vb[:self.n_t], VP[:self.n_t])
            self._src_Tv[:] = Tv.ravel()
            self._src_Tp[:] = Tp.ravel()
        m1, m2, m3 = self._a_m
        a = q["a"]
        np.multiply(self._src[self._a_src], m1, out=a)
        a *= m2
        a /= m3
        a += self._a_const
        g[:] = self._g0
        g[self._ix_x[:N]] = 2 * Ds * ((Xb[:N] - r[:N]) @ self.Q)
        g[self._ix_x[N]] = 2 * Ds * ((Xb[N] - r[N]) @ self._terminal_cost(r[N]))
        g[self._ix_u] = 2 * Dv * ((Vb - v_ref) @ self.R)
        lba[:], uba[:] = self._lba0, self._uba0
        lba[self._ix_gap] = uba[self._ix_gap] = -self.defects / Ds
        z_bar = self.design.z_orbit + Vb @ self.design.mixer.T
        lba[self._ix_rng], uba[self._ix_rng] = self.lo - z_bar, self.hi - z_bar
        uba[self._ix_reach] = self.smax - (self.reach_0 + Vb @ self.reach_rows.T)
        if self.n_t:
            uba[self._ix_tq] = self.torque_margin - self.sign * Tu / lim
        return t_model

    def _terminal_cost(self, r_end) -> np.ndarray:
        """The terminal cost's matrix, set into the QP's Hessian where it changed. Where the
        horizon ends inside a planned maneuver it is the stage cost Q: P, the LQR's
        cost-to-go, is that of hover, and at the end of a horizon in mid-maneuver (tilted,
        moving, turning) it pulled the saccade's tracker off its plan until it tumbled
        (with Q it tracked). Where the horizon ends at hover it is P at the reference's
        heading: the orbit's positions are inertial, and hovering turned by psi the same
        deviation in the turned frame costs the same, so P_psi = T' P T with T turning the
        horizontal position deviation by -psi (velocities and rates are body-frame,
        attitudes angles: unchanged)."""
        if self.plan is not None and self.k + self.N < self.plan.n_beats:
            key, M = "stage", self.Q
        elif not self._xy:  # no positions in the state: nothing turns
            key, M = 0.0, self.P
        else:
            key = psi = float(r_end[self._yaw] - self.xi_orbit[self._yaw])
            M = self.P
            if psi:
                T = np.eye(self.ns)
                c, s = np.cos(psi), np.sin(psi)
                T[np.ix_(self._xy, self._xy)] = [[c, s], [-s, c]]
                M = T.T @ self.P @ T
        if key != self._terminal_key:
            self._qp_in["h"][self._h_terminal] = 2 * (self.Ds[:, None] * M * self.Ds[None, :])
            self._terminal_key, self._terminal = key, M
        return self._terminal

    def _first_node(self, xi0, check: bool = True) -> bool:
        """The feedback phase's model: the first node at the estimate xi0 (its value and
        Jacobians, its torque rows from the estimate's previous command) into the QP's data.
        False where check and its value is not finite."""
        nx, na = self.nx, self.na
        Ds, lim = self.Ds, self.design.torque.limit
        q = self._qp_in
        Xb, Vb = self.xi_bar, self.v_bar
        Xb[0] = xi0
        F0, J0 = self.predictor.first_node(xi0[:nx], Vb[0], xi0[nx:])
        if check and not np.all(np.isfinite(F0)):
            return False
        self._F[0] = F0
        self._src_J[0] = J0
        self._J = self._src_J.copy()
        self.defects[0] = np.concatenate((F0, Vb[0])) - Xb[1]
        q["lba"][self._ix_gap[0]] = q["uba"][self._ix_gap[0]] = -self.defects[0] / Ds
        q["g"][self._ix_x[0]] = 2 * Ds * ((xi0 - self._r[0]) @ self.Q)
        if self.n_t:
            Tu, Tv, Tp = self._torque_1(Vb[0], xi0[nx:])
            self._src_Tv[:na * len(self.keep)] = Tv.ravel()
            self._src_Tp[:na * len(self.keep)] = Tp.ravel()
            q["uba"][self._ix_tq[0]] = self.torque_margin - self.sign * Tu[0] / lim
        a = self._a_first  # A's entries from the first node's Jacobians and torque rows
        m1, m2, m3 = self._a_m
        q["a"][a] = self._src[self._a_src[a]] * m1[a] * m2[a] / m3[a] + self._a_const[a]
        return True

    def iterate(self, xi0: np.ndarray, shift: bool) -> np.ndarray:
        """One SQP step: the preparation (_prepare) along the previous solution, shifted by a
        wingbeat where shift, then the feedback phase: the first node linearised at the
        estimate xi0 (_first_node), the QP, the exact torque check, the full step. (The
        initial-value embedding instead, the first node linearised at the shifted trajectory
        and the estimate entering as its deviation, left the first wingbeat's linearisation
        error uncorrected: from 5 + 5 deg it had not recovered in 0.3 s, against 293 ms.)"""
        t_start, c_start = time.perf_counter(), time.thread_time()
        na, nx = self.na, self.nx
        cold = self.xi_bar is None
        if cold:  # the LQR's flight from the estimate along the reference
            self.xi_bar, self.v_bar = self._rollout(xi0, *self.reference(self.k))
        elif shift:
            self.xi_bar = np.vstack([self.xi_bar[1:], self.xi_bar[-1:]])
            self.v_bar = np.vstack([self.v_bar[1:], self.v_bar[-1:]])
            # the Jacobians past the first jacobian_nodes nodes: the previous iteration's,
            # shifted with their nodes (exact where they were taken; the last one repeated)
            self._J = np.concatenate([self._J[1:], self._J[-1:]])
        # a guess gone wild (the map not finite along it): start again from the estimate, as
        # a cold start (whose values are not checked: the QP's failure is counted instead)
        t_model = self._prepare(cold, check=not cold)
        t_feedback, c_feedback = time.perf_counter(), time.thread_time()
        t1 = time.perf_counter()
        if t_model is None or not self._first_node(xi0, check=not cold):
            self.xi_bar, self.v_bar = self._rollout(xi0, *self.reference(self.k))
            cold = True
            t_model = self._prepare(True, check=False)
            t1 = time.perf_counter()
            self._first_node(xi0, check=False)
        t_model += time.perf_counter() - t1
        Ds, Dv, lim = self.Ds, self.Dv, self.design.torque.limit
        q, out = self._qp_in, self._qp_out
        Xb, Vb = self.xi_bar, self.v_bar
        margin, solve_wall, iterations, failed = self.torque_margin, 0.0, 0, 0
        exact = None
        for rounds in range(1, self.max_torque_rounds + 1):
            t0 = time.perf_counter()
            self._qp_eval()
            solve_wall += time.perf_counter() - t0
            qs = self._qp_buffer.stats()
            iterations += int(qs.get("iter_count", 0))
            w = out["x"]
            if not qs.get("success", False):
                # a controller must give a command every wingbeat: where HPIPM did not finish
                # (its iteration limit, hit in a saccade's turn) no step is taken and the
                # shifted guess is flown (its last iterate, taken instead, ran the trajectory
                # to NaN); counted in the stats, not raised
                failed += 1
                w = np.zeros_like(w)
            v0 = Vb[0] + w[self.uo[0]:self.uo[0] + na] * Dv
            if self.torque_target is None or not self.n_t:
                break
            exact = float(self._peak(v0, Xb[0, nx:])[0][0, 0])
            excess = exact / lim - self.torque_target
            if excess <= 0 or rounds == self.max_torque_rounds:
                break
            margin -= excess
            q["uba"][self._ix_tq] -= excess
        # the step, in full (the real-time iteration)
        self.xi_bar += Ds * w[self._ix_x]
        self.v_bar += Dv * w[self._ix_u]
        slack = w[self._ix_s] * lim
        now, c_now = time.perf_counter(), time.thread_time()
        self.stats.append({
            "wall_s": now - t_start, "preparation_s": t_feedback - t_start,
            "feedback_s": now - t_feedback, "model_s": t_model,
            # this thread's CPU time: the wall times less the spells a loaded machine spent
            # running others
            "cpu_s": c_now - c_start, "feedback_cpu_s": c_now - c_feedback,
            "qp_s": solve_wall, "iterations": iterations, "torque_rounds": rounds,
            "qp_failures": failed, "cold": cold,
            "slack_Nm": float(max(slack, default=0.0)), "exact_torque_Nm": exact,
            "torque_margin": float(margin),
            "defect_max": float(np.max(np.abs(self.defects / Ds)))})
        return self.v_bar[0].copy()
