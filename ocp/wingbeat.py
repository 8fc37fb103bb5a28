"""The optimal hovering wingbeat with free wing motion, by direct collocation.

Over one wingbeat T = 1/f, the eight wing states of FlightModel(drive="actuator",
body_fixed=True, saturate=False) (blocks wing_l, wing_r: stroke, stroke rate, rotation,
rotation rate per wing) follow the thorax dynamics (Eq. 20) with the quasi-steady load fed back,
driven by the four actuator inputs, constant per interval. The body is held at its hover
attitude. Constraints (the hover balance and objectives of ocp.wingbeat_hover):

    (1/T) int F_inertial dt = (0, 0, W),   (1/T) int tau_body dt = 0      (hover: mean wrench)
    |u_i| <= u_max,   |stroke| <= stroke_max,   |rotation| <= rotation_max
    x_wing(T) = x_wing(0)                                                  (periodic)
    stroke_rate_l(0) = stroke_rate_r(0) = 0                                (pins the phases)

The phase pins remove the invariance to a time shift, which with the body held is one per wing
(the wings interact only through the summed means; pinning only the left wing leaves the right
wing's phase free and the solver wandering along it); with the guess they put t = 0 at the rear
stroke reversal, as in kinematics.py. The transcription is scaled: time is the phase
tau = t / T in [0, 1], rates are divided by w = 2 pi f, inputs by u_max, so every variable is
O(1) and IPOPT's bound relaxation (1e-8) is relative to the torque limit, not to 1 N m.
`symmetric=True` imposes mirror symmetry (left wing = right wing; only the longitudinal
means remain), which halves the problem.

The power objectives get REGULARISATION * mean sum_i (u_i / u_max)^2 added (1e-3: 0.02 % of the
blowfly's cost). Without it the optimum is not unique where a channel's power vanishes (e.g. the
rotation input while the rotation rate is ~0 at mid-stroke), and IPOPT was seen to stall there
(blowfly, 40 intervals: 300 iterations without convergence; with it: 56).

The best wingbeat within the kinematics family is ocp.wingbeat_kinematic; both are verified by
simulation in ocp.wingbeat_verify (verify_free replays this problem's inputs). An infeasible
request raises WingbeatInfeasible naming the constraint that cannot be met; when that is the
lift, the message gives the largest mean vertical force the actuators can make (a second,
maximum-lift solve).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

import vifs_sym as vs
from vifs_sym.body import BODY
from vifs_sym.frames import euler_to_rotation

from .collocation import Collocation, OCPError
from .wingbeat_hover import (
    ACTIVE_TOL,
    CHANNELS,
    EPS_FRACTION,
    GROUP_MEANING,
    HOVER_TARGET,
    LONGITUDINAL,
    ROTATION_ANGLES,
    STROKE_ANGLES,
    STROKE_RATES,
    TORQUES,
    WING_RATES,
    WRENCH,
    WingbeatInfeasible,
    channel_powers,
    check_objective,
    hover_attitude,
    infeasible_lift,
    limits_reached,
    objective_integrand,
    power_scale,
    scaled_wrench,
    wing_state_scale,
)

if TYPE_CHECKING:
    from .wingbeat_verify import Verification

REGULARISATION = 1e-3
WINGS = ["wing_l", "wing_r"]  # the wing-state blocks of the actuator model


@dataclass
class WingbeatSolution:
    """An optimal free wingbeat (SI): t (N+1,), x (N+1, 8) wing states at the interval
    boundaries (the problem's `wings` layout), u (N, 4) actuator inputs constant per interval
    (TORQUES order), the collocation points tc (N, d), xc (N, d, 8)."""

    insect: str
    objective: str
    n_intervals: int
    degree: int
    scheme: str
    symmetric: bool
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    tc: np.ndarray
    xc: np.ndarray
    cost: float  # wingbeat mean of the objective integrand / P_ref (dimensionless)
    cost_si: float  # the same in W (input_energy: dimensionless), regularisation included
    power_scale: float  # P_ref, W
    eps: float  # smoothing of max(P, 0), W
    means: np.ndarray  # scaled mean wrench at the solution (6,)
    torque_limit: float
    torque_active: dict  # channel -> fraction of intervals at the limit
    stats: dict
    residuals: dict
    result: object = field(repr=False, default=None)  # the CollocationResult (warm starts)
    problem: object = field(repr=False, default=None)
    nlp: dict = field(default_factory=dict)  # the NLP's own quadratures (nlp_values)
    verification: Verification | None = None

    @property
    def torque_limit_active(self) -> bool:
        return any(v > 0 for v in self.torque_active.values())

    def to_dict(self) -> dict:
        return {
            "insect": self.insect, "objective": self.objective,
            "n_intervals": self.n_intervals, "degree": self.degree, "scheme": self.scheme,
            "symmetric": self.symmetric, "cost": self.cost, "cost_SI": self.cost_si,
            "power_scale_W": self.power_scale, "smoothing_eps_W": self.eps,
            "mean_wrench_scaled": WRENCH.to_dict(self.means),
            "peak_torque_N_m": float(np.abs(self.u).max()), "torque_limit_N_m": self.torque_limit,
            "torque_limit_active": self.torque_limit_active,
            "fraction_of_intervals_at_torque_limit": self.torque_active,
            "t_s": self.t.tolist(), "x_wing_rad_rad_per_s": self.x.tolist(),
            "u_N_m": self.u.tolist(),
            "wing_states": list(self.problem.wings.names), "solver": self.stats,
            "residuals": self.residuals,
            "nlp_values": {"mean_wrench_scaled": WRENCH.to_dict(self.nlp["mean_wrench"]),
                           **{f"{k}_W": self.nlp[k] for k in (
                               "positive_power", "actuator_power", "aero_power")}},
            "verification": None if self.verification is None else self.verification.to_dict(),
        }


class WingbeatProblem:
    """The free-motion optimal hovering wingbeat of one vehicle, transcribed once; solve() may
    be called repeatedly (warm starts reuse the transcription).

    Layouts: `wings` names the 8 wing states of a solution (SI); `states` and `inputs` the
    decision's scaled states and inputs per collocation point (both wings, or the left wing's
    alone when symmetric)."""

    def __init__(self, insect: vs.Insect, objective: str = "positive_power",
                 n_intervals: int = 40, degree: int = 3, scheme: str = "radau",
                 symmetric: bool = False, maximise_lift: bool = False,
                 regularisation: float = REGULARISATION):
        """maximise_lift: instead of lift = weight, maximise the mean vertical force (with the
        other means still zero): the diagnostic of an infeasible request."""
        check_objective(objective)
        self.insect, self.objective = insect, objective
        self.N, self.degree, self.scheme, self.symmetric = n_intervals, degree, scheme, symmetric
        self.maximise_lift = maximise_lift
        ins = insect
        self.model = m = vs.FlightModel(ins, drive="actuator", body_fixed=True, saturate=False)
        self.frequency = ins.kinematics.frequency
        self.T = 1.0 / self.frequency
        self.lim = ins.actuator.torque_limit
        self.p_ref = power_scale(ins)
        self.eps = EPS_FRACTION * self.p_ref
        self.xb = hover_attitude(ins)
        self.wings = m.state.subset(WINGS)
        # mirror symmetry: the right wing's states and inputs equal the left's (the stroke is
        # positive forward on both sides), so the decision holds the left wing's alone
        self.states = m.state.subset(WINGS[:1]) if symmetric else self.wings
        self.inputs = TORQUES.subset(WINGS[:1]) if symmetric else TORQUES
        # scaled wing state z = D^-1 x: rates over w
        self.D = wing_state_scale(self.wings.names, self.frequency)
        self.D_states = self.wings.get(self.D, self.states.names)
        nz, nv = self.states.size, self.inputs.size
        z, v, tau = ca.SX.sym("z", nz), ca.SX.sym("v", nv), ca.SX.sym("tau")
        zf = ca.vertcat(z, z) if symmetric else z
        vf = ca.vertcat(v, v) if symmetric else v
        xw, u = ca.DM(self.D) * zf, self.lim * vf
        x = ca.SX.zeros(m.nx)
        x[m.state.indices(BODY.names)] = ca.DM(self.xb)
        x[m.state.indices(self.wings.names)] = xw
        uin = ca.SX.zeros(m.nu)
        uin[m.input.indices(TORQUES.names)] = u
        out = m.function.call({"x": x, "u": uin, "p": m.p0, "t": tau * self.T})
        dz = self.T * m.state.get(out["xdot"], self.states.names) / ca.DM(self.D_states)
        R = euler_to_rotation(*BODY.get(self.xb, "attitude"))
        wrench = scaled_wrench(ins, R, m.output.get(out["y"], WRENCH.names))
        self.mean_names = LONGITUDINAL if symmetric else WRENCH.names
        rates = m.output.get(out["y"], WING_RATES)
        L = objective_integrand(objective, ins, m.thorax.T0, u, rates,
                                m.output.get(out["y"], "aero_power"), self.eps, self.p_ref)
        self.regularisation = regularisation
        if regularisation and objective != "input_energy":
            L = L + regularisation * ca.sumsqr(vf)
        self.col = Collocation(ca.Function("wing_ode", [z, v, tau], [dz]), n_intervals,
                               degree, scheme, horizon=1.0)
        target = WRENCH.get(HOVER_TARGET, self.mean_names)
        lo, hi = target.copy(), target.copy()
        if maximise_lift:
            # mean vertical force free (>= 0) and maximised; it joins the cost
            iz = self.mean_names.index("force_z")
            lo[iz], hi[iz] = 0.0, np.inf
            L = -WRENCH.get(wrench, "force_z")
        self.col.set_lagrange(ca.Function("integrand", [z, v, tau], [L]))
        self.col.set_mean(ca.Function("wrench", [z, v, tau],
                                      [WRENCH.get(wrench, self.mean_names)]), lo, hi)
        self.col.set_periodic(range(nz))
        # the mechanical ranges of the angles (scaled by 1), the rates free
        hi_x = np.full(nz, np.inf)
        self.states.set(hi_x, self._own(STROKE_ANGLES), ins.limits.stroke_max)
        self.states.set(hi_x, self._own(ROTATION_ANGLES), ins.limits.rotation_max)
        # phase pins: with the body held, each wing's means are invariant to a time shift of
        # that wing alone (the wings interact only through the summed means), so both wings'
        # phases are free: stroke_rate_l(0) = stroke_rate_r(0) = 0 fixes them
        hi_x0 = self.states.set(hi_x.copy(), self._own(STROKE_RATES), 0.0)
        self.col.set_bounds(x=(-hi_x, hi_x), u=(-np.ones(nv), np.ones(nv)), x0=(-hi_x0, hi_x0))
        self._integrand = ca.Function("all_integrands", [z, v, tau], [
            wrench, m.output.get(out["y"], "aero_power"),
            ca.vertcat(*channel_powers(m.thorax.T0, u, rates))])

    def _own(self, names) -> list[str]:
        """Those of the names that are decision states (a symmetric problem has the left
        wing's only)."""
        return [n for n in names if n in self.states.names]

    # --- guesses --------------------------------------------------------------------------

    def _collocation_phases(self):
        """Phases (wingbeats) of the interval boundaries, collocation points and interval
        midpoints, in the order of the decision vector."""
        col, N, d = self.col, self.N, self.degree
        tb = np.linspace(0, 1, N + 1)
        tcol = np.array([(i + col.tau[j]) / N for i in range(N) for j in range(1, d + 1)])
        tmid = (np.arange(N) + 0.5) / N
        return tb, tcol, tmid

    def guess_from_kinematics(self, u_kin=None) -> np.ndarray:
        """A primal guess from prescribed kinematics (default the preset's nominal): its wing
        states at the interval boundaries and collocation points, and its inverse-dynamics
        inputs at the interval midpoints."""
        mp = vs.FlightModel(self.insect, drive="prescribed", body_fixed=True)
        k = mp.u0 if u_kin is None else np.asarray(u_kin, float)
        xp = mp.state.set(np.array(mp.x0, float), BODY.names, self.xb)

        def sample(tau):
            r = mp.function.map(tau.size).call({"x": xp, "u": k, "p": mp.p0,
                                                "t": (tau * self.T)[None, :]})
            y = r["y"].full().T
            # the actuator model's wing states are outputs of the prescribed one, by name
            z = mp.output.get(y, self.states.names) / self.D_states
            return z, mp.output.get(y, self.inputs.names) / self.lim

        tb, tcol, tmid = self._collocation_phases()
        xb, _ = sample(tb)
        xc, _ = sample(tcol)
        _, um = sample(tmid)
        xb[-1] = xb[0]
        return np.concatenate([xb.ravel(), xc.ravel(), np.clip(um, -1, 1).ravel()])

    def guess_from_solution(self, sol: WingbeatSolution) -> np.ndarray:
        """A primal guess from a solution with another number of intervals (refinement): its
        collocation polynomials at this problem's points, its inputs at the interval midpoints."""
        other = sol.problem
        tb, tcol, tmid = self._collocation_phases()
        xb = other.col.state_at(sol.result, tb)
        xc = other.col.state_at(sol.result, tcol)
        xb[-1] = xb[0]
        k = np.minimum((tmid * other.N).astype(int), other.N - 1)
        return np.concatenate([xb.ravel(), xc.ravel(), sol.result.u[k].ravel()])

    # --- solve ----------------------------------------------------------------------------

    def solve(self, guess=None, warm: WingbeatSolution | None = None,
              ipopt_options: dict | None = None) -> WingbeatSolution:
        """From a primal guess (default: the nominal kinematics), or warm-started from an
        earlier solution (primal and dual values) of a problem of the same size (another mass,
        another objective...); a solution with other intervals or degree gives a primal guess
        instead (guess_from_solution)."""
        if warm is not None:
            wp = warm.problem
            if wp.symmetric != self.symmetric:
                raise ValueError("warm start from a solution with symmetric="
                                 f"{wp.symmetric}; this problem has symmetric={self.symmetric}")
            if (wp.N, wp.degree, wp.scheme) != (self.N, self.degree, self.scheme):
                guess, warm = self.guess_from_solution(warm), None
        t0 = time.perf_counter()
        opts = {"tol": 1e-9, "max_iter": 300, **(ipopt_options or {})}
        try:
            if warm is not None:
                res = self.col.solve(warm=warm.result, ipopt_options=opts)
            else:
                g = self.guess_from_kinematics() if guess is None else guess
                res = self.col.solve(g, ipopt_options=opts)
        except OCPError as e:
            raise self._explain(e) from None
        wall = time.perf_counter() - t0
        res.stats["total_s"] = wall  # with the transcription and nlpsol build on a first solve
        return self._solution(res)

    def wing_states(self, z) -> np.ndarray:
        """The 8 wing states (SI, `wings` layout) of scaled decision states z (..., nz)."""
        z = np.concatenate([z, z], axis=-1) if self.symmetric else z
        return z * self.D

    def wing_states_at(self, sol: WingbeatSolution, phase) -> np.ndarray:
        """The collocation polynomial of a solution's wing states (SI, (n, 8)) at phases
        (wingbeats, in [0, 1])."""
        return self.wing_states(self.col.state_at(sol.result, phase))

    def _solution(self, res) -> WingbeatSolution:
        u = res.u * self.lim
        u = np.concatenate([u, u], axis=1) if self.symmetric else u
        at = np.abs(u) >= (1 - ACTIVE_TOL) * self.lim
        cost_si = res.cost * (1.0 if self.objective == "input_energy" else self.p_ref)
        means = WRENCH.set(np.zeros(WRENCH.size), self.mean_names, res.means)
        return WingbeatSolution(
            insect=self.insect.name, objective=self.objective, n_intervals=self.N,
            degree=self.degree, scheme=self.scheme, symmetric=self.symmetric,
            t=res.t * self.T, x=self.wing_states(res.x), u=u, tc=res.tc * self.T,
            xc=self.wing_states(res.xc), cost=res.cost, cost_si=cost_si,
            power_scale=self.p_ref, eps=self.eps, means=means, torque_limit=self.lim,
            torque_active={c: float(at[:, i].mean()) for i, c in enumerate(CHANNELS)},
            stats=res.stats, residuals=res.residuals, result=res, problem=self,
            nlp=self.nlp_values(res))

    def limits_reached(self, sol: WingbeatSolution) -> list[str]:
        """Which limits a solution reaches, in words."""
        lim, lm = self.lim, self.insect.limits
        chans = [c for i, c in enumerate(CHANNELS)
                 if np.abs(sol.u[:, i]).max() >= (1 - ACTIVE_TOL) * lim]
        angle = lambda names: np.abs(self.wings.get(sol.x, names)).max()  # noqa: E731
        return limits_reached(self.insect, channels=chans,
                              stroke=angle(STROKE_ANGLES) >= lm.stroke_max - 1e-3,
                              rotation=angle(ROTATION_ANGLES) >= lm.rotation_max - 1e-3)

    def _explain(self, err: OCPError) -> WingbeatInfeasible:
        """A clear message: which constraint group fails and, when it is the hover balance, the
        largest mean vertical force these actuators can make (a maximum-lift solve) and the
        limits that cap it."""
        ins = self.insect
        res = err.result
        if self.maximise_lift or res is None:
            return WingbeatInfeasible(f"{ins.name}: no maximum-lift wingbeat found ({err})", res)
        viol = res.residuals["violations"]
        worst = max(viol, key=viol.get)
        what = GROUP_MEANING.get(worst, worst)
        try:
            best = WingbeatProblem(ins, self.objective, self.N, self.degree, self.scheme,
                                   self.symmetric, maximise_lift=True).solve()
        except OCPError:
            best = None
        lift = None if best is None else float(WRENCH.get(best.means, "force_z"))
        if lift is not None and lift < 1.0:
            return infeasible_lift(ins, lift, best.problem.limits_reached(best),
                                   res.stats["return_status"], res)
        return WingbeatInfeasible(
            f"{ins.name}: no hovering wingbeat found ({res.stats['return_status']} after "
            f"{res.stats['iterations']} iterations): the constraint that cannot be met is "
            f"'{worst}', {what} (violated by {viol[worst]:.3g})", res)

    def nlp_values(self, res) -> dict:
        """The NLP's own quadrature (Radau weights, collocation points) of the measured
        quantities at a CollocationResult, SI, to set beside the simulation."""
        N, d = self.N, self.degree
        v = np.repeat(res.u, d, axis=0)
        Wr, Pa, Pc = (a.full() for a in self._integrand.map(N * d)(
            res.xc.reshape(N * d, -1).T, v.T, res.tc.reshape(1, -1)))
        wts = np.tile(self.col.B[1:], N) / N
        return {"mean_wrench": Wr @ wts, "aero_power": float(Pa[0] @ wts),
                "positive_power": float(np.maximum(Pc, 0).sum(axis=0) @ wts),
                "actuator_power": float(Pc.sum(axis=0) @ wts)}
