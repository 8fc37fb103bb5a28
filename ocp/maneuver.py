"""Body maneuvers of the wingbeat-averaged model, with the wing kinematics held once per wingbeat.

The model: the averaged body dynamics x' = F(x, z) of FlightModel(insect, drive="prescribed")
(vifs_sym.averaging, n_phase quadrature phases at a frozen body state; 12 body states). The
inputs z are the 8 control parameters of the hover trim (per wing: stroke amplitude, stroke
offset, mid-stroke angle of attack, rotation timing); the stroke and rotation shapes stay at the
hover trim's values. The hover trim (u_hover, x_hover) comes in as arguments (ocp never imports
analysis): ocp.trim.hover_trim computes it.

The transcription is ocp.collocation.Collocation with one interval per wingbeat (Radau, degree 3),
so the controls are constant over each wingbeat, as the wing kinematics would be. The problem is
stated in scaled variables: time in wingbeats, positions in wing lengths L, velocities in
0.1 L f, rates in 0.1 f (f the wingbeat frequency), angles in rad; every number the optimiser
sees is then of order one.

Constraints ("inside the input limits"):
- the kinematic parameters inside the mechanical ranges (FlightModel.input_bounds), the rotation
  timing within max_rotation_timing of the hover's, and the stroke inside its mechanical limit,
  amplitude / 2 + |offset| <= stroke_max, once per wingbeat;
- the actuator torque: the thorax input that each wingbeat's kinematics need (inverse dynamics of
  the prescribed model, outputs u_stroke/u_rotation) stays inside the torque limit at
  `torque_phases` equally spaced phases of the wingbeat, each phase evaluated at the body state of
  the collocation point nearest to it in time (Collocation.add_path(points=...)), so the d points
  of a wingbeat share the phases. The samples start bounded by lim cos(pi / n), which would bound
  the peak of a sinusoid; the input has odd harmonics (the drag moment goes as the square of the
  stroke rate) and the body moves within a wingbeat, so after each solve the peak over 256 phases
  along the trajectory is computed and the sample bound of each wingbeat whose peak exceeds
  0.999 lim is lowered by the excess (the torque correction, see ManeuverProblem._solve);
- roll and pitch within max_tilt of the hover attitude (away from the pitch singularity at 90
  deg), and the body rates within max_turn_per_beat rad per wingbeat, where averaging over a
  frozen body state holds.

Minimum time: the horizon T (wingbeats) is a decision variable over N equal control intervals
(Collocation(horizon_bounds=...)) and minimised; T* is the minimum time of the averaged model.
The kinematics can change only at wingbeat boundaries, so the maneuver is then flown in
n = ceil(T*) whole wingbeats at minimum effort (integral of |z - z_hover|^2), with the
quadrature and torque corrections; if that has no solution, n + 1, n + 3, n + 7, n + 15. Where
the free-horizon problem does not converge (hop, turn), a shortening search in whole wingbeats
with the NLP's own quadrature stands in for it (ManeuverProblem.minimum_time). T* is a local
optimum of a nonconvex problem: n is minimal for the solutions IPOPT finds, not a global
certificate.

This vehicle turns by coning. Its direct yaw control, the differential stroke offset, needs a
static thorax torque (stiffness x offset) out of the ~12 % of the limit that hover leaves, and
the yaw rate is damped with a time constant of ~2.6 wingbeats (the flapping counter-torque):
a 90 deg turn that way would take hundreds of wingbeats. Rolling and pitching the body in a cone
of half-angle A turns it by 2 pi (1 - cos A) about the vertical per cone (the geometric phase
of the Euler angles), with the strong roll and pitch controls. The initial guess of a turn is
such a cone; the optimiser shapes it.

Every optimum is verified outside the optimiser: its per-wingbeat inputs are re-simulated on the
averaged model with a finer quadrature (n_reference phases) by the RK4 integrator
(vifs_sym.integrators.Simulator), its torque is recomputed over 256 phases of every wingbeat at the
wingbeat's states, and its stroke range checked. `playback` then plays the same inputs open loop
on the full flapping model and measures how far it ends from the averaged prediction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

import vifs_sym as vs
from vifs_sym.averaging import AveragedModel, wingbeat_mean_function
from vifs_sym.body import BODY_STATE
from vifs_sym.integrators import Simulator
from vifs_sym.kinematics import kinematics_layout

from .collocation import Collocation, OCPError

CONTROL_PARAMS = ("amplitude", "offset", "aoa_mid", "rotation_phase")
CONTROLS = [f"{n}_{w}" for w in ("left", "right") for n in CONTROL_PARAMS]
TORQUES = ("u_stroke_l", "u_rotation_l", "u_stroke_r", "u_rotation_r")
KINDS = ("yaw", "hop", "climb")
# the torque correction aims each wingbeat's true peak input at this fraction of the limit
TORQUE_TARGET = 0.999
STATE_NAMES = [n for _, names in BODY_STATE for n in names]
GROUPS = {"position": slice(0, 3), "attitude": slice(3, 6), "velocity": slice(6, 9),
          "rate": slice(9, 12)}
GROUP_UNITS = {"position": "m", "attitude": "rad", "velocity": "m_per_s", "rate": "rad_per_s"}


class ManeuverError(OCPError):
    """A maneuver that cannot be flown; the message names the constraint that cannot be met."""


@dataclass(frozen=True)
class Maneuver:
    """Hover to hover: the end is the start moved by (dx, dy, dz) (inertial, m) and turned by
    dyaw (rad), at rest, at the hover attitude."""

    kind: str
    dx: float = 0.0
    dy: float = 0.0
    dz: float = 0.0
    dyaw: float = 0.0

    @classmethod
    def standard(cls, kind: str, insect: vs.Insect, size: float | None = None) -> Maneuver:
        """yaw: a turn of `size` rad (default 90 deg, to the left); hop: `size` m sideways to
        the left (default three body lengths, taken as three wing lengths, about right for
        flies); climb: `size` m up (default the same three wing lengths)."""
        if kind not in KINDS:
            raise ValueError(f"kind = {kind!r}; expected one of {KINDS}")
        L = insect.wing.length
        if kind == "yaw":
            return cls(kind, dyaw=math.pi / 2 if size is None else float(size))
        d = 3 * L if size is None else float(size)
        return cls(kind, dy=d) if kind == "hop" else cls(kind, dz=d)

    def end_state(self, x_hover: np.ndarray) -> np.ndarray:
        x = np.array(x_hover, float).copy()
        x[6:12] = 0.0
        x[0:3] += (self.dx, self.dy, self.dz)
        x[5] += self.dyaw
        return x

    def describe(self) -> str:
        if self.kind == "yaw" and not (self.dx or self.dy or self.dz):
            return f"yaw turn of {math.degrees(self.dyaw):g} deg"
        parts = [f"{n} {v * 1e3:+.3g} mm" for n, v in (("x", self.dx), ("y", self.dy),
                                                     ("z", self.dz)) if v]
        if self.dyaw:
            parts.append(f"yaw {math.degrees(self.dyaw):+.3g} deg")
        return f"{self.kind} ({', '.join(parts) or 'no displacement'})"

    def to_dict(self) -> dict:
        return {"kind": self.kind, "dx_m": self.dx, "dy_m": self.dy, "dz_m": self.dz,
                "dyaw_rad": self.dyaw}


@dataclass
class ManeuverResult:
    """One optimal maneuver: states at the wingbeat boundaries (SI), the per-wingbeat control
    parameters z (8) and kinematics u (12), and how it was found and checked."""

    insect: str
    maneuver: Maneuver
    n_beats: int
    frequency: float
    objective: str  # "effort" or "peak_torque"
    t: np.ndarray  # (n+1,) s
    x: np.ndarray  # (n+1, 12) SI, at the wingbeat boundaries
    xc: np.ndarray  # (n, d, 12) SI, at the collocation points
    tau: np.ndarray  # (d+1,) collocation abscissae in [0, 1], 0 first
    z: np.ndarray  # (n, 8) control parameters per wingbeat (CONTROLS)
    u: np.ndarray  # (n, 12) kinematics per wingbeat (kinematics_layout)
    cost: float
    torque_ratio: np.ndarray  # (n,) peak |input| / limit per wingbeat, by the optimiser's samples
    peak_torque_bound: float  # the samples' bound, in units of the limit (cos(pi / n_torque))
    torque_limit: float  # N m
    residuals: dict
    solves: list = field(default_factory=list)  # every NLP solved on the way (stats)
    verification: dict = field(default_factory=dict)
    minimum_time: dict | None = None

    @property
    def duration(self) -> float:
        return self.n_beats / self.frequency

    @property
    def solve_time(self) -> float:
        return float(sum(s["wall_s"] for s in self.solves))

    @property
    def iterations(self) -> int:
        return int(sum(s["iterations"] for s in self.solves))

    def state_at(self, t) -> np.ndarray:
        """The collocation polynomials of the state at times t (s), (len(t), 12)."""
        t = np.atleast_1d(np.asarray(t, float))
        d = self.xc.shape[1]
        beats = t * self.frequency
        k = np.clip(np.floor(beats + 1e-9).astype(int), 0, self.n_beats - 1)
        s = beats - k
        pts = np.concatenate([self.x[:-1, None, :], self.xc], axis=1)  # (n, d+1, 12)
        basis = np.ones((t.size, d + 1))
        for j in range(d + 1):
            for r in range(d + 1):
                if r != j:
                    basis[:, j] *= (s - self.tau[r]) / (self.tau[j] - self.tau[r])
        return np.einsum("ij,ijk->ik", basis, pts[k])

    def to_dict(self) -> dict:
        lay = kinematics_layout()
        return {
            "insect": self.insect, "maneuver": self.maneuver.to_dict(),
            "n_beats": self.n_beats, "duration_s": self.duration, "frequency_Hz": self.frequency,
            "objective": self.objective, "cost": self.cost,
            "t_s": self.t.tolist(), "states": STATE_NAMES, "x": self.x.tolist(),
            "controls": CONTROLS, "z_rad": self.z.tolist(),
            "kinematics": lay.names, "u": self.u.tolist(),
            "torque_limit_Nm": self.torque_limit,
            "peak_torque_ratio_per_beat": self.torque_ratio.tolist(),
            "peak_torque_sample_bound": self.peak_torque_bound,
            "residuals": self.residuals, "solves": self.solves,
            "solve_time_s": self.solve_time, "iterations": self.iterations,
            "verification": self.verification, "minimum_time": self.minimum_time,
        }


class ManeuverProblem:
    """The averaged vehicle and its limits, for maneuvers from its hover trim."""

    def __init__(self, insect: vs.Insect, u_hover, x_hover, n_phase: int = 16,
                 torque_phases: int = 32, degree: int = 3, max_tilt: float = math.radians(60),
                 max_turn_per_beat: float = 0.2, max_rotation_timing: float = math.radians(20),
                 n_reference: int = 128, max_corrections: int = 8, correction_tol: float = 3e-3,
                 max_iter: int = 500, first_try_iter: int = 150, log=None):
        """log: called with one line of text after every NLP (progress of long searches)."""
        self.insect = insect
        self.model = m = vs.FlightModel(insect, drive="prescribed")
        self.u_hover = np.asarray(u_hover, float).ravel()
        self.x_hover = np.asarray(x_hover, float).ravel()
        if self.u_hover.size != 12 or self.x_hover.size != 12:
            raise ValueError("u_hover and x_hover must have 12 entries each (kinematics_layout "
                             "and the body state)")
        self.n_phase, self.torque_phases, self.degree = n_phase, torque_phases, degree
        self.max_tilt, self.max_iter, self.first_try_iter = max_tilt, max_iter, first_try_iter
        self.log = log
        self.n_reference, self.max_corrections = n_reference, max_corrections
        self.correction_tol = correction_tol
        self._f_ref = None
        self.max_rate = max_turn_per_beat * insect.kinematics.frequency
        self.frequency = f = insect.kinematics.frequency
        self.limit = insect.actuator.torque_limit
        # samples 1/n apart miss the peak of a sinusoid by at most a phase of pi/n
        self.bound = math.cos(math.pi / torque_phases)
        lay = kinematics_layout()
        self.idx = [lay.index(n) for n in CONTROLS]
        self.z_hover = self.u_hover[self.idx]
        lo, hi = m.input_bounds()
        self.z_lo, self.z_hi = lo[self.idx], hi[self.idx]
        for i, n in enumerate(CONTROLS):
            if n.startswith("rotation_phase"):
                self.z_lo[i] = max(self.z_lo[i], self.z_hover[i] - max_rotation_timing)
                self.z_hi[i] = min(self.z_hi[i], self.z_hover[i] + max_rotation_timing)
        L = insect.wing.length
        self.scale = np.r_[np.full(3, L), np.ones(3), np.full(3, 0.1 * L * f), np.full(3, 0.1 * f)]
        self.tau = np.append(0.0, ca.collocation_points(degree, "radau"))

        xs, z, t = ca.SX.sym("x", 12), ca.SX.sym("z", 8), ca.SX.sym("t")
        D = ca.DM(self.scale)
        x = xs * D
        u = self._u_expr(z)
        xdot = wingbeat_mean_function(m, n_phase)(x, u, m.p0)[1]
        self.f = ca.Function("maneuver_dynamics", [xs, z, t], [xdot / D / f])
        # The actuator input at phase i / n of a wingbeat is checked at the body state of the
        # collocation point nearest in time (the state the wing meets at that phase): point j
        # takes the phases between the midpoints to its neighbours, so the d points of an
        # interval share the n phases and each costs ~n / d model evaluations.
        tc = self.tau[1:]
        edges = [0.0] + [(tc[j] + tc[j + 1]) / 2 for j in range(degree - 1)] + [1.0]
        first = [math.ceil(e * torque_phases - 1e-9) for e in edges]
        sel = [m.output.index(n) for n in TORQUES]
        self.torque = []  # per collocation point j = 1..d: (x, z, t) -> inputs / limit
        for j in range(degree):
            cols = [m.function.call({"x": x, "u": u, "p": m.p0, "t": i / (torque_phases * f)}
                                    )["y"][sel] for i in range(first[j], first[j + 1])]
            self.torque.append(ca.Function(f"maneuver_torque_{j + 1}", [xs, z, t],
                                           [ca.vertcat(*cols) / self.limit]))
        # the stroke's mechanical range depends on the controls only: once per interval
        mech = []
        for w in range(2):
            a, o = z[4 * w], z[4 * w + 1]
            mech += [a / 2 + o, a / 2 - o]
        self.mech = ca.Function("maneuver_stroke", [xs, z, t], [ca.vertcat(*mech)])
        self.stroke_max = insect.limits.stroke_max
        self._dense = None
        self._resim: tuple[int, Simulator] | None = None
        self._playback: dict[int, Simulator] = {}
        self.hover_torque_ratio = self.peak_torque_ratio(self.x_hover, self.u_hover)

    # --- helpers --------------------------------------------------------------------------

    def _u_expr(self, z):
        u = [ca.SX(float(v)) for v in self.u_hover]
        for i, j in enumerate(self.idx):
            u[j] = z[i]
        return ca.vertcat(*u)

    def kinematics(self, z) -> np.ndarray:
        """The 12 kinematic parameters of control parameters z (8), or (n, 8) -> (n, 12)."""
        z = np.atleast_2d(np.asarray(z, float))
        u = np.tile(self.u_hover, (z.shape[0], 1))
        u[:, self.idx] = z
        return u

    def peak_torque_ratio(self, x, u, n_phase: int = 256) -> float:
        """max |actuator input| / limit over n_phase phases of one wingbeat of kinematics u at the
        frozen body state x (the prescribed model's inverse dynamics)."""
        if self._dense is None or self._dense[0] != n_phase:
            X, U = ca.MX.sym("x", 12), ca.MX.sym("u", 12)
            t = ca.DM(np.arange(n_phase) / (n_phase * self.frequency)).T
            res = self.model.function.map(n_phase).call(
                {"x": ca.repmat(X, 1, n_phase), "u": ca.repmat(U, 1, n_phase),
                 "p": ca.repmat(ca.DM(self.model.p0), 1, n_phase), "t": t})
            sel = [self.model.output.index(n) for n in TORQUES]
            self._dense = (n_phase, ca.Function("dense_torque", [X, U],
                                                [ca.mmax(ca.fabs(res["y"][sel, :]))]))
        return float(self._dense[1](x, u)) / self.limit

    def _initial_guess(self, man: Maneuver, n: int):
        """A smooth step from the start to the end (3 s^2 - 2 s^3) with consistent rates; a
        turn adds a cone of roll and pitch (yaw per cone ~ pi A^2), the way this vehicle turns:
        its direct yaw control, the differential stroke offset, needs a static thorax torque
        that the hover leaves little room for."""
        x0, xT = self.x_hover, man.end_state(self.x_hover)
        s = np.linspace(0, 1, n + 1)
        sig, dsig = 3 * s**2 - 2 * s**3, 6 * s * (1 - s)
        T = n / self.frequency
        x = x0 + np.outer(sig, xT - x0)
        x[:, 6:12] = 0.0
        v_in = np.outer(dsig, xT[:3] - x0[:3]) / T
        for k in range(n + 1):
            c, sn = np.cos(x[k, 5]), np.sin(x[k, 5])
            x[k, 6] = c * v_in[k, 0] + sn * v_in[k, 1]
            x[k, 7] = -sn * v_in[k, 0] + c * v_in[k, 1]
            x[k, 8] = v_in[k, 2]
        rates = np.zeros((n + 1, 3))  # Euler-angle rates
        rates[:, 2] = dsig * (xT[5] - x0[5]) / T
        if abs(man.dyaw) > 1e-9:
            A = min(0.5, 0.5 * self.max_tilt, math.sqrt(abs(man.dyaw) / math.pi))
            m = max(1, math.ceil(abs(man.dyaw) / (math.pi * A**2) - 1e-9))
            w = 2 * math.pi * m * math.copysign(1.0, man.dyaw)
            env, denv = np.sin(math.pi * s) ** 2, math.pi * np.sin(2 * math.pi * s)
            x[:, 3] += A * env * np.cos(w * s)
            x[:, 4] += A * env * np.sin(w * s)
            rates[:, 0] = A * (denv * np.cos(w * s) - env * w * np.sin(w * s)) / T
            rates[:, 1] = A * (denv * np.sin(w * s) + env * w * np.cos(w * s)) / T
        for k in range(n + 1):  # body rates from the Euler-angle rates: w = W^-1 (angle rates)
            r, p = x[k, 3], x[k, 4]
            W = np.array([[1, np.sin(r) * np.tan(p), np.cos(r) * np.tan(p)],
                          [0, np.cos(r), -np.sin(r)],
                          [0, np.sin(r) / np.cos(p), np.cos(r) / np.cos(p)]])
            x[k, 9:12] = np.linalg.solve(W, rates[k])
        return x, np.tile(self.z_hover, (n, 1))

    @staticmethod
    def _resample(x_old: np.ndarray, z_old: np.ndarray, T_old: float, n: int):
        """States (N+1, 12) and controls (N, 8) over a horizon of T_old wingbeats, stretched to
        n wingbeats (velocities and rates scaled to match)."""
        N = z_old.shape[0]
        s_old, s_new = np.linspace(0, 1, N + 1), np.linspace(0, 1, n + 1)
        x = np.array([np.interp(s_new, s_old, x_old[:, i]) for i in range(12)]).T
        x[:, 6:12] *= T_old / n
        mid_old, mid_new = (np.arange(N) + 0.5) / N, (np.arange(n) + 0.5) / n
        z = np.array([np.interp(mid_new, mid_old, z_old[:, i]) for i in range(8)]).T
        return x, z

    # --- the optimal control problems -------------------------------------------------------

    def _times(self, n: int) -> np.ndarray:
        """The collocation points' times (wingbeats), in the order Collocation uses."""
        return np.array([k + self.tau[j] for k in range(n) for j in range(1, self.degree + 1)])

    def _collocation(self, man: Maneuver, n: int, problem: str = "effort", bias=None,
                     horizon_bounds=None, sample_bound=None) -> Collocation:
        """problem: "effort" (integral of |z - z_hover|^2 over n wingbeats), "time" (the horizon
        free within horizon_bounds, in wingbeats, over n intervals, minimised) or "peak torque"
        (the torque bound s, in units of the limit, a constant 13th state, minimised).
        bias: (n d, 12) scaled corrections added to the dynamics at the collocation points
        (the quadrature correction, see _solve), looked up by the point's time (fixed horizon).
        sample_bound: (n,) the bound on each interval's torque samples, in units of the limit
        (default cos(pi / torque_phases); lowered by the torque correction of _solve)."""
        d = self.degree
        elastic = problem == "peak torque"
        nx = 13 if elastic else 12
        xs, z, t = ca.SX.sym("x", nx), ca.SX.sym("z", 8), ca.SX.sym("t")
        xdot = self.f(xs[:12], z, t)
        if bias is not None:
            for tk, bk in zip(self._times(n), bias, strict=True):
                xdot += ca.DM(bk) * (ca.fabs(t - tk) < 1e-6)
        f = ca.Function("maneuver_dynamics_oc", [xs, z, t],
                        [ca.vertcat(xdot, 0) if elastic else xdot])
        if problem == "time":
            oc = Collocation(f, n, degree=d, scheme="radau", horizon_bounds=horizon_bounds)
        else:
            oc = Collocation(f, n, degree=d, scheme="radau", horizon=float(n))
        for j, tq in enumerate(self.torque, start=1):
            if elastic:
                g = ca.Function("torque_elastic", [xs, z, t], [tq(xs[:12], z, t) / xs[12]])
                oc.add_path("actuator torque limit (elastic)", g, -1.0, 1.0, points=[j])
            else:
                b = np.full(n, self.bound) if sample_bound is None else sample_bound
                oc.add_path("actuator torque limit", tq, -b[:, None], b[:, None], points=[j])
        # the 13-state elastic problem needs the 12-state functions wrapped
        mech = (ca.Function("stroke", [xs, z, t], [self.mech(xs[:12], z, t)]) if elastic
                else self.mech)
        oc.add_path("stroke mechanical limit", mech, -np.inf, self.stroke_max, points=[d])
        D = np.r_[self.scale, 1.0] if elastic else self.scale
        x0 = np.r_[self.x_hover, 0.0][:nx] / D
        xT = np.r_[man.end_state(self.x_hover), 0.0][:nx] / D
        lo, hi = np.full(nx, -np.inf), np.full(nx, np.inf)
        lo[3:5], hi[3:5] = self.x_hover[3:5] - self.max_tilt, self.x_hover[3:5] + self.max_tilt
        lo[9:12], hi[9:12] = -self.max_rate / D[9:12], self.max_rate / D[9:12]
        x0_lo, x0_hi, xT_lo, xT_hi = x0.copy(), x0.copy(), xT.copy(), xT.copy()
        if elastic:
            lo[12], hi[12] = 0.1, 10.0
            x0_lo[12], x0_hi[12], xT_lo[12], xT_hi[12] = 0.1, 10.0, 0.1, 10.0
        oc.set_bounds(x=(lo, hi), u=(self.z_lo, self.z_hi), x0=(x0_lo, x0_hi),
                      xT=(xT_lo, xT_hi))
        X, Z, T = ca.SX.sym("x", nx), ca.SX.sym("z", 8), ca.SX.sym("t")
        effort = ca.sumsqr(Z - ca.DM(self.z_hover))
        # time and peak torque are the objectives there; a small effort term makes the
        # optimum unique where they leave the controls free
        weight = 1.0 if problem == "effort" else 1e-3
        oc.set_lagrange(ca.Function("effort", [X, Z, T], [weight * effort]))
        A, B, TT = ca.SX.sym("a", nx), ca.SX.sym("b", nx), ca.SX.sym("T")
        if elastic:
            oc.set_mayer(ca.Function("peak", [A, B, TT], [A[12]]))
        elif problem == "time":
            oc.set_mayer(ca.Function("duration", [A, B, TT], [TT]))
        return oc

    def _quadrature_bias(self, r, n: int) -> np.ndarray:
        """(n d, 12): the reference averaged dynamics (n_reference phases) less the NLP's
        (n_phase phases) at the collocation points of a solution, scaled."""
        M = n * self.degree
        xs = r.xc[:, :, :12].reshape(M, 12)
        z = np.repeat(r.u, self.degree, axis=0)
        lo = self.f.map(M)(xs.T, z.T, self._times(n)[None, :]).full().T
        ref = self._reference_f().map(M)(xs.T, z.T).full().T
        return ref - lo

    def _reference_f(self) -> ca.Function:
        if self._f_ref is None:
            xs, z = ca.SX.sym("x", 12), ca.SX.sym("z", 8)
            D = ca.DM(self.scale)
            mean = wingbeat_mean_function(self.model, self.n_reference)
            xdot = mean(xs * D, self._u_expr(z), self.model.p0)[1]
            self._f_ref = ca.Function("maneuver_dynamics_ref", [xs, z],
                                      [xdot / D / self.frequency])
        return self._f_ref

    def _solve(self, man: Maneuver, n: int, problem: str, start=None, max_iter=None,
               correct: bool = True, horizon_bounds=None, T_guess=None):
        """Solve one NLP; with correct=True (fixed horizon only), then correct it and re-solve
        warm until the corrections stop changing:
        - quadrature: add to the dynamics the difference between the reference quadrature
          (n_reference phases) and the NLP's at the collocation points of the last solution.
          At the end the collocation equations hold for the reference averaged model
          (zero-order correction: feasible for it, optimal up to the derivative mismatch). The
          quadrature of a moving body converges slowly in the number of phases (the smoothed
          sign of the air-relative wing velocity has a 1 cm/s corner), which is why 16 phases
          alone are not enough and 128 everywhere would be too slow.
        - torque: where a wingbeat's peak input over 256 phases along the trajectory
          (trajectory_torque_ratio) exceeds the limit, lower that wingbeat's bound on the
          samples by the excess. The samples miss the peak by the harmonics of the input
          waveform and by the body motion within the wingbeat; both are small and smooth, so
          one or two rounds settle it.
        After max_corrections rounds a peak input still over the limit is a failure (OCPError);
        a quadrature change still above correction_tol is accepted, and the verification's
        re-simulation on the reference model says what it leaves."""
        x, z = start if start is not None else self._initial_guess(man, n)
        xs = x / self.scale
        if problem == "peak torque":
            xs = np.c_[xs, np.full(n + 1, 1.0)]
        opts = {"mu_strategy": "adaptive", "max_iter": max_iter or self.max_iter}
        if problem == "time":
            # the time-optimal controls ride many constraints at once (torque, rates, tilt),
            # where the last digits of optimality cost hundreds of iterations; an iterate that
            # is feasible to 1e-8 and optimal to 1e-5 for 5 iterations is the answer
            opts.update(acceptable_tol=1e-5, acceptable_iter=5,
                        acceptable_constr_viol_tol=1e-8)
        bias, r, total = None, None, {"iterations": 0, "wall_s": 0.0}
        sample_bound = np.full(n, self.bound)
        change, rounds, history = math.inf, 0, []
        correct = correct and problem == "effort"
        while True:
            oc = self._collocation(man, n, problem, bias, horizon_bounds, sample_bound)
            try:
                if r is None:
                    r = oc.solve(oc.initial_guess(x=xs, u=z, T=T_guess), ipopt_options=opts)
                else:
                    r = oc.solve(warm=r, ipopt_options=opts)
            except OCPError as e:
                e.stats = {"n_beats": n, "problem": problem,
                           **(e.result.stats if e.result is not None else {}),
                           "corrections": rounds}
                if self.log:
                    self.log(f"{man.describe()}, {n} intervals, {problem}: no solution "
                             f"({e.stats.get('return_status')}, "
                             f"{e.stats.get('wall_s', 0):.1f} s)")
                raise
            total["iterations"] += r.stats["iterations"]
            total["wall_s"] += r.stats["wall_s"]
            if not correct:
                break
            new = self._quadrature_bias(r, n)
            change = float(np.max(np.abs(new - (0 if bias is None else bias))))
            dense = self.trajectory_torque_ratio(self._result(man, n, r, problem, []))
            excess = np.maximum(dense / TORQUE_TARGET, 1.0)
            history.append({"quadrature_change": change,
                            "peak_torque_ratio": float(dense.max())})
            inside = dense.max() <= 1.0  # the correction aims at TORQUE_TARGET, for margin
            if inside and (change < self.correction_tol and excess.max() <= 1.0
                           or rounds >= self.max_corrections):
                break  # an unsettled quadrature shows in the verification's re-simulation
            if rounds >= self.max_corrections:
                err = OCPError(
                    f"the torque correction did not bring the peak input inside the limit in "
                    f"{rounds} rounds (peak input {dense.max():.4f} of the limit; last "
                    f"quadrature change {change:.3g})", r)
                err.stats = {"n_beats": n, "problem": problem, **r.stats,
                             "corrections": rounds, "correction_history": history}
                if self.log:
                    self.log(f"{man.describe()}, {n} intervals, {problem}: {err} "
                             f"({total['wall_s']:.1f} s)")
                raise err
            bias, rounds = new, rounds + 1
            sample_bound = sample_bound / excess
        r.stats.update(total, corrections=rounds,
                       quadrature_residual=change if correct else None,
                       correction_history=history,
                       torque_sample_bound=sample_bound.tolist())
        if self.log:
            extra = (f", peak input {r.x[0, 12]:.4f} of the limit" if problem == "peak torque"
                     else f", {r.T:.3f} wingbeats" if problem == "time" else "")
            self.log(f"{man.describe()}, {n} intervals, {problem}: {total['iterations']} "
                     f"iterations ({rounds} corrections), {total['wall_s']:.1f} s{extra}")
        return oc, r

    def _result(self, man: Maneuver, n: int, r, problem: str, solves: list) -> ManeuverResult:
        D = self.scale
        x = r.x[:, :12] * D
        xc = r.xc[:, :, :12] * D
        z = r.u
        xs = r.xc[:, :, :12]
        per_point = np.zeros((n, self.degree))
        for j, tq in enumerate(self.torque):
            vals = tq.map(n)(xs[:, j].T, z.T, np.zeros((1, n))).full()
            per_point[:, j] = np.max(np.abs(vals), axis=0)
        res = ManeuverResult(
            insect=self.insect.name, maneuver=man, n_beats=n, frequency=self.frequency,
            objective=problem, t=np.arange(n + 1) / self.frequency, x=x, xc=xc, tau=self.tau,
            z=z, u=self.kinematics(z), cost=r.cost, torque_ratio=per_point.max(axis=1),
            peak_torque_bound=self.bound, torque_limit=self.limit, residuals=r.residuals,
            solves=solves)
        if problem == "peak torque":
            res.minimum_time = {"peak_torque_ratio_needed": float(r.x[0, 12])}
        return res

    @staticmethod
    def _stats(r, n: int, problem: str) -> dict:
        return {"n_intervals": n, "problem": problem,
                **{k: r.stats.get(k) for k in ("return_status", "iterations", "wall_s",
                                               "n_variables", "n_constraints", "corrections",
                                               "quadrature_residual", "correction_history")},
                **({"peak_torque_ratio": float(r.x[0, 12])} if problem == "peak torque"
                   else {}),
                **({"horizon_beats": r.T} if problem == "time" else {})}

    def peak_torque_needed(self, man: Maneuver, n: int, start=None) -> ManeuverResult:
        """The maneuver in n wingbeats that needs the least peak actuator input (the elastic
        problem); its minimum_time['peak_torque_ratio_needed'] is that peak / limit."""
        try:
            _, r = self._solve(man, n, "peak torque", start, correct=False)
        except OCPError as e:
            raise ManeuverError(
                f"{self.insect.name}: a {man.describe()} in {n} wingbeat(s) is out of reach even "
                f"with unlimited actuator torque: {_reason(e, self)}", e.result) from e
        return self._result(man, n, r, "peak torque", [self._stats(r, n, "peak torque")])

    def solve(self, man: Maneuver, n_beats: int, start=None, verify: bool = True
              ) -> ManeuverResult:
        """The minimum-effort maneuver in n_beats wingbeats, inside every limit.

        The effort problem is tried first with a budget of first_try_iter IPOPT iterations.
        If it finds nothing, the elastic problem (peak input minimised) says whether the torque
        limit is what cannot be met, and the ManeuverError names it with the input the maneuver
        would need; if the elastic optimum is inside the limit, the effort problem is solved
        again from it, and a failure then is named as such."""
        if n_beats < 1:
            raise ValueError(f"n_beats = {n_beats}; expected >= 1")
        self._check_hover()
        self._check_turn(man, n_beats)
        solves = []
        try:
            _, r = self._solve(man, n_beats, "effort", start, max_iter=self.first_try_iter)
            r_out = self._result(man, n_beats, r, "effort", [self._stats(r, n_beats, "effort")])
        except OCPError as e:
            solves.append(getattr(e, "stats", {}))
            el = self.peak_torque_needed(man, n_beats, start)
            solves += el.solves
            s = el.minimum_time["peak_torque_ratio_needed"]
            if s > self.bound:
                raise ManeuverError(
                    f"{self.insect.name}: a {man.describe()} in {n_beats} wingbeat(s) cannot "
                    f"be flown: the constraint that cannot be met is the actuator torque limit; "
                    f"it needs at least {s * self.limit * 1e6:.3g} uN m peak input, "
                    f"{s / self.bound * 100:.0f} % of the usable "
                    f"{self.bound * self.limit * 1e6:.3g} uN m (limit "
                    f"{self.limit * 1e6:.3g} uN m, sampled at {self.torque_phases} phases); "
                    "more wingbeats or a stronger actuator would do", el) from e
            try:
                _, r = self._solve(man, n_beats, "effort", (el.x, el.z))
            except OCPError as e2:
                raise ManeuverError(
                    f"{self.insect.name}: no {man.describe()} in {n_beats} wingbeat(s) found: "
                    f"with the NLP's {self.n_phase}-phase quadrature it needs "
                    f"{s * self.limit * 1e6:.3g} uN m peak input, inside the limit, but with "
                    f"the {self.n_reference}-phase correction {_reason(e2, self)}; more "
                    "wingbeats would do", e2.result) from e2
            r_out = self._result(man, n_beats, r, "effort", solves + [
                self._stats(r, n_beats, "effort")])
        else:
            r_out.solves = solves + r_out.solves
        if verify:
            self.verify(r_out)
        return r_out

    def _turn_per_beat(self) -> float:
        """The most yaw one wingbeat can give: |yaw rate| <= (|wy| + |wz|) / cos(pitch), each
        rate within max_rate."""
        tilt = min(self.max_tilt + abs(self.x_hover[4]), 1.5)
        return 2 * self.max_rate / math.cos(tilt) / self.frequency

    def _check_turn(self, man: Maneuver, n_beats: int):
        """A turn needs some body rotation per wingbeat; the rates are bounded (averaging)."""
        reach = self._turn_per_beat() * n_beats
        if abs(man.dyaw) > reach:
            raise ManeuverError(
                f"{self.insect.name}: a {man.describe()} in {n_beats} wingbeat(s) cannot be "
                f"flown: the constraint that cannot be met is the bound on the body rates "
                f"({self.max_rate:.3g} rad/s = {self.max_rate / self.frequency:.3g} rad per "
                f"wingbeat, where the frozen-state averaging holds), which turns the body by at "
                f"most {math.degrees(reach):.3g} deg in {n_beats} wingbeat(s)")

    def minimum_time(self, man: Maneuver, n_guess: int = 20, n_max: int = 400,
                     time_iter: int = 200, verify: bool = True) -> ManeuverResult:
        """The maneuver in the fewest whole wingbeats inside every limit, flown with minimum
        effort.

        1. The minimum-effort maneuver in n_guess wingbeats (a feasible start; quick where it
           exists), or in 1.5 times as many while it has no solution.
        2. The free-time problem from it: the horizon T (wingbeats) over N = n_guess equal
           control intervals, minimised, within time_iter IPOPT iterations. Converged, T* is
           the minimum time of the averaged model and n = ceil(T*); the time-optimal controls
           of a turn ride the torque, rate and tilt bounds at once and IPOPT may not converge
           in the budget, and then its last feasible T is only an upper bound, as is n_guess
           if no feasible T came out.
        3. The minimum-effort maneuver in n whole wingbeats with the quadrature and torque
           corrections (n + 1, n + 3, n + 7, n + 15 while that has no solution).
        4. Where T* is not a converged minimum, before 3: fewer wingbeats with the NLP's own
           quadrature (quick), each started from the last maneuver found, in steps of 20 % of n
           halved after each failure down to one; n is then the fewest wingbeats for which
           IPOPT found a solution, and the result says so.
        A local optimum of a nonconvex problem either way: n is minimal for the solutions IPOPT
        finds, not a global certificate."""
        self._check_hover()
        self._check_turn(man, n_max)
        lowest = max(1, math.ceil(abs(man.dyaw) / self._turn_per_beat() - 1e-9))
        N = max(n_guess, lowest)
        solves = []
        while True:  # n_guess wingbeats, 1.5 times more while that has no solution
            try:
                _, r = self._solve(man, N, "effort", self._initial_guess(man, N),
                                   max_iter=self.first_try_iter, correct=False)
                solves.append(self._stats(r, N, "effort"))
                start = (r.x * self.scale, r.u)
                break
            except OCPError as e:
                solves.append(getattr(e, "stats", {}))
                if N >= n_max:
                    raise ManeuverError(
                        f"{self.insect.name}: no {man.describe()} found in up to {n_max} "
                        f"wingbeats: {_reason(e, self)}", e.result) from e
                N = min(n_max, math.ceil(1.5 * N))
        T_star, converged = float(N), False
        try:
            _, r = self._solve(man, N, "time", start, max_iter=time_iter,
                               horizon_bounds=(float(lowest), float(n_max)), T_guess=float(N))
            solves.append(self._stats(r, N, "time"))
            T_star, converged, path = r.T, True, (r.x[:, :12] * self.scale, r.u, r.T)
        except OCPError as e:
            solves.append(getattr(e, "stats", {}))
            last = e.result
            if last is not None and last.residuals["max_violation"] < 1e-6:
                T_star, path = last.T, (last.x[:, :12] * self.scale, last.u, last.T)
            else:
                path = (start[0], start[1], float(N))
        n = max(lowest, math.ceil(T_star - 1e-6))
        shorter_failed = None
        if not converged:
            # shorten with the NLP's own quadrature (quick); the corrected problem decides below
            if n < N:  # the time problem's last feasible T: check ceil(T) first
                try:
                    _, r = self._solve(man, n, "effort", self._resample(*path, n),
                                       max_iter=self.first_try_iter, correct=False)
                    solves.append(self._stats(r, n, "effort"))
                    path = (r.x * self.scale, r.u, float(n))
                except OCPError as e:
                    solves.append(getattr(e, "stats", {}))
                    n, path = N, (start[0], start[1], float(N))
            step, failed = max(1, round(0.2 * n)), lowest - 1  # failed: the most that had none
            while n - 1 > failed:
                m = max(failed + 1, n - step)
                try:
                    _, r = self._solve(man, m, "effort", self._resample(*path, m),
                                       max_iter=self.first_try_iter, correct=False)
                    solves.append(self._stats(r, m, "effort"))
                    path, n = (r.x * self.scale, r.u, float(m)), m
                except OCPError as e:
                    solves.append(getattr(e, "stats", {}))
                    failed, step = m, max(1, step // 2)
            shorter_failed = n - 1 == failed
        # the corrected problem; 1, 3, 7, 15 wingbeats more while it has no solution (at the
        # edge the 128-phase model can need several more than the NLP's own quadrature)
        first_n, tries = n, [n + k for k in (0, 1, 3, 7, 15) if n + k <= n_max]
        for i, n in enumerate(tries):
            try:
                _, r = self._solve(man, n, "effort", self._resample(*path, n))
                best = self._result(man, n, r, "effort", [self._stats(r, n, "effort")])
                break
            except OCPError as e:
                solves.append(getattr(e, "stats", {}))
                if i == len(tries) - 1:
                    raise ManeuverError(
                        f"{self.insect.name}: no {man.describe()} found in {first_n} to {n} "
                        f"wingbeats with the {self.n_reference}-phase correction: "
                        f"{_reason(e, self)}", e.result) from e
                shorter_failed = True
        if verify:
            self.verify(best)
        best.solves = solves + best.solves
        best.minimum_time = {
            "n_beats": n, "duration_s": n / self.frequency,
            "time_problem_converged": converged,
            "minimum_time_beats": T_star if converged else None,
            "minimum_time_s": T_star / self.frequency if converged else None,
            "time_upper_bound_beats": None if converged else T_star,
            "control_intervals": N, "hover_torque_ratio": self.hover_torque_ratio,
            "one_wingbeat_less": ("excluded by T*" if converged else
                                  "no solution found" if shorter_failed else "not tried"),
            "definition": "T*: the least horizon of the averaged model with the controls held "
                          "over N equal intervals; flown in n = ceil(T*) whole wingbeats (or the "
                          "next n that has a solution) at minimum effort; where T* did not "
                          "converge, n is the fewest wingbeats with a solution found counting "
                          "down",
        }
        return best

    def _check_hover(self):
        if self.hover_torque_ratio > self.bound:
            raise ManeuverError(
                f"{self.insect.name}: the hover kinematics alone need "
                f"{self.hover_torque_ratio * self.limit * 1e6:.3g} uN m peak actuator input, "
                f"more than the usable {self.bound * self.limit * 1e6:.3g} uN m (limit "
                f"{self.limit * 1e6:.3g} uN m): the constraint that cannot be met is the "
                "actuator torque limit, at the hover that every maneuver starts and ends in")

    # --- checks outside the optimiser ----------------------------------------------------------

    def verify(self, res: ManeuverResult, steps_per_beat: int = 8, n_phase: int | None = None,
               compiled: bool = False) -> dict:
        """Re-simulate the per-wingbeat inputs on the averaged model with twice the NLP's
        quadrature order (n_phase) by the RK4 Simulator, recompute each wingbeat's peak torque
        over 256 phases at its start and collocation states, and check the stroke range; stored
        in res.verification. compiled=False runs the Simulator in CasADi's virtual machine (the
        same numbers): its C code, n_phase model evaluations inlined, takes ~25 s to compile
        at 96 phases, far more than the run."""
        n_phase = self.n_reference if n_phase is None else n_phase
        if self._resim is None or self._resim[0] != n_phase:
            self._resim = n_phase, Simulator(AveragedModel(self.insect, n_phase), steps_per_beat,
                                             compiled=compiled, outputs=False)
        sim = self._resim[1]
        run = sim.run(res.n_beats, x0=res.x[0], u=res.u)
        xb = run.x[::sim.steps_per_beat]
        err = xb - res.x
        peaks = self.trajectory_torque_ratio(res)
        a, o = res.z[:, [0, 4]], res.z[:, [1, 5]]
        stroke = np.max(a / 2 + np.abs(o))
        z_in = bool(np.all(res.z >= self.z_lo - 1e-6) and np.all(res.z <= self.z_hi + 1e-6))
        res.verification = {
            "resimulation": f"averaged model, {n_phase} phases, RK4 {steps_per_beat} steps per "
                            f"wingbeat, compiled={sim.compiled}",
            **{f"resim_max_{g}_error_{GROUP_UNITS[g]}": float(np.max(np.abs(err[:, s])))
               for g, s in GROUPS.items()},
            **{f"resim_final_{g}_error_{GROUP_UNITS[g]}": float(np.linalg.norm(err[-1, s]))
               for g, s in GROUPS.items()},
            "peak_torque_ratio_along_trajectory": peaks.tolist(),
            "max_peak_torque_ratio": float(peaks.max()),
            "inside_torque_limit": bool(peaks.max() <= 1.0),
            "max_stroke_rad": float(stroke), "stroke_max_rad": self.stroke_max,
            "inside_stroke_limit": bool(stroke <= self.stroke_max + 1e-9),
            "inside_parameter_bounds": z_in,
            "max_body_rotation_per_beat_rad": float(np.max(
                np.linalg.norm(np.r_[res.x[:, 9:12], res.xc.reshape(-1, 12)[:, 9:12]], axis=1))
                / self.frequency),
        }
        return res.verification

    def trajectory_torque_ratio(self, res: ManeuverResult, n_phase: int = 256) -> np.ndarray:
        """Per wingbeat: max |actuator input| / limit over n_phase phases, each at the body
        state the averaged trajectory has at that moment (the collocation polynomials): the
        prescribed model's inverse dynamics along the maneuver."""
        n = res.n_beats
        beats = (np.arange(n)[:, None] + np.arange(n_phase)[None, :] / n_phase).ravel()
        t = beats / self.frequency
        X = res.state_at(t)
        U = np.repeat(res.u, n_phase, axis=0)
        fn = self.model.function.map(t.size)
        y = fn.call({"x": X.T, "u": U.T, "p": np.tile(self.model.p0[:, None], (1, t.size)),
                     "t": t[None, :]})["y"].full()
        sel = [self.model.output.index(k) for k in TORQUES]
        return np.abs(y[sel, :]).reshape(4, n, n_phase).max(axis=(0, 2)) / self.limit

    # --- the full flapping model ------------------------------------------------------------

    def playback(self, res: ManeuverResult, x0=None, u_hover_full=None, steps_per_beat: int = 40,
                 compiled: bool = True) -> Playback:
        """The per-wingbeat kinematics played open loop on the full flapping model (compiled
        Simulator), from x0 (default the averaged hover state; better the periodic hover orbit's
        state at phase 0, ocp.trim.periodic_orbit). u_hover_full: the full model's own hover
        kinematics (the periodic orbit's); the playback then adds u_hover_full - u_hover to every
        wingbeat, so that a maneuver that only hovers replays the periodic orbit exactly."""
        if steps_per_beat not in self._playback:
            self._playback[steps_per_beat] = Simulator(self.model, steps_per_beat,
                                                       compiled=compiled)
        sim = self._playback[steps_per_beat]
        S = steps_per_beat
        x0 = self.x_hover if x0 is None else np.asarray(x0, float).ravel()
        du = np.zeros(12) if u_hover_full is None else np.asarray(u_hover_full) - self.u_hover
        run = sim.run(res.n_beats, x0=x0, u=res.u + du)
        x_avg = res.state_at(run.t)
        sel = [self.model.output.index(n) for n in TORQUES]
        per_beat = np.abs(run.y[:, sel]).reshape(res.n_beats, S, -1).max(axis=(1, 2))
        # wingbeat means (the rectangle rule over each wingbeat's steps, for both trajectories)
        nb = res.n_beats
        mean_full = run.x[:-1].reshape(nb, S, 12).mean(axis=1)
        mean_avg = x_avg[:-1].reshape(nb, S, 12).mean(axis=1)
        return Playback(maneuver=res.maneuver, n_beats=nb, steps_per_beat=S, t=run.t,
                        x_full=run.x, x_avg=x_avg, beat_mean_full=mean_full,
                        beat_mean_avg=mean_avg, x0=x0, u_offset=du,
                        peak_torque_ratio_per_beat=per_beat / self.limit, compiled=sim.compiled)


@dataclass
class Playback:
    """The full flapping model flying a maneuver's per-wingbeat kinematics open loop."""

    maneuver: Maneuver
    n_beats: int
    steps_per_beat: int
    t: np.ndarray  # (n S + 1,) s
    x_full: np.ndarray  # (n S + 1, 12) full model
    x_avg: np.ndarray  # (n S + 1, 12) averaged optimum (collocation polynomials) at the same t
    beat_mean_full: np.ndarray  # (n, 12) wingbeat means
    beat_mean_avg: np.ndarray
    x0: np.ndarray
    u_offset: np.ndarray
    peak_torque_ratio_per_beat: np.ndarray  # max |actuator input| / limit over each wingbeat
    compiled: bool = True

    @property
    def peak_torque_ratio(self) -> float:
        return float(self.peak_torque_ratio_per_beat.max())

    @staticmethod
    def _norms(dx: np.ndarray) -> dict:
        return {f"{g}_{GROUP_UNITS[g]}": float(np.linalg.norm(dx[..., s], axis=-1).max()
                                               if dx.ndim > 1 else np.linalg.norm(dx[s]))
                for g, s in GROUPS.items()}

    @property
    def final_deviation(self) -> dict:
        """|full - averaged| at the end of the maneuver, per group (norms, SI)."""
        return self._norms(self.x_full[-1] - self.x_avg[-1])

    @property
    def final_beat_mean_deviation(self) -> dict:
        """The same between the wingbeat means of the last wingbeat (free of the flapping
        ripple)."""
        return self._norms(self.beat_mean_full[-1] - self.beat_mean_avg[-1])

    @property
    def beat_mean_deviation(self) -> dict[str, np.ndarray]:
        """Per wingbeat: |difference of the wingbeat means| of each group."""
        d = self.beat_mean_full - self.beat_mean_avg
        return {f"{g}_{GROUP_UNITS[g]}": np.linalg.norm(d[:, s], axis=1)
                for g, s in GROUPS.items()}

    def to_dict(self) -> dict:
        return {
            "maneuver": self.maneuver.to_dict(), "n_beats": self.n_beats,
            "steps_per_beat": self.steps_per_beat, "compiled": self.compiled,
            "x0": self.x0.tolist(), "u_offset": self.u_offset.tolist(),
            "final_state_full": self.x_full[-1].tolist(),
            "final_state_averaged": self.x_avg[-1].tolist(),
            "final_deviation": self.final_deviation,
            "final_beat_mean_deviation": self.final_beat_mean_deviation,
            "beat_mean_deviation": {k: v.tolist() for k, v in self.beat_mean_deviation.items()},
            "peak_torque_ratio": self.peak_torque_ratio,
            "peak_torque_ratio_per_beat": self.peak_torque_ratio_per_beat.tolist(),
        }


def _reason(e: OCPError, problem: ManeuverProblem) -> str:
    """The violated constraint group of a failed solve, in words."""
    res = e.result
    if res is None or res.residuals["max_violation"] < 1e-6:  # not a constraint: say what
        return str(e)
    viol = {k: v for k, v in res.residuals["violations"].items()}
    worst = max(viol, key=viol.get)
    words = {"dynamics": "the averaged dynamics (the end state is out of reach inside the "
                         "kinematic parameters' mechanical ranges and the attitude bounds)",
             "continuity": "the averaged dynamics (state continuity)",
             "variable bounds": "the kinematic parameters' mechanical ranges or the attitude "
                                f"bounds (roll, pitch within {math.degrees(problem.max_tilt):g} "
                                "deg of hover)"}
    return (f"the constraint that cannot be met is {words.get(worst, repr(worst))} "
            f"(violated by {viol[worst]:.3g}; IPOPT: {res.stats.get('return_status')})")


def solve_maneuver(insect: vs.Insect, u_hover, x_hover, maneuver: Maneuver | str,
                   n_beats: int | None = None, n_guess: int = 10, **problem_options
                   ) -> tuple[ManeuverResult, ManeuverProblem]:
    """Minimum-time (n_beats None) or fixed-time minimum-effort maneuver from the hover trim."""
    problem = ManeuverProblem(insect, u_hover, x_hover, **problem_options)
    man = Maneuver.standard(maneuver, insect) if isinstance(maneuver, str) else maneuver
    if n_beats is None:
        return problem.minimum_time(man, n_guess=n_guess), problem
    return problem.solve(man, n_beats), problem
