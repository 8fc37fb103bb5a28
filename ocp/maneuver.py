"""Body maneuvers of the wingbeat-averaged model, with the wing kinematics held once per wingbeat.

The plant: the averaged body dynamics x' = F(x, z) (12 body states), whose input is the 8
control parameters z (vifs_sym.controls: per wing stroke amplitude, stroke offset, mid-stroke
angle of attack, rotation timing), the stroke and rotation shapes held at the hover trim's. By
default (model="quadrature") F is AveragedModel(insect, n_phase, ControlMap(u_hover)) of
vifs_sym.averaging, n_phase quadrature phases at a frozen body state; model="fitted" puts in
its place vifs_sym.fitted's polynomial of the mean wrench, fitted over the maneuvers' envelope:
smooth where the quadrature's derivatives jump wherever a flow reversal crosses a node, and it
finds shorter turns, but it has spurious asymmetric optima (a straight climb that rolls;
docs/design-notes.md, "Where the maneuver NLP's time goes"), so it is an option. Either
way the NLP is corrected towards the n_reference-phase quadrature at its own solution, and its
model Functions run as compiled C with their first and second derivatives
(compiled=True). The hover trim comes in as arguments (ocp never imports
analysis): ocp.trim.hover_trim computes it.

The maneuver code, by role:
- this module, the problem: the plant, its limits, the transcription (ocp.collocation
  .Collocation, one Radau interval per wingbeat, made once per number of wingbeats and
  re-solved) and its corrections towards the reference quadrature and the true peak torque;
  `ManeuverProblem.solve` flies a maneuver in a given number of wingbeats;
- ocp.maneuver_search: `minimum_time`, the fewest whole wingbeats;
- ocp.maneuver_verify: `verify`, the optimum re-simulated and re-checked outside the optimiser;
- ocp.maneuver_playback: `playback`, the same kinematics open loop on the full flapping model.

This vehicle turns by coning. Its direct yaw control, the differential stroke offset, needs a
static thorax torque (stiffness x offset) out of the ~12 % of the limit that hover leaves, and
the yaw rate is damped with a time constant of ~2.6 wingbeats (the flapping counter-torque):
a 90 deg turn that way would take hundreds of wingbeats. Rolling and pitching the body in a cone
of half-angle A turns it by 2 pi (1 - cos A) about the vertical per cone (the geometric phase
of the Euler angles), with the strong roll and pitch controls. The initial guess of a turn is
such a cone; the optimiser shapes it.

The NLP states are scaled: time in wingbeats,
positions in wing lengths L, velocities in 0.1 L f, rates in 0.1 f (f the wingbeat frequency),
angles in rad, so every number the optimiser sees is of order one.

One ocp.collocation.Collocation per number of wingbeats n and problem kind, with one Radau
interval per wingbeat, is made once and re-solved: the maneuver's end states are bounds, the
quadrature correction is a parameter of the dynamics at each collocation point and the torque
correction moves the bounds of the torque samples, so a correction round is a warm re-solve of
the same NLP with the same IPOPT solver (`rebuild_each_round=True` makes a new NLP and solver
every round instead, the behaviour before, kept as the benchmark's baseline).

Constraints ("inside the input limits"):
- the control parameters inside their mechanical ranges (vifs_sym.controls.control_bounds), the
  rotation timing within max_rotation_timing of the hover's, and the stroke reach inside the
  mechanical limit (stroke_extents <= stroke_max), once per wingbeat;
- the actuator torque: the thorax input that each wingbeat's kinematics need (the prescribed
  model's inverse dynamics, its actuator_torque outputs) stays inside the torque limit at
  `torque_phases` equally spaced phases of the wingbeat, each phase evaluated at the body state
  of the collocation point nearest to it in time, so the d points of a wingbeat share the
  phases. The samples start bounded by lim cos(pi / n), which would bound the peak of a
  sinusoid; the input has odd harmonics and the body moves within a wingbeat, so the torque
  correction moves the sample bound of each wingbeat that the bound holds, or whose peak over
  256 phases along the trajectory exceeds TORQUE_TARGET of the limit, to where that peak is
  at the target (see ManeuverProblem.solve_nlp);
- roll and pitch within max_tilt of the hover attitude (away from the pitch singularity at 90
  deg), and the body rates within max_turn_per_beat rad per wingbeat, where averaging over a
  frozen body state holds.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

import vifs_sym as vs
from vifs_sym.averaging import AveragedModel
from vifs_sym.body import BODY
from vifs_sym.cache import compile_function
from vifs_sym.controls import (
    CONTROLS,
    WINGS,
    ControlMap,
    control_bounds,
    control_layout,
    stroke_extents,
)
from vifs_sym.fitted import FitBox, FittedAveragedModel
from vifs_sym.integrators import Simulator
from vifs_sym.kinematics import kinematics_layout

from .collocation import Collocation, OCPError

KINDS = ("yaw", "hop", "climb", "saccade")
MODELS = ("fitted", "quadrature")  # the NLP's averaged plant (ManeuverProblem)
# the full model's outputs that are the thorax inputs (per wing: stroke, rotation)
TORQUE_OUTPUTS = "actuator_torque"
TORQUE_LIMIT = "actuator torque limit"  # the NLP's torque-sample constraints
# the torque correction aims each wingbeat's true peak input at this fraction of the limit
TORQUE_TARGET = 0.999
# ... and is settled once the peak of every wingbeat that its samples' bound holds is within
# this fraction of it: the peak nears the target without reaching it exactly (the 33 mm hop
# in 21 wingbeats: 0.99905, 0.99902, 0.99900... of the limit in rounds 5-8, which, asked to
# reach it, ran to max_corrections with the quadrature settled to 3e-6)
TORQUE_SETTLED = 5e-4
# the body-state blocks as the reports name them, with their SI units
GROUPS = {"position": ("position", "m"), "attitude": ("attitude", "rad"),
          "velocity": ("velocity", "m_per_s"), "angular_velocity": ("rate", "rad_per_s")}
MOTION = ["velocity", "angular_velocity"]  # zero at hover
# NLPs kept for re-solving, the most recently used (~65 MB each with their IPOPT solvers for a
# 20-wingbeat maneuver): a search over many horizons comes back only to the last few
KEPT_NLPS = 3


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
        flies); climb: `size` m up (default the same three wing lengths); saccade: `size` m
        forward (default three wing lengths) with a 90 deg turn to the left on the way, the
        fly's signature turn in flight, here from hover to hover (the averaged model has no
        forward-flight trim to start and end in)."""
        if kind not in KINDS:
            raise ValueError(f"kind = {kind!r}; expected one of {KINDS}")
        L = insect.wing.length
        if kind == "yaw":
            return cls(kind, dyaw=math.pi / 2 if size is None else float(size))
        d = 3 * L if size is None else float(size)
        if kind == "saccade":
            return cls(kind, dx=d, dyaw=math.pi / 2)
        return cls(kind, dy=d) if kind == "hop" else cls(kind, dz=d)

    def end_state(self, x_hover: np.ndarray) -> np.ndarray:
        x = np.array(x_hover, float).copy()
        BODY.set(x, MOTION, 0.0)
        BODY.set(x, "position", BODY.get(x, "position") + (self.dx, self.dy, self.dz))
        BODY.set(x, "yaw", BODY.get(x, "yaw") + self.dyaw)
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
    x: np.ndarray  # (n+1, 12) SI, at the wingbeat boundaries (BODY)
    xc: np.ndarray  # (n, d, 12) SI, at the collocation points
    tau: np.ndarray  # (d+1,) collocation abscissae in [0, 1], 0 first
    z: np.ndarray  # (n, 8) control parameters per wingbeat (CONTROLS)
    u: np.ndarray  # (n, 20) kinematics per wingbeat (kinematics_layout)
    cost: float
    torque_ratio: np.ndarray  # (n,) peak |input| / limit per wingbeat, by the optimiser's samples
    peak_torque_bound: float  # the samples' bound, in units of the limit (cos(pi / n_torque))
    torque_limit: float  # N m
    residuals: dict
    solves: list = field(default_factory=list)  # every NLP solved on the way (stats)
    verification: dict = field(default_factory=dict)
    minimum_time: dict | None = None
    # the NLP's last solution (ocp.collocation.CollocationResult: primal and dual values, the
    # corrections): what ManeuverProblem.solve(warm=...) re-solves from; not in to_dict
    nlp: object = field(default=None, repr=False)

    @property
    def duration(self) -> float:
        return self.n_beats / self.frequency

    @property
    def solve_time(self) -> float:
        """Seconds in IPOPT over every NLP (without building them)."""
        return float(sum(s.get("wall_s") or 0.0 for s in self.solves))

    @property
    def iterations(self) -> int:
        return int(sum(s.get("iterations") or 0 for s in self.solves))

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
        return {
            "insect": self.insect, "maneuver": self.maneuver.to_dict(),
            "n_beats": self.n_beats, "duration_s": self.duration, "frequency_Hz": self.frequency,
            "objective": self.objective, "cost": self.cost,
            "t_s": self.t.tolist(), "states": BODY.names, "x": self.x.tolist(),
            "controls": CONTROLS, "z_rad": self.z.tolist(),
            "kinematics": kinematics_layout().names, "u": self.u.tolist(),
            "torque_limit_Nm": self.torque_limit,
            "peak_torque_ratio_per_beat": self.torque_ratio.tolist(),
            "peak_torque_sample_bound": self.peak_torque_bound,
            "residuals": self.residuals, "solves": self.solves,
            "solve_time_s": self.solve_time, "iterations": self.iterations,
            "verification": self.verification, "minimum_time": self.minimum_time,
        }


def nlp_stats(r, n: int, problem: str) -> dict:
    """What a maneuver result records of one NLP solve (with its correction rounds)."""
    keys = ("return_status", "iterations", "wall_s", "build_s", "solver_builds", "n_variables",
            "n_constraints", "corrections", "quadrature_residual", "correction_history")
    return {"n_intervals": n, "problem": problem, **{k: r.stats.get(k) for k in keys},
            **({"peak_torque_ratio": float(r.x[0, BODY.size])} if problem == "peak torque"
               else {}),
            **({"horizon_beats": r.T} if problem == "time" else {})}


def _add_solve(total: dict, stats: dict):
    """Add one Collocation solve's effort to the totals of a solve_nlp call."""
    total["iterations"] += stats.get("iterations", 0)
    total["wall_s"] += stats.get("wall_s", 0.0)
    total["build_s"] += stats.get("build_s", 0.0)
    total["solver_builds"] += int(stats.get("solver_built", False))


class ManeuverProblem:
    """The averaged vehicle and its limits, for maneuvers from its hover trim; its NLPs, one per
    number of wingbeats and problem kind, each made once and re-solved."""

    def __init__(self, insect: vs.Insect, u_hover, x_hover, n_phase: int = 16,
                 torque_phases: int = 32, degree: int = 3, max_tilt: float = math.radians(60),
                 max_turn_per_beat: float = 0.2, max_rotation_timing: float = math.radians(20),
                 n_reference: int = 512, max_corrections: int = 8, correction_tol: float = 1e-3,
                 max_iter: int = 500, first_try_iter: int = 150,
                 rebuild_each_round: bool = False, log=None, progress=None,
                 model: str = "quadrature", fit_degree: int = 4, compiled: bool = True):
        """u_hover (20 kinematic parameters), x_hover (12 body states): the hover trim
        (ocp.trim.hover_trim). log: called with one line of text after every NLP (progress of
        long searches). progress: called as progress(iterations, None, note) after every IPOPT
        iteration, with the iterations of all NLPs so far (the total is not known ahead) and
        which NLP and correction round runs (a progress bar's callback). rebuild_each_round:
        a new NLP and IPOPT solver for every correction round (the former behaviour, for
        benchmarks). model: "quadrature" (the default: the n_phase-phase quadrature, the torque
        sampled at the collocation points' states) or "fitted" (the NLP's plant is
        vifs_sym.fitted.FittedAveragedModel, a
        polynomial of total degree `fit_degree` fitted to the wingbeat means over the maneuvers'
        envelope, whose velocities and controls the NLP then stays inside; the torque limit is
        sampled at the body at rest, the torque correction accounting for the body's motion).
        compiled: the NLP's model Functions as compiled C with their derivatives (_compile;
        the first construction for a vehicle compiles them, 60-80 s, kept in the cache)."""
        self.insect = insect
        self.u_hover = np.asarray(u_hover, float).ravel()
        self.x_hover = np.asarray(x_hover, float).ravel()
        if self.u_hover.size != kinematics_layout().size or self.x_hover.size != BODY.size:
            raise ValueError(f"u_hover has {self.u_hover.size} entries and x_hover "
                             f"{self.x_hover.size}; expected {kinematics_layout().size} (the "
                             f"kinematics_layout) and {BODY.size} (the body state)")
        self.n_phase, self.torque_phases, self.degree = n_phase, torque_phases, degree
        self.max_tilt, self.max_iter, self.first_try_iter = max_tilt, max_iter, first_try_iter
        self.n_reference, self.max_corrections = n_reference, max_corrections
        self.correction_tol, self.rebuild_each_round, self.log = (
            correction_tol, rebuild_each_round, log)
        self.progress, self.iterations_run = progress, 0
        self.frequency = f = insect.kinematics.frequency
        self.max_rate = max_turn_per_beat * f
        self.limit = insect.actuator.torque_limit
        self.stroke_max = insect.limits.stroke_max
        # samples 1/n apart miss the peak of a sinusoid by at most a phase of pi/n
        self.bound = math.cos(math.pi / torque_phases)

        self.controls = ControlMap(self.u_hover)
        self._plants: dict[int, AveragedModel] = {}
        if model not in MODELS:
            raise ValueError(f"model = {model!r}; expected one of {MODELS}")
        self.z_hover = self.controls.z_base
        self.z_lo, self.z_hi = (v.copy() for v in control_bounds(insect))
        self.max_speed = math.inf
        self.model = vs.FlightModel(insect, drive="prescribed")  # the full flapping model
        self._dense = None
        self.hover_torque_ratio = self.peak_torque_ratio(self.x_hover, self.u_hover)
        if self.hover_torque_ratio > self.bound:
            # no maneuver can start from this hover (check_hover says so at every solve):
            # nothing to fit or compile for it
            model, compiled = "quadrature", False
        self.model_kind = model
        if model == "fitted":
            box = FitBox.for_maneuvers(insect, self.max_rate)
            self.plant = FittedAveragedModel(insect, self.controls, box, degree=fit_degree)
            self.max_speed = box.speed
            self.z_lo = np.maximum(self.z_lo, self.z_hover - np.asarray(box.below))
            self.z_hi = np.minimum(self.z_hi, self.z_hover + np.asarray(box.above))
        else:
            self.plant = self.averaged(n_phase)
        lay = control_layout()
        for w in WINGS:
            i = lay.index(f"rotation_phase_{w}")
            self.z_lo[i] = max(self.z_lo[i], self.z_hover[i] - max_rotation_timing)
            self.z_hi[i] = min(self.z_hi[i], self.z_hover[i] + max_rotation_timing)
        L = insect.wing.length
        self.scale = np.ones(BODY.size)
        BODY.set(self.scale, "position", L)
        BODY.set(self.scale, "velocity", 0.1 * L * f)
        BODY.set(self.scale, "angular_velocity", 0.1 * f)
        self.tau = np.append(0.0, ca.collocation_points(degree, "radau"))

        xs, z, t = ca.SX.sym("x", BODY.size), ca.SX.sym("z", len(CONTROLS)), ca.SX.sym("t")
        self.f = self._scaled_dynamics(self.plant, "maneuver_dynamics")
        # The actuator input at phase i / n of a wingbeat is checked at the body state of the
        # collocation point nearest in time (the state the wing meets at that phase): point j
        # takes the phases between the midpoints to its neighbours, so the d points of an
        # interval share the n phases and each costs ~n / d model evaluations.
        sampler = AveragedModel(insect, torque_phases, self.controls).samples
        if model == "fitted":
            # at the body at rest the inputs depend on the wingbeat's controls only: checked
            # once per interval (at its first point), with derivatives in z alone; the body's
            # motion changes them by a few percent, which the torque correction takes up
            Y = sampler(ca.DM(self.x_hover), z, self.plant.p0)[0]
            Y = Y[self.model.output.indices(TORQUE_OUTPUTS), :]
            self.torque = [ca.Function("maneuver_torque_rest", [xs, z, t],
                                       [ca.vec(Y) / self.limit])]
        else:
            Y = sampler(xs * ca.DM(self.scale), z, self.plant.p0)[0]
            Y = Y[self.model.output.indices(TORQUE_OUTPUTS), :]
            tc = self.tau[1:]
            edges = [0.0] + [(tc[j] + tc[j + 1]) / 2 for j in range(degree - 1)] + [1.0]
            first = [math.ceil(e * torque_phases - 1e-9) for e in edges]
            self.torque = [  # per collocation point j = 1..d: (x, z, t) -> inputs / limit
                ca.Function(f"maneuver_torque_{j + 1}", [xs, z, t],
                            [ca.vec(Y[:, first[j]:first[j + 1]]) / self.limit])
                for j in range(degree)]
        # the stroke reach depends on the controls only: once per interval
        self.stroke = ca.Function("maneuver_stroke", [xs, z, t], [stroke_extents(z)])
        self.compiled = compiled
        if compiled:
            self._compile()
        self._f_ref = None
        self._transcriptions: OrderedDict[tuple[int, str], Collocation] = OrderedDict()
        self._simulators: dict[tuple, Simulator] = {}

    def _compile(self):
        """The NLP's model Functions (dynamics, torque samples) as C with their first and
        second derivatives (vifs_sym.cache.compile_function(derivatives=True), -O1: as fast
        here as -O3 in a fraction of the compile time). At a maneuver's collocation points
        their Jacobians are ~12x and their Lagrangian Hessians 5-7x faster than CasADi's
        virtual machine, the same numbers to round-off. One after the other: CasADi's
        symbolic differentiation is not thread-safe (two threads making Jacobians at once
        crashed the process)."""
        fns = [compile_function(fn, ("-O1",), derivatives=True) for fn in [self.f, *self.torque]]
        self.f, self.torque = fns[0], fns[1:]

    # --- the plant ------------------------------------------------------------------------

    def averaged(self, n_phase: int) -> AveragedModel:
        """The averaged plant with an n_phase quadrature (the NLP's, the reference's)."""
        if n_phase not in self._plants:
            self._plants[n_phase] = AveragedModel(self.insect, n_phase, self.controls)
        return self._plants[n_phase]

    def simulator(self, model, steps_per_beat: int, compiled: bool, outputs: bool = True
                  ) -> Simulator:
        """A Simulator of one of this problem's models (the full model, an averaged plant),
        made once. An interpreted one skips the common-subexpression elimination: its runs
        (a maneuver's few dozen wingbeats) are shorter than the elimination of a 512-phase
        model (4.7 s)."""
        key = (model.drive, steps_per_beat, compiled, outputs)
        if key not in self._simulators:
            self._simulators[key] = Simulator(model, steps_per_beat, compiled=compiled,
                                              outputs=outputs, cse=compiled)
        return self._simulators[key]

    def _scaled_dynamics(self, plant: AveragedModel, name: str) -> ca.Function:
        """(x scaled, z, t) -> dx/d(wingbeats), scaled."""
        xs, z, t = ca.SX.sym("x", BODY.size), ca.SX.sym("z", len(CONTROLS)), ca.SX.sym("t")
        D = ca.DM(self.scale)
        xdot = plant.dynamics(xs * D, z, plant.p0, t)
        return ca.Function(name, [xs, z, t], [xdot / D / self.frequency])

    def reference_dynamics(self) -> ca.Function:
        """The scaled dynamics of the reference plant (n_reference phases)."""
        if self._f_ref is None:
            self._f_ref = self._scaled_dynamics(self.averaged(self.n_reference),
                                                "maneuver_dynamics_ref")
        return self._f_ref

    def kinematics(self, z) -> np.ndarray:
        """The 20 kinematic parameters of control parameters z (8), or (n, 8) -> (n, 20)."""
        return np.atleast_2d(self.controls.kinematics(z))

    def peak_torque_ratio(self, x, u, n_phase: int = 256) -> float:
        """max |actuator input| / limit over n_phase phases of one wingbeat of kinematics u at the
        frozen body state x (the prescribed model's inverse dynamics)."""
        if self._dense is None or self._dense[0] != n_phase:
            X, U = ca.MX.sym("x", BODY.size), ca.MX.sym("u", self.model.nu)
            t = ca.DM(np.arange(n_phase) / (n_phase * self.frequency)).T
            res = self.model.function.map(n_phase).call(
                {"x": ca.repmat(X, 1, n_phase), "u": ca.repmat(U, 1, n_phase),
                 "p": ca.repmat(ca.DM(self.model.p0), 1, n_phase), "t": t})
            sel = self.model.output.indices(TORQUE_OUTPUTS)
            self._dense = (n_phase, ca.Function("dense_torque", [X, U],
                                                [ca.mmax(ca.fabs(res["y"][sel, :]))]))
        return float(self._dense[1](x, u)) / self.limit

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
        sel = self.model.output.indices(TORQUE_OUTPUTS)
        return np.abs(y[sel, :]).reshape(len(sel), n, n_phase).max(axis=(0, 2)) / self.limit

    # --- starting points --------------------------------------------------------------------

    def initial_guess(self, man: Maneuver, n: int):
        """A smooth step from the start to the end (3 s^2 - 2 s^3) with consistent rates; a
        turn adds a cone of roll and pitch (yaw per cone ~ pi A^2), the way this vehicle turns:
        its direct yaw control, the differential stroke offset, needs a static thorax torque
        that the hover leaves little room for. (states (n+1, 12) SI, controls (n, 8))"""
        x0, xT = self.x_hover, man.end_state(self.x_hover)
        s = np.linspace(0, 1, n + 1)
        sig, dsig = 3 * s**2 - 2 * s**3, 6 * s * (1 - s)
        T = n / self.frequency
        x = x0 + np.outer(sig, xT - x0)
        BODY.set(x, MOTION, 0.0)
        v_in = np.outer(dsig, BODY.get(xT, "position") - BODY.get(x0, "position")) / T
        yaw = BODY.get(x, "yaw")
        c, sn = np.cos(yaw), np.sin(yaw)  # inertial -> body velocity at level attitude
        BODY.set(x, "velocity", np.c_[c * v_in[:, 0] + sn * v_in[:, 1],
                                      -sn * v_in[:, 0] + c * v_in[:, 1], v_in[:, 2]])
        rates = np.zeros((n + 1, 3))  # Euler-angle rates (roll, pitch, yaw)
        rates[:, 2] = dsig * (BODY.get(xT, "yaw") - BODY.get(x0, "yaw")) / T
        if abs(man.dyaw) > 1e-9:
            A = min(0.5, 0.5 * self.max_tilt, math.sqrt(abs(man.dyaw) / math.pi))
            m = max(1, math.ceil(abs(man.dyaw) / (math.pi * A**2) - 1e-9))
            w = 2 * math.pi * m * math.copysign(1.0, man.dyaw)
            env, denv = np.sin(math.pi * s) ** 2, math.pi * np.sin(2 * math.pi * s)
            BODY.set(x, "roll", BODY.get(x, "roll") + A * env * np.cos(w * s))
            BODY.set(x, "pitch", BODY.get(x, "pitch") + A * env * np.sin(w * s))
            rates[:, 0] = A * (denv * np.cos(w * s) - env * w * np.sin(w * s)) / T
            rates[:, 1] = A * (denv * np.sin(w * s) + env * w * np.cos(w * s)) / T
        for k in range(n + 1):  # body rates from the Euler-angle rates: w = W^-1 (angle rates)
            r, p = BODY.get(x[k], "roll"), BODY.get(x[k], "pitch")
            W = np.array([[1, np.sin(r) * np.tan(p), np.cos(r) * np.tan(p)],
                          [0, np.cos(r), -np.sin(r)],
                          [0, np.sin(r) / np.cos(p), np.cos(r) / np.cos(p)]])
            BODY.set(x[k], "angular_velocity", np.linalg.solve(W, rates[k]))
        return x, np.tile(self.z_hover, (n, 1))

    # --- the transcription ------------------------------------------------------------------

    def transcription(self, n: int, problem: str) -> Collocation:
        """The NLP of a maneuver of n wingbeats, made once per (n, problem) and kept (a new
        one every call with rebuild_each_round); the KEPT_NLPS used last are kept, each with
        its solvers; solve_nlp fills in its data.

        problem: "effort" (integral of |z - z_hover|^2 over n wingbeats), "time" (the horizon
        free, in wingbeats, over n intervals, minimised) or "peak torque" (the torque bound s,
        in units of the limit, a constant 13th state, minimised). Its parameters: a bias of
        the 12 scaled state derivatives at each collocation point (the quadrature
        correction)."""
        key = (n, problem)
        if self.rebuild_each_round:
            return self._transcribe(n, problem)
        kept = self._transcriptions
        if key in kept:
            kept.move_to_end(key)
        else:
            kept[key] = self._transcribe(n, problem)
            while len(kept) > KEPT_NLPS:
                kept.popitem(last=False)
        return kept[key]

    def _transcribe(self, n: int, problem: str) -> Collocation:
        d = self.degree
        elastic = problem == "peak torque"
        nx = BODY.size + 1 if elastic else BODY.size
        # compiled Functions cannot take SX arguments: the wrappers around them are MX
        sym = ca.MX.sym if self.compiled else ca.SX.sym
        xs, z, t = sym("x", nx), sym("z", len(CONTROLS)), sym("t")
        bias = sym("bias", BODY.size)
        xdot = self.f(xs[:BODY.size], z, t) + bias
        f = ca.Function("maneuver_dynamics_oc", [xs, z, t, bias],
                        [ca.vertcat(xdot, 0) if elastic else xdot])
        if problem == "time":  # the horizon bounds are data: solve_nlp sets them
            oc = Collocation(f, n, degree=d, scheme="radau", horizon_bounds=(1.0, float(n)),
                             n_point_params=BODY.size)
        else:
            oc = Collocation(f, n, degree=d, scheme="radau", horizon=float(n),
                             n_point_params=BODY.size)
        for j, tq in enumerate(self.torque, start=1):
            if elastic:
                g = ca.Function("torque_elastic", [xs, z, t], [tq(xs[:BODY.size], z, t) / xs[-1]])
                oc.add_path("actuator torque limit (elastic)", g, -1.0, 1.0, points=[j])
            else:
                oc.add_path(TORQUE_LIMIT, tq, -self.bound, self.bound, points=[j])
        # the 13-state elastic problem needs the 12-state stroke function wrapped
        stroke = (ca.Function("stroke", [xs, z, t], [self.stroke(xs[:BODY.size], z, t)])
                  if elastic else self.stroke)
        oc.add_path("stroke mechanical limit", stroke, -np.inf, self.stroke_max, points=[d])
        X, Z, T = ca.SX.sym("x", nx), ca.SX.sym("z", len(CONTROLS)), ca.SX.sym("t")
        effort = ca.sumsqr(Z - ca.DM(self.z_hover))
        # time and peak torque are the objectives there; a small effort term makes the
        # optimum unique where they leave the controls free
        weight = 1.0 if problem == "effort" else 1e-3
        oc.set_lagrange(ca.Function("effort", [X, Z, T], [weight * effort]))
        A, B, TT = ca.SX.sym("a", nx), ca.SX.sym("b", nx), ca.SX.sym("T")
        if elastic:
            oc.set_mayer(ca.Function("peak", [A, B, TT], [A[-1]]))
        elif problem == "time":
            oc.set_mayer(ca.Function("duration", [A, B, TT], [TT]))
        return oc

    def _set_data(self, oc: Collocation, man: Maneuver, n: int, problem: str, bias,
                  sample_bound, horizon_bounds):
        """The maneuver's data in its NLP: end states, horizon bounds, quadrature bias (n d,
        12) and the torque samples' bound per wingbeat (n,)."""
        oc.set_bounds(x=self.state_bounds(problem == "peak torque"), u=(self.z_lo, self.z_hi))
        x0 = self.x_hover / self.scale
        xT = man.end_state(self.x_hover) / self.scale
        if problem == "peak torque":  # the bound s: free in [0.1, 10], constant in time
            oc.set_bounds(x0=(np.r_[x0, 0.1], np.r_[x0, 10.0]),
                          xT=(np.r_[xT, 0.1], np.r_[xT, 10.0]))
        else:
            oc.set_bounds(x0=(x0, x0), xT=(xT, xT))
            oc.set_path_bounds(TORQUE_LIMIT, -sample_bound[:, None], sample_bound[:, None])
        if problem == "time":
            oc.set_horizon_bounds(*horizon_bounds)
        oc.set_parameters(point=bias)

    def state_bounds(self, elastic: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """The scaled states' bounds: roll and pitch within max_tilt of hover, the rates within
        max_rate, the velocities within max_speed (the fitted model's box; unbounded
        otherwise); elastic: and the torque bound s of the peak-torque problem in [0.1, 10].
        Data of the NLP (solver arguments), so a change of these limits re-solves the same
        NLP warm."""
        D = np.r_[self.scale, 1.0] if elastic else self.scale
        nx = D.size
        lo, hi = np.full(nx, -np.inf), np.full(nx, np.inf)
        tilt = BODY.indices(["roll", "pitch"])
        lo[tilt], hi[tilt] = self.x_hover[tilt] - self.max_tilt, self.x_hover[tilt] + self.max_tilt
        rate = BODY.indices("angular_velocity")
        lo[rate], hi[rate] = -self.max_rate / D[rate], self.max_rate / D[rate]
        speed = BODY.indices("velocity")
        lo[speed], hi[speed] = -self.max_speed / D[speed], self.max_speed / D[speed]
        if elastic:
            lo[-1], hi[-1] = 0.1, 10.0
        return lo, hi

    def quadrature_bias(self, r, n: int) -> np.ndarray:
        """(n d, 12): the reference averaged dynamics (n_reference phases) less the NLP's
        (n_phase phases) at the collocation points of a solution, scaled."""
        M = n * self.degree
        xs = r.xc[:, :, :BODY.size].reshape(M, BODY.size)
        z = np.repeat(r.u, self.degree, axis=0)
        t = r.tc.reshape(1, M)
        lo = self.f.map(M)(xs.T, z.T, t).full().T
        ref = self.reference_dynamics().map(M)(xs.T, z.T, t).full().T
        return ref - lo

    def solve_nlp(self, man: Maneuver, n: int, problem: str, start=None, max_iter=None,
                  correct: bool = True, horizon_bounds=None, T_guess=None, warm=None):
        """Solve the NLP of (n, problem) for this maneuver; with correct=True (effort only),
        then correct it and re-solve warm until the corrections stop changing:
        - quadrature: the dynamics' parameter at each collocation point becomes the
          difference between the reference quadrature (n_reference phases) and the NLP's
          there at the last solution. At the end the collocation equations hold for the
          reference averaged model (zero-order correction: feasible for it, optimal up to the
          derivative mismatch). Over the maneuvers' envelope the NLP's model is ~7e-3 of the
          weight RMS off the converged means (fitted) or ~1.4e-2 (16 phases: the quadrature
          of a moving body converges only like 1/n), the 512-phase reference 1.5e-4 (1.6e-3
          at most). A correction that grows from one round
          to the next is taken in part (halved each time it grows, down to 1/8, and doubled
          back towards the whole when it shrinks): the reference's own small jumps move with
          the state.
        - torque: each wingbeat whose samples' bound is active, or whose peak input over
          256 phases along the trajectory (trajectory_torque_ratio) exceeds TORQUE_TARGET of
          the limit, gets the bound at which that peak would be at the target if the samples
          missed it by as much as now (target x sampled peak / true peak): lowered where
          the peak is over, raised where a bound holds it below (the first bound, the
          sinusoid's, is conservative). The samples miss the peak by the harmonics of the
          input waveform and by the body motion within the wingbeat; both are small and
          smooth, so a few rounds settle it: the peaks of the held wingbeats within
          TORQUE_SETTLED of the target.
        Each round changes only the NLP's parameters and bounds: a warm re-solve of the same
        NLP by the same solver. After max_corrections rounds a peak input still over the
        limit is a failure (OCPError); a quadrature change still above correction_tol is
        accepted, and the verification's re-simulation on the reference model says what it
        leaves. warm: the last CollocationResult of an earlier solve of this (n, problem)
        NLP (ManeuverResult.nlp) to start from instead of `start`: its primal and dual values,
        its quadrature correction (its parameters) and its torque samples' bound, so a
        re-solve after a change of the maneuver's size or of a limit takes a warm solve and
        the correction rounds the change needs. Returns (the Collocation, its last
        CollocationResult)."""
        opts = {"mu_strategy": "adaptive", "max_iter": max_iter or self.max_iter}
        if problem == "time":
            # the time-optimal controls ride many constraints at once (torque, rates, tilt),
            # where the last digits of optimality cost hundreds of iterations; an iterate that
            # is feasible to 1e-8 and optimal to 1e-5 for 5 iterations is the answer
            opts.update(acceptable_tol=1e-5, acceptable_iter=5,
                        acceptable_constr_viol_tol=1e-8)
        bias = np.zeros((n * self.degree, BODY.size))
        sample_bound = np.full(n, self.bound)
        if warm is None:
            x, z = start if start is not None else self.initial_guess(man, n)
            xs = x / self.scale
            if problem == "peak torque":
                xs = np.c_[xs, np.full(n + 1, 1.0)]
        else:
            if np.size(warm.p) != bias.size:
                raise ValueError(f"warm: a solution of an NLP with {np.size(warm.p)} point "
                                 f"parameters; the {n}-wingbeat one has {bias.size}")
            bias = np.reshape(warm.p, bias.shape).copy()
            sample_bound = np.array(warm.stats.get("torque_sample_bound", sample_bound), float)
        r, total = warm, {"iterations": 0, "wall_s": 0.0, "build_s": 0.0, "solver_builds": 0}
        change, rounds, history, relax = math.inf, 0, [], 1.0
        correct = correct and problem == "effort"
        while True:
            oc = self.transcription(n, problem)
            self._set_data(oc, man, n, problem, bias, sample_bound, horizon_bounds)
            hook = self._iteration_hook(f"{problem}, {n} wingbeats"
                                        + (f", correction {rounds}" if rounds else ""))
            try:
                if r is None:
                    r = oc.solve(oc.initial_guess(x=xs, u=z, T=T_guess), ipopt_options=opts,
                                 on_iteration=hook)
                else:
                    r = oc.solve(warm=r, ipopt_options=opts, on_iteration=hook)
            except OCPError as e:
                st = e.result.stats if e.result is not None else {}
                _add_solve(total, st)
                e.stats = {"n_beats": n, "problem": problem, **st, **total,
                           "corrections": rounds}
                if self.log:
                    self.log(f"{man.describe()}, {n} intervals, {problem}: no solution "
                             f"({e.stats.get('return_status')}, "
                             f"{e.stats.get('wall_s', 0):.1f} s)")
                raise
            _add_solve(total, r.stats)
            if not correct:
                break
            new = self.quadrature_bias(r, n)
            change = float(np.max(np.abs(new - bias)))
            res = self.result(man, n, r, problem, [])
            dense, sampled = self.trajectory_torque_ratio(res), res.torque_ratio
            # the wingbeats whose samples' bound acts, and those over the target
            held = (sampled >= sample_bound * (1 - 1e-3)) | (dense > TORQUE_TARGET)
            off_target = np.abs(dense[held] / TORQUE_TARGET - 1)
            history.append({"quadrature_change": change,
                            "peak_torque_ratio": float(dense.max()),
                            "held_wingbeats": int(held.sum()),
                            "held_off_target": float(off_target.max(initial=0.0))})
            inside = dense.max() <= 1.0  # the correction aims at TORQUE_TARGET, for margin
            at_target = off_target <= TORQUE_SETTLED
            settled = change < self.correction_tol and bool(np.all(at_target))
            if inside and (settled or rounds >= self.max_corrections):
                break  # an unsettled quadrature shows in the verification's re-simulation
            if rounds >= self.max_corrections:
                err = OCPError(
                    f"the torque correction did not bring the peak input inside the limit in "
                    f"{rounds} rounds (peak input {dense.max():.4f} of the limit; last "
                    f"quadrature change {change:.3g})", r)
                err.stats = {"n_beats": n, "problem": problem, **r.stats, **total,
                             "corrections": rounds, "correction_history": history}
                if self.log:
                    self.log(f"{man.describe()}, {n} intervals, {problem}: {err} "
                             f"({total['wall_s']:.1f} s)")
                raise err
            # a correction that grows is overshooting (the reference's own small jumps move
            # with the state): take half of it, then a quarter, and so on; one that shrinks
            # is taken whole again step by step (held at a half, a fixed-point iteration that
            # has settled still only halves its distance each round)
            if len(history) > 1:
                grew = change > history[-2]["quadrature_change"]
                relax = max(0.125, relax / 2) if grew else min(1.0, 2 * relax)
            bias, rounds = bias + relax * (new - bias), rounds + 1
            # each held wingbeat's bound where its true peak would be at the target if the
            # samples fall short of the peak as much as now: lowered where the peak is over,
            # raised where the first bound (the sinusoid's), one from an earlier round or a
            # warm start holds it below (the samples never exceed the peak: the bound stays
            # at most the target)
            sample_bound = np.where(held, TORQUE_TARGET * sampled / np.maximum(dense, 1e-9),
                                    sample_bound)
        r.stats.update(total, corrections=rounds,
                       quadrature_residual=change if correct else None,
                       correction_history=history,
                       torque_sample_bound=sample_bound.tolist())
        if self.log:
            extra = (f", peak input {r.x[0, BODY.size]:.4f} of the limit"
                     if problem == "peak torque"
                     else f", {r.T:.3f} wingbeats" if problem == "time" else "")
            self.log(f"{man.describe()}, {n} intervals, {problem}: {total['iterations']} "
                     f"iterations ({rounds} corrections), {total['wall_s']:.1f} s{extra}")
        return oc, r

    def _iteration_hook(self, note: str):
        """The per-iteration callback of one NLP solve for self.progress (None without it)."""
        if self.progress is None:
            return None

        def hook():
            self.iterations_run += 1
            self.progress(self.iterations_run, None, note)
        return hook

    def result(self, man: Maneuver, n: int, r, problem: str, solves: list) -> ManeuverResult:
        """The ManeuverResult (SI) of a CollocationResult of this problem's NLP."""
        D = self.scale
        x = r.x[:, :BODY.size] * D
        xc = r.xc[:, :, :BODY.size] * D
        z = r.u
        xs = r.xc[:, :, :BODY.size]
        per_point = np.zeros((n, self.degree))
        for j, tq in enumerate(self.torque):
            vals = tq.map(n)(xs[:, j].T, z.T, np.zeros((1, n))).full()
            per_point[:, j] = np.max(np.abs(vals), axis=0)
        res = ManeuverResult(
            insect=self.insect.name, maneuver=man, n_beats=n, frequency=self.frequency,
            objective=problem, t=np.arange(n + 1) / self.frequency, x=x, xc=xc, tau=self.tau,
            z=z, u=self.kinematics(z), cost=r.cost, torque_ratio=per_point.max(axis=1),
            peak_torque_bound=self.bound, torque_limit=self.limit, residuals=r.residuals,
            solves=solves, nlp=r)
        if problem == "peak torque":
            res.minimum_time = {"peak_torque_ratio_needed": float(r.x[0, BODY.size])}
        return res

    # --- maneuvers in a given number of wingbeats ---------------------------------------------

    def peak_torque_needed(self, man: Maneuver, n: int, start=None) -> ManeuverResult:
        """The maneuver in n wingbeats that needs the least peak actuator input (the elastic
        problem); its minimum_time['peak_torque_ratio_needed'] is that peak / limit."""
        try:
            _, r = self.solve_nlp(man, n, "peak torque", start, correct=False)
        except OCPError as e:
            raise ManeuverError(
                f"{self.insect.name}: a {man.describe()} in {n} wingbeat(s) is out of reach even "
                f"with unlimited actuator torque: {self.explain(e)}", e.result) from e
        return self.result(man, n, r, "peak torque", [nlp_stats(r, n, "peak torque")])

    def solve(self, man: Maneuver, n_beats: int, start=None,
              warm: ManeuverResult | None = None) -> ManeuverResult:
        """The minimum-effort maneuver in n_beats wingbeats, inside every limit (not yet
        verified: ocp.maneuver_verify.verify).

        warm: an earlier minimum-effort result of this problem in the same number of
        wingbeats, to re-solve from after a change of the maneuver (its size) or of a limit
        (max_tilt, the control ranges): the NLP starts from that optimum's primal and dual
        values and its corrections (solve_nlp's warm), the interactive loop of designing a
        maneuver. start: states (n+1, 12) SI and controls (n, 8) to start from otherwise.

        The effort problem is tried first with a budget of first_try_iter IPOPT iterations.
        If it finds nothing, the elastic problem (peak input minimised) says whether the torque
        limit is what cannot be met, and the ManeuverError names it with the input the maneuver
        would need; if the elastic optimum is inside the limit, the effort problem is solved
        again from it, and a failure then is named as such."""
        if n_beats < 1:
            raise ValueError(f"n_beats = {n_beats}; expected >= 1")
        self.check_hover()
        self.check_turn(man, n_beats)
        if warm is not None and (warm.n_beats != n_beats or warm.objective != "effort"
                                 or warm.nlp is None):
            raise ValueError(f"warm: a result of the {warm.objective} problem in "
                             f"{warm.n_beats} wingbeats; expected a minimum-effort result of "
                             f"this problem in {n_beats}")
        try:
            _, r = self.solve_nlp(man, n_beats, "effort", start, max_iter=self.first_try_iter,
                                  warm=None if warm is None else warm.nlp)
        except OCPError as e:
            solves = [getattr(e, "stats", {})]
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
                _, r = self.solve_nlp(man, n_beats, "effort", (el.x, el.z))
            except OCPError as e2:
                raise ManeuverError(
                    f"{self.insect.name}: no {man.describe()} in {n_beats} wingbeat(s) found: "
                    f"with the NLP's {self.n_phase}-phase quadrature it needs "
                    f"{s * self.limit * 1e6:.3g} uN m peak input, inside the limit, but with "
                    f"the {self.n_reference}-phase correction {self.explain(e2)}; more "
                    "wingbeats would do", e2.result) from e2
            return self.result(man, n_beats, r, "effort",
                               solves + [nlp_stats(r, n_beats, "effort")])
        return self.result(man, n_beats, r, "effort", [nlp_stats(r, n_beats, "effort")])

    # --- what cannot be flown ------------------------------------------------------------------

    def turn_per_beat(self) -> float:
        """The most yaw one wingbeat can give: |yaw rate| <= (|wy| + |wz|) / cos(pitch), each
        rate within max_rate."""
        tilt = min(self.max_tilt + abs(BODY.get(self.x_hover, "pitch")), 1.5)
        return 2 * self.max_rate / math.cos(tilt) / self.frequency

    def check_turn(self, man: Maneuver, n_beats: int):
        """A turn needs some body rotation per wingbeat; the rates are bounded (averaging)."""
        reach = self.turn_per_beat() * n_beats
        if abs(man.dyaw) > reach:
            raise ManeuverError(
                f"{self.insect.name}: a {man.describe()} in {n_beats} wingbeat(s) cannot be "
                f"flown: the constraint that cannot be met is the bound on the body rates "
                f"({self.max_rate:.3g} rad/s = {self.max_rate / self.frequency:.3g} rad per "
                f"wingbeat, where the frozen-state averaging holds), which turns the body by at "
                f"most {math.degrees(reach):.3g} deg in {n_beats} wingbeat(s)")

    def check_hover(self):
        if self.hover_torque_ratio > self.bound:
            raise ManeuverError(
                f"{self.insect.name}: the hover kinematics alone need "
                f"{self.hover_torque_ratio * self.limit * 1e6:.3g} uN m peak actuator input, "
                f"more than the usable {self.bound * self.limit * 1e6:.3g} uN m (limit "
                f"{self.limit * 1e6:.3g} uN m): the constraint that cannot be met is the "
                "actuator torque limit, at the hover that every maneuver starts and ends in")

    def _envelope_words(self) -> str:
        if self.model_kind != "fitted":
            return ""
        box = self.plant.box
        lo, hi = np.degrees(box.below[:4]), np.degrees(box.above[:4])
        return (f", or the fitted model's envelope (speed within {box.speed:.3g} m/s per "
                "component; amplitude, offset, angle of attack, rotation timing within "
                + ", ".join(f"-{a:.0f}..+{b:.0f}" for a, b in zip(lo, hi, strict=True))
                + " deg of hover)")

    def explain(self, e: OCPError) -> str:
        """The violated constraint group of a failed solve, in words."""
        res = e.result
        if res is None or res.residuals["max_violation"] < 1e-6:  # not a constraint: say what
            return str(e)
        viol = dict(res.residuals["violations"])
        worst = max(viol, key=viol.get)
        words = {"dynamics": "the averaged dynamics (the end state is out of reach inside the "
                             "kinematic parameters' mechanical ranges and the attitude bounds)",
                 "continuity": "the averaged dynamics (state continuity)",
                 "variable bounds": "the kinematic parameters' mechanical ranges or the attitude "
                                    f"bounds (roll, pitch within {math.degrees(self.max_tilt):g} "
                                    "deg of hover)" + self._envelope_words()}
        return (f"the constraint that cannot be met is {words.get(worst, repr(worst))} "
                f"(violated by {viol[worst]:.3g}; IPOPT: {res.stats.get('return_status')})")
