"""Closed-loop flight: the reference's Control Systems Module (Fig. 3) in the loop.

The plant is the full time-periodic flapping model with its actuators and sensors
(vifs_sym.generator.CommandedModel), integrated by the compiled Simulator one wingbeat at a time.
Between wingbeats, from Python:

1. the sensors are read: the wingbeat mean of each reading over the wingbeat just flown, with
   noise drawn here (seeded), so the noise passes through the estimator and the controller; the
   motion-capture sample, where there is one, is the simulated position `latency` before the
   boundary, interpolated between the integrator's steps, plus noise;
2. the Kalman filter (ocp.kalman) corrects and predicts the state deviation from the hover orbit
   (feedback "truth" skips 1-2 and uses the simulated state itself); by default its prediction
   is the nominal vehicle's own wingbeat from the prior (`predict`: the readings and the next
   state), its gain the Riccati recursion from a prior of the start;
3. the controller (built by name from analysis.controllers: the LQR, the linear or the
   nonlinear MPC; or an object of your own, ocp.control_interface) gives the next wingbeat's
   control axes (with integral action on the position where motion capture feeds it back),
   the generator turns them into the torque waveform, the thorax saturates it at the limit.

The controller and the filter are designed on the nominal vehicle (ocp.design.design_model);
the simulated vehicle may differ (`mismatch`: mass, inertia, thorax quality factor and resonance,
as relative changes), and the generator keeps assuming the nominal thorax. Disturbances: the
start (deviations of body states from the orbit), a "1 - cosine" gust (vifs_sym.environment.
DiscreteGust), steady wind (the preset's), sensor noise, the mismatch.

Everything is logged per wingbeat (states at the boundaries, estimates, commands, peak torques,
saturated share, power, readings, solve times) and per step for the body and the torques, and
summarised: recovery time (attitude within 2 deg and body velocity within 2 cm/s of the orbit
from then to the end, at the wingbeat boundaries, where the orbit is at phase 0), final and peak
errors, peak torque against the limit, saturated time, mean power, estimation RMS errors, real-
time factor.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
import time
from dataclasses import dataclass, field

import numpy as np

import vifs_sym as vs
from ocp.control_interface import Controller, Estimator
from ocp.design import AXES, DesignModel, averaged_design, design_model
from ocp.exact_plan import PLAN_MODELS
from ocp.kalman import KalmanFilter, MotionCapture, position_before_end
from ocp.nmpc import PREDICTIONS as NMPC_PREDICTIONS
from ocp.tracking import PROJECTIONS, Plan, load_plan, plan_reference
from vifs_sym.body import BODY
from vifs_sym.environment import DiscreteGust, Environment
from vifs_sym.generator import TORQUE_COMMAND, CommandedModel
from vifs_sym.integrators import SimulationError, Simulator
from vifs_sym.model import model_params, nominal_params
from vifs_sym.sensors import make_sensors

from .controllers import CONTROLLERS

FEEDBACKS = ("onboard", "mocap", "truth")
# the maneuvers a flight can track (ocp.maneuver.Maneuver.standard's kinds; "saccade" where the
# planner has it)
MANEUVERS = ("climb", "yaw", "hop", "saccade")
PREDICTIONS = ("nonlinear", "linear")
ONBOARD_SENSORS = "ocelli,compass,halteres,optic_flow"
APPLIED = ["u_stroke_l", "u_rotation_l", "u_stroke_r", "u_rotation_r"]
# a start's deviations in the units a person quotes for each state: name -> (SI per unit, unit)
# (vifs fly --start, vifs montecarlo --start-spread)
# the SI unit of each state a start, an error or an estimate names, as JSON keys carry it
STATE_SI = {**dict.fromkeys(("roll", "pitch", "yaw"), "rad"), **dict.fromkeys("xyz", "m"),
            **dict.fromkeys(("vx", "vy", "vz"), "m_s"),
            **dict.fromkeys(("wx", "wy", "wz"), "rad_s")}


def si_keyed(values: dict) -> dict:
    """{"roll": 0.26} -> {"roll_rad": 0.26}: each state's value keyed with its SI unit."""
    return {f"{k}_{STATE_SI[k]}": v for k, v in values.items()}


START_UNITS = {**{n: (math.pi / 180, "deg") for n in ("roll", "pitch", "yaw")},
               **{n: (1e-3, "mm") for n in ("x", "y", "z")},
               **{n: (1e-2, "cm/s") for n in ("vx", "vy", "vz")},
               **{n: (1.0, "rad/s") for n in ("wx", "wy", "wz")}}
# relative model mismatch: name -> the preset keys it scales
MISMATCH_KEYS = {"mass": ["body.mass_mg"], "inertia": ["body.inertia_mg_mm2"],
                 "quality_factor": ["actuator.quality_factor"],
                 "resonance": ["actuator.resonance_hz"]}
# what "recovered" means (at the wingbeat boundaries, against the orbit's state there)
ATTITUDE_TOL = math.radians(2.0)
VELOCITY_TOL = 0.02
POSITION_TOL = 2e-3


@dataclass
class ManeuverSpec:
    """A planned maneuver for the loop to track (ocp.tracking): kind and size (rad for yaw, m
    otherwise; None: the planner's default) planned by ocp.maneuver.ManeuverProblem from the
    hover trim, at minimum effort in `beats` wingbeats (None: in minimum time,
    ocp.maneuver_search.minimum_time), or the plan read from `plan_file` (a `vifs maneuver
    --out` record, maneuver_KIND.json)."""

    kind: str = "climb"
    size: float | None = None
    beats: int | None = None
    plan_file: str | None = None
    projection: str = "acceleration"  # of the plan's commands onto the axes (ocp.tracking)
    # what the loop tracks: the averaged plan projected onto the axes, or the plan solved on
    # the exact one-wingbeat map near it (ocp.exact_plan), which the plant can fly
    plan_model: str = "exact"

    def check(self) -> None:
        if self.plan_model not in PLAN_MODELS:
            raise ValueError(f"maneuver plan_model = {self.plan_model!r}; expected one of "
                             f"{PLAN_MODELS}")
        if self.projection not in PROJECTIONS:
            raise ValueError(f"maneuver projection = {self.projection!r}; expected one of "
                             f"{PROJECTIONS}")
        if self.plan_file is None and self.kind not in MANEUVERS:
            raise ValueError(f"maneuver kind = {self.kind!r}; expected one of {MANEUVERS}")
        if self.size is not None and not (math.isfinite(self.size) and self.size != 0):
            raise ValueError(f"maneuver size = {self.size}; expected a finite nonzero number "
                             "(rad for yaw, m otherwise)")
        if self.beats is not None and self.beats < 1:
            raise ValueError(f"maneuver beats = {self.beats}; expected >= 1 wingbeat")

    def to_dict(self) -> dict:
        size = f"size_{'rad' if self.kind == 'yaw' else 'm'}"  # the planner's SI unit
        return {"kind": self.kind, size: self.size, "beats": self.beats,
                "plan_file": self.plan_file, "projection": self.projection,
                "plan_model": self.plan_model}


def planned_maneuver(insect: vs.Insect, spec: ManeuverSpec, design: DesignModel) -> Plan:
    """The Plan of a maneuver spec on this design (ocp.tracking.plan_reference): planned now
    (ocp.maneuver) or read from the spec's file; with plan_model "exact", the plan solved on
    the exact one-wingbeat map near it (ocp.exact_plan, from the parameters' projection: the
    acceleration-matching one diverges on the large turns), its open-loop check in
    plan.check. Raises ValueError for a kind the planner does not have,
    ocp.maneuver.ManeuverError where it cannot be flown."""
    from ocp.maneuver import KINDS, Maneuver, ManeuverProblem

    trim = design.trim
    problem = ManeuverProblem(insect, trim.u, trim.x)
    if spec.plan_file is not None:
        rec = load_plan(spec.plan_file)
        x, z, kind = rec["x"], rec["z"], rec["kind"]
    else:
        if spec.kind not in KINDS:
            raise ValueError(f"maneuver kind = {spec.kind!r}: this planner (ocp.maneuver) "
                             f"plans {', '.join(KINDS)}")
        man = Maneuver.standard(spec.kind, insect, spec.size)
        if spec.beats is None:
            from ocp.maneuver_search import minimum_time

            res = minimum_time(problem, man, verify=False)
        else:
            res = problem.solve(man, spec.beats)
        x, z, kind = res.x, res.z, spec.kind
    if spec.plan_model == "averaged":
        return plan_reference(design, x, z, trim.x, problem.z_hover, averaged=problem.plant,
                              kind=kind, projection=spec.projection)
    from ocp.exact_plan import ExactPlanProblem, check_plan

    exact = design.exact if design.kind == "averaged" else design
    start = time.perf_counter()
    reference = plan_reference(exact, x, z, trim.x, problem.z_hover, kind=kind,
                               projection="parameters")
    solver = ExactPlanProblem(exact)
    plan = solver.solve(reference)
    plan.check = check_plan(exact, plan, plan.n_plan, solver)
    plan.check["solve_s"] = time.perf_counter() - start
    return plan


@dataclass
class Scenario:
    controller: str = "lqr"  # a name in analysis.controllers.CONTROLLERS
    design: str = "wingbeat"
    feedback: str = "onboard"
    duration: float = 1.0  # s
    start: dict = field(default_factory=lambda: {"roll": math.radians(5),
                                                 "pitch": math.radians(5)})
    gust: DiscreteGust | None = None
    mismatch: dict = field(default_factory=dict)
    seed: int = 0
    height: float = 0.1  # m above the ground (the optic flow sees it)
    mocap: MotionCapture = field(default_factory=MotionCapture)
    noise_scale: float = 1.0
    input_weight: float | None = None  # None: the controller's default (CONTROLLERS)
    horizon: int = 10  # MPC, wingbeats
    steps_per_beat: int = 40
    compiled: bool = True
    prediction: str = "nonlinear"  # the filter's: "nonlinear" (extended) or "linear"
    integral: bool | None = None  # integral action on the position; None: with mocap
    maneuver: ManeuverSpec | None = None  # a planned maneuver to track (lqr, nmpc)
    nmpc_prediction: str = "wingbeat"  # the NMPC's prediction model (ocp.nmpc.PREDICTIONS)
    nmpc_horizon: int = 5  # wingbeats
    # exact Jacobians at the first nodes, the rest shifted (ocp.nmpc); 1 tracked as all 5 did
    # (a 5 mm climb: 2.67 against 2.65 mm RMS) at half the time (3.6 against 7.2 ms median)
    nmpc_jacobian_nodes: int | None = 1

    def check(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ValueError(f"controller = {self.controller!r}; expected one of "
                             f"{tuple(CONTROLLERS)}")
        if self.prediction not in PREDICTIONS:
            raise ValueError(f"prediction = {self.prediction!r}; expected one of {PREDICTIONS}")
        if self.nmpc_prediction not in NMPC_PREDICTIONS:
            raise ValueError(f"nmpc_prediction = {self.nmpc_prediction!r}; expected one of "
                             f"{NMPC_PREDICTIONS}")
        if self.nmpc_horizon < 1:
            raise ValueError(f"nmpc_horizon = {self.nmpc_horizon}; expected >= 1 wingbeat")
        if self.maneuver is not None:
            self.maneuver.check()
            why_not = CONTROLLERS[self.controller].no_maneuver
            if why_not is not None:
                trackers = " or ".join(f"'{n}'" for n, c in CONTROLLERS.items()
                                       if c.no_maneuver is None)
                raise ValueError(f"maneuver: {why_not}; track a maneuver with controller "
                                 f"{trackers}")
        if self.controller == "nmpc" and self.design != "wingbeat":
            raise ValueError(f"design = {self.design!r} with controller 'nmpc': the NMPC's "
                             "model is its nmpc_prediction ('wingbeat' or 'averaged'); its "
                             "design must be 'wingbeat'")
        if self.feedback not in FEEDBACKS:
            raise ValueError(f"feedback = {self.feedback!r}; expected one of {FEEDBACKS}")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration = {self.duration}; expected a positive number of s")
        for name, value in self.start.items():
            if name not in BODY.names:
                raise ValueError(f"start: unknown state {name!r}; expected some of "
                                 f"{', '.join(BODY.names)}")
            if not math.isfinite(value):
                raise ValueError(f"start: {name} = {value}; expected a finite number")
        for name, value in self.mismatch.items():
            if name not in MISMATCH_KEYS:
                raise ValueError(f"mismatch: unknown {name!r}; expected some of "
                                 f"{', '.join(MISMATCH_KEYS)}")
            if not (math.isfinite(value) and -0.5 < value < 0.5):
                raise ValueError(f"mismatch: {name} = {value}; expected a relative change "
                                 "between -0.5 and 0.5")

    def structure(self) -> Scenario:
        """What the built loop depends on: this scenario without its start, seed, noise scale,
        duration, gust numbers (a gust or none stays) and mass or inertia mismatch, which are
        numbers a built loop takes (ClosedLoop.rerun)."""
        return dataclasses.replace(
            self, start={}, seed=0, noise_scale=1.0, duration=1.0,
            gust=None if self.gust is None else DiscreteGust(),
            mismatch={k: v for k, v in self.mismatch.items() if k not in ("mass", "inertia")})

    def to_dict(self) -> dict:
        return {"controller": self.controller, "design": self.design,
                "feedback": self.feedback, "duration_s": self.duration,
                "start": si_keyed(self.start), "seed": self.seed, "height_m": self.height,
                "mismatch_relative": dict(self.mismatch), "noise_scale": self.noise_scale,
                "gust": None if self.gust is None else {
                    "speed_m_s": self.gust.speed, "direction": list(self.gust.direction),
                    "start_s": self.gust.start, "duration_s": self.gust.duration},
                "mocap": {"noise_m": self.mocap.noise, "latency_s": self.mocap.latency,
                          "rate_Hz": self.mocap.rate} if self.feedback == "mocap" else None,
                "input_weight": self.input_weight, "horizon_beats": self.horizon,
                "filter_prediction": self.prediction, "integral_action": self.integral,
                "steps_per_beat": self.steps_per_beat,
                "maneuver": None if self.maneuver is None else self.maneuver.to_dict(),
                **({"nmpc_prediction": self.nmpc_prediction,
                    "nmpc_horizon_beats": self.nmpc_horizon,
                    "nmpc_jacobian_nodes": self.nmpc_jacobian_nodes}
                   if self.controller == "nmpc" else {})}


@dataclass
class FlightLog:
    """Per wingbeat k (n of them): boundary states x (n+1, nx), the estimator's state
    deviations and the true ones (n+1, ns; the estimate is the prediction the command used),
    commands v (n, 6) and z (n, 8), torques (commanded and applied peak |u|, N m), the share of
    steps with a commanded input over the limit, mean actuator power (W), readings, controller
    time (s). Per step: t_fine, body states x_fine (n S + 1, 12), commanded and applied
    torques (n S, 4)."""

    t: np.ndarray
    x: np.ndarray
    estimate: np.ndarray
    truth: np.ndarray
    v: np.ndarray
    z: np.ndarray
    torque_commanded: np.ndarray
    torque_applied: np.ndarray
    saturated: np.ndarray
    clipped: np.ndarray  # the command was clipped into the control parameters' ranges
    power: np.ndarray
    readings: np.ndarray
    controller_time: np.ndarray
    t_fine: np.ndarray
    x_fine: np.ndarray
    torque_fine: np.ndarray
    applied_fine: np.ndarray
    state_names: list[str]
    body: list[int]  # the body states' columns of x
    estimate_names: list[str]
    reading_names: list[str]
    solver: list = field(default_factory=list)


@dataclass
class FlightResult:
    insect: str
    scenario: Scenario
    design: DesignModel
    log: FlightLog
    summary: dict
    diverged: str | None = None  # the SimulationError's message, where the run diverged

    def to_dict(self, traces: bool = True) -> dict:
        out = {"insect": self.insect, "scenario": self.scenario.to_dict(),
               "summary": self.summary, "diverged": self.diverged}
        if traces:
            lg = self.log
            out["traces"] = {
                "t_s": lg.t.tolist(),
                "body_states": BODY.names,
                "body_state_units": [STATE_SI[n] for n in BODY.names],
                "x_si": lg.x[:, lg.body].tolist(),
                "axes": AXES, "v_rad": lg.v.tolist(),
                "torque_commanded_peak_Nm": lg.torque_commanded.tolist(),
                "torque_applied_peak_Nm": lg.torque_applied.tolist(),
                "saturated_share": lg.saturated.tolist(), "power_W": lg.power.tolist()}
        return out


def vehicle_with_mismatch(insect: vs.Insect, mismatch: dict) -> vs.Insect:
    """The simulated vehicle: the preset with relative changes (MISMATCH_KEYS)."""
    out = insect
    table = insect.to_dict()
    for name, rel in mismatch.items():
        for key in MISMATCH_KEYS[name]:
            section, _, k = key.partition(".")
            value = table[section][k]
            scaled = [x * (1 + rel) for x in value] if isinstance(value, list) else (
                value * (1 + rel))
            out = out.replace(key, scaled)
    return out


def loop_sensors(scenario: Scenario) -> tuple:
    """The vehicle's sensors in this scenario's loop: none where the true state is fed back."""
    return () if scenario.feedback == "truth" else make_sensors(ONBOARD_SENSORS)


def loop_design(insect: vs.Insect, scenario: Scenario,
                design: DesignModel | None = None) -> DesignModel:
    """The design model the scenario's controller is designed on (ocp.design: the exact
    one-wingbeat map through the loop's sensors, or the averaged model derived from it), the
    given `design` where it is of the scenario's kind or the exact map under it. To build a
    controller of your own before the loop: ClosedLoop(insect, scenario, design=design,
    controller=Mine(design))."""
    exact = design.exact if design is not None and design.kind == "averaged" else design
    if exact is None:
        exact = design_model(insect, loop_sensors(scenario),
                             steps_per_beat=scenario.steps_per_beat, height=scenario.height)
    if design is not None and design.kind == scenario.design:
        return design
    return exact if scenario.design == "wingbeat" else averaged_design(exact)


class ClosedLoop:
    """A designed loop (design model, filter, controller), flown again and again."""

    def __init__(self, insect: vs.Insect, scenario: Scenario, design: DesignModel | None = None,
                 plan: Plan | None = None, controller: Controller | None = None,
                 estimator: Estimator | None = None):
        """plan: the scenario's maneuver planned already (planned_maneuver on this design),
        to fly it again without planning it again. controller: an object of your own
        (ocp.control_interface.Controller) instead of the one the scenario names, designed on
        this loop's design (loop_design); estimator: one instead of the Kalman filter, fed
        with the onboard readings it names (not with the truth feedback)."""
        scenario.check()
        if estimator is not None and scenario.feedback == "truth":
            raise ValueError("estimator: the feedback 'truth' has no readings to estimate "
                             "from; pass an estimator with feedback 'onboard' or 'mocap'")
        self.insect, self.scenario = insect, scenario
        # the simulated vehicle first: a mismatch that makes it unrealisable fails before the
        # design's work
        true_vehicle = vehicle_with_mismatch(insect, scenario.mismatch)
        # the estimator always uses the exact map, the controller the chosen design (the
        # averaged one is derived from the exact one: one plant, one linearisation)
        self.design = loop_design(insect, scenario, design)
        self.exact = self.design.exact if self.design.kind == "averaged" else self.design
        self.plan = (None if scenario.maneuver is None
                     else plan if plan is not None
                     else planned_maneuver(insect, scenario.maneuver, self.design))
        self.controller = (controller if controller is not None else
                           CONTROLLERS[scenario.controller].build(self.design, scenario,
                                                                  self.plan))
        self.filter = estimator
        if estimator is None and scenario.feedback != "truth":
            self.filter = KalmanFilter.build(
                self.exact, mocap=scenario.mocap if scenario.feedback == "mocap" else None)
        env = Environment(gusts=scenario.gust)
        u_base, sensors = self.design.model.controls.u_base, self.design.model.sensors
        self.plant = CommandedModel(true_vehicle, u_base, sensors=sensors, environment=env,
                                    onboard=insect)
        self.simulator = Simulator(self.plant, scenario.steps_per_beat,
                                   compiled=scenario.compiled)
        self.plant_p = self.plant.p0  # the simulated vehicle's numbers (rerun changes them)
        # the extended filter's model: the nominal vehicle in still air. The mass and inertia
        # are parameters of the plant's own Function; a thorax mismatch or a gust changes the
        # Function, so those need a model of their own (compiled once, then cached)
        self.predictor, self.predictor_p = None, None
        if self.filter is not None and scenario.prediction == "nonlinear":
            structural = scenario.gust is not None or any(
                k in scenario.mismatch for k in ("quality_factor", "resonance"))
            if structural:
                nominal = CommandedModel(insect, u_base, sensors=sensors)
                self.predictor = Simulator(nominal, scenario.steps_per_beat,
                                           compiled=scenario.compiled)
                self.predictor_p = nominal.p0
            else:
                self.predictor = self.simulator
                self.predictor_p = nominal_params(insect)

    def rerun(self, scenario: Scenario) -> ClosedLoop:
        """This loop in another scenario of the same structure (Scenario.structure: only the
        start, seed, noise scale, duration, a gust's numbers and the mass and inertia mismatch
        differ), sharing the design, controller, filter and compiled plant: nothing is built
        again, only the simulated vehicle's parameters are recomputed. A study's runs of one
        structure cost their flights alone this way (~0.25 s a 1 s LQR flight, against ~1 s
        with the loop built again each time)."""
        scenario.check()
        if scenario.structure() != self.scenario.structure():
            raise ValueError("rerun: the scenario differs from the loop's in more than the "
                             "start, seed, noise scale, duration, gust numbers and mass or "
                             "inertia mismatch; build a ClosedLoop for it")
        out = copy.copy(self)
        out.scenario = scenario
        env = Environment(gusts=scenario.gust)
        out.plant_p = model_params(vehicle_with_mismatch(self.insect, scenario.mismatch), env)
        return out

    def readings(self, X, Y) -> np.ndarray:
        """The filter's noiseless readings of one wingbeat from its states X (S+1, nx) and
        outputs Y (S, ny), in the filter's order: the sensors' wingbeat means, then the motion
        capture's sample `latency` before the wingbeat's end."""
        mocap = self.filter.measurement.mocap
        cols, position = self._reading_columns
        y = np.zeros(len(self.filter.measurement.names))
        y[:len(cols)] = Y[:, cols].mean(axis=0)
        if mocap is not None:
            y[len(cols):] = position_before_end(X[:, position], self.design.period,
                                                mocap.latency)
        return y

    @functools.cached_property
    def _reading_columns(self):
        out = self.plant.output
        return ([out.index(r) for r in self.filter.measurement.names if r in out.names],
                self.plant.state.indices("position"))

    def predict(self, estimate, v, u, t0):
        """(y_hat, s_next) of the filter's extended prediction (ocp.kalman.KalmanFilter.update):
        the nominal vehicle's wingbeat from the prior `estimate` (over the design's states)
        under the command v (the plant's input u); None for the linear filter."""
        if self.predictor is None:
            return None
        d, kf = self.design, self.filter
        x_hat = d.x_orbit + estimate[:self.plant.nx]
        # unchecked: a prior the nominal model cannot fly means the loop has failed, and the
        # plant's own check reports that (the compiled loop does the same)
        end = self.predictor.step(x_hat, u, p=self.predictor_p, t0=t0)
        y_hat = self.readings(self.predictor.beat_states, self.predictor.beat_outputs)
        return y_hat, d.deviation(end, v)[d.index(kf.states)]

    def start_state(self) -> np.ndarray:
        x = self.design.x_orbit.copy()
        for name, value in self.scenario.start.items():
            x[self.plant.state.index(name)] += value
        return x

    def fly(self, progress=None) -> FlightResult:
        sc, d, plant, sim = self.scenario, self.design, self.plant, self.simulator
        f = self.insect.kinematics.frequency
        T, S = 1.0 / f, sc.steps_per_beat
        n = max(1, int(round(sc.duration * f)))
        rng = np.random.default_rng(sc.seed)
        out_idx = {n_: plant.output.index(n_) for n_ in plant.output.names}
        cmd_cols = [out_idx[c] for c in TORQUE_COMMAND]
        app_cols = [out_idx[c] for c in APPLIED]
        power_col = out_idx["actuator_power"]
        kf = self.filter
        n_read = 0 if kf is None else len(kf.measurement.names)
        lim = self.insect.actuator.torque_limit
        ns = len(d.states)
        x = self.start_state()
        v_prev, z_prev = np.zeros(len(AXES)), d.z_orbit.copy()
        if kf is not None:
            kf.reset()
        self.controller.reset()
        log = {k: [] for k in ("x", "estimate", "truth", "v", "z", "tc", "ta", "sat", "power",
                               "readings", "ctime", "x_fine", "tq_fine", "ap_fine",
                               "clipped")}
        log["x"].append(x.copy())
        body = plant.state.indices(BODY.names)
        log["x_fine"].append(x[body])
        diverged = None
        t_wall = time.perf_counter()
        for k in range(n):
            truth = d.deviation(x, v_prev)
            estimate = truth if kf is None else kf.full()
            t0 = time.perf_counter()
            v = self.controller.step(estimate)
            log["ctime"].append(time.perf_counter() - t0)
            z, clipped = d.feasible_command(v)
            if clipped:  # what the wings were really asked for, in the axes
                v = np.linalg.lstsq(d.mixer, z - d.z_orbit, rcond=None)[0]
            u = plant.command(z, z_prev, k * T)
            try:
                x_next = sim.step(x, u, p=self.plant_p, t0=k * T, check=True)
            except SimulationError as e:
                diverged = str(e)
                break
            X, Y = sim.beat_states, sim.beat_outputs
            if kf is not None:
                y = self.readings(X, Y)
                y += sc.noise_scale * kf.measurement.std * rng.standard_normal(n_read)
                log["readings"].append(y)
            log["estimate"].append(estimate[:ns].copy())
            log["truth"].append(truth)
            tc, ta = np.abs(Y[:, cmd_cols]), np.abs(Y[:, app_cols])
            log["v"].append(v)
            log["z"].append(z)
            log["tc"].append(tc.max())
            log["ta"].append(ta.max())
            log["sat"].append(float(np.mean(np.any(tc > lim, axis=1))))
            log["power"].append(float(Y[:, power_col].mean()))
            log["x_fine"].extend(X[1:, body])
            log["tq_fine"].extend(Y[:, cmd_cols].copy())
            log["ap_fine"].extend(Y[:, app_cols].copy())
            log["clipped"].append(clipped)
            if kf is not None:  # after the logs: the predictor may be the plant's simulator
                kf.update(y, v, self.predict(estimate, v, u, k * T))
            x, v_prev, z_prev = x_next, v, z
            log["x"].append(x.copy())
            if progress is not None:
                progress(k + 1, n)
        wall = time.perf_counter() - t_wall
        flown = len(log["v"])
        lg = FlightLog(
            t=np.arange(flown + 1) * T, x=np.array(log["x"]),
            estimate=np.array(log["estimate"]).reshape(flown, ns),
            truth=np.array(log["truth"]).reshape(flown, ns),
            v=np.array(log["v"]).reshape(flown, len(AXES)),
            z=np.array(log["z"]).reshape(flown, len(d.z_orbit)),
            torque_commanded=np.array(log["tc"]), torque_applied=np.array(log["ta"]),
            saturated=np.array(log["sat"]), power=np.array(log["power"]),
            clipped=np.array(log["clipped"], dtype=bool),
            readings=np.array(log["readings"]).reshape(len(log["readings"]), n_read),
            controller_time=np.array(log["ctime"]),
            t_fine=np.arange(len(log["x_fine"])) * T / S, x_fine=np.array(log["x_fine"]),
            torque_fine=np.array(log["tq_fine"]).reshape(-1, 4),
            applied_fine=np.array(log["ap_fine"]).reshape(-1, 4),
            state_names=list(plant.state.names), body=body, estimate_names=list(d.states),
            reading_names=[] if kf is None else list(kf.measurement.names),
            solver=getattr(self.controller, "stats", []))
        summary = summarize(self, lg, wall, diverged)
        return FlightResult(insect=self.insect.name, scenario=sc, design=d, log=lg,
                            summary=summary, diverged=diverged)


def _recovery_time(ok: np.ndarray, T: float) -> float | None:
    """The first boundary from which ok holds to the end (s), or None."""
    if not ok.size or not ok[-1]:
        return None
    bad = np.nonzero(~ok)[0]
    return float((bad[-1] + 1) * T) if bad.size else 0.0


def summarize(loop: ClosedLoop, lg: FlightLog, wall: float, diverged: str | None) -> dict:
    d = loop.design
    T = d.period
    st = loop.plant.state
    plan = getattr(loop, "plan", None)
    ref = reference_states(loop, len(lg.x))
    dev = lg.x - ref
    att = np.abs(st.get(dev, ["roll", "pitch"])).max(axis=1)
    vel = np.linalg.norm(st.get(dev, "velocity"), axis=1)
    pos = np.linalg.norm(st.get(dev, "position"), axis=1)
    att_ok, vel_ok = att < ATTITUDE_TOL, vel < VELOCITY_TOL
    lim = loop.insect.actuator.torque_limit
    est = {}
    if loop.filter is not None and lg.estimate.size:
        for name in ("roll", "pitch", "yaw", "vx", "vy", "vz", "wx", "wy", "wz", "x", "y", "z"):
            if name in loop.filter.states:
                i = d.states.index(name)
                est[name] = float(np.sqrt(np.mean((lg.estimate[:, i] - lg.truth[:, i]) ** 2)))
    simulated = lg.t[-1]
    ctime = lg.controller_time
    out = {
        "beats": int(len(lg.v)), "simulated_s": float(simulated),
        "diverged": diverged is not None,
        "attitude_recovery_time_s": _recovery_time(att_ok, T),
        "recovery_time_s": _recovery_time(att_ok & vel_ok, T),
        "position_recovery_time_s": _recovery_time(pos < POSITION_TOL, T),
        "recovered": bool(att_ok[-1] and vel_ok[-1] and diverged is None),
        "final_attitude_error_deg": float(np.degrees(att[-1])),
        "final_velocity_error_m_s": float(vel[-1]),
        "final_velocity_deviation_m_s": dict(zip(("vx", "vy", "vz"),
                                                 st.get(dev[-1], "velocity").tolist(),
                                                 strict=True)),
        "final_position_error_m": float(pos[-1]),
        "peak_attitude_error_deg": float(np.degrees(att.max())),
        "peak_velocity_error_m_s": float(vel.max()),
        "peak_position_error_m": float(pos.max()),
        "peak_torque_commanded_Nm": float(lg.torque_commanded.max(initial=0.0)),
        "peak_torque_applied_Nm": float(lg.torque_applied.max(initial=0.0)),
        "torque_limit_Nm": lim,
        "saturated_time_s": float(lg.saturated.sum() * T),
        "clipped_commands": int(lg.clipped.sum()),
        "mean_power_W": float(lg.power.mean()) if lg.power.size else None,
        "estimation_rms": si_keyed(est),
        "wall_s": wall, "real_time_factor": float(simulated / wall) if wall > 0 else None,
        "controller_median_s": float(np.median(ctime)) if ctime.size else None,
        "controller_p99_s": float(np.percentile(ctime, 99)) if ctime.size else None,
        "design": {"kind": d.kind, "sensors": [s.name for s in d.model.sensors],
                   "readings": lg.reading_names,
                   "controller_spectral_radius_on_design": getattr(
                       loop.controller, "spectral_radius", None)},
        "definitions": {
            "recovered": f"attitude within {math.degrees(ATTITUDE_TOL):g} deg and body velocity"
                         f" within {VELOCITY_TOL * 100:g} cm/s of the hover orbit at every "
                         "wingbeat boundary from then to the end",
            "position": f"distance from the hover set point; within {POSITION_TOL * 1e3:g} mm"},
    }
    if plan is not None:
        out["tracking"] = tracking_errors(loop, lg, ref)
        out["plan"] = plan.to_dict()
        out["definitions"]["reference"] = (
            "with a maneuver every error above is against the plan's reference at that "
            "wingbeat boundary (ocp.tracking: the planned state plus the orbit's phase-0 "
            "offset; hover at the end state after the plan), not against the start's hover")
    mpc_stats = [s for s in lg.solver if isinstance(s, dict) and "slack_Nm" in s]
    if mpc_stats:
        out["mpc_max_slack_Nm"] = float(max(s["slack_Nm"] for s in mpc_stats))
        out["mpc_iterations_median"] = float(np.median([s["iterations"] for s in mpc_stats]))
        if any("qp_failures" in s for s in mpc_stats):  # the NMPC's QPs HPIPM did not finish
            out["nmpc_qp_failures"] = int(sum(s.get("qp_failures", 0) for s in mpc_stats))
    return out


def reference_states(loop: ClosedLoop, n: int) -> np.ndarray:
    """(n, nx): the plant states the loop aims at, at boundaries 0 .. n-1: the orbit, or with
    a maneuver the orbit plus the plan's deviation (its sensor states at the orbit's)."""
    d = loop.design
    plan = getattr(loop, "plan", None)
    if plan is None:
        return np.tile(d.x_orbit, (n, 1))
    nx = loop.plant.nx
    return d.x_orbit + plan.states_over(0, n)[:, :nx]


def tracking_errors(loop: ClosedLoop, lg: FlightLog, ref: np.ndarray) -> dict:
    """Tracking error against the plan at the wingbeat boundaries: position (distance, m) and
    attitude (the largest of |roll|, |pitch|, |yaw| differences, deg), RMS and max, over the
    plan and over the whole flight; the heading and height change reached against planned."""
    st = loop.plant.state
    dev = lg.x - ref
    pos = np.linalg.norm(st.get(dev, "position"), axis=1)
    att = np.degrees(np.abs(st.get(dev, "attitude")).max(axis=1))
    n_plan = min(loop.plan.n_beats + 1, len(pos))

    def rms(a):
        return float(np.sqrt(np.mean(a ** 2))) if a.size else None

    start = st.get(lg.x[0], ["x", "y", "z", "yaw"])
    return {
        "position_rms_m": rms(pos), "position_max_m": float(pos.max()),
        "attitude_rms_deg": rms(att), "attitude_max_deg": float(att.max()),
        "plan_position_rms_m": rms(pos[:n_plan]), "plan_attitude_rms_deg": rms(att[:n_plan]),
        "final_position_error_m": float(pos[-1]), "final_attitude_error_deg": float(att[-1]),
        "planned_change": dict(zip(("dx_m", "dy_m", "dz_m", "dyaw_rad"),
                                   (st.get(ref[-1], ["x", "y", "z", "yaw"]) - start).tolist(),
                                   strict=True)),
        "flown_change": dict(zip(("dx_m", "dy_m", "dz_m", "dyaw_rad"),
                                 (st.get(lg.x[-1], ["x", "y", "z", "yaw"]) - start).tolist(),
                                 strict=True)),
        "plan_beats": loop.plan.n_beats,
        "definition": "at the wingbeat boundaries, against the plan's reference; 'plan_' over "
                      "the plan's wingbeats only, the others over the whole flight"}


def fly(insect: vs.Insect, scenario: Scenario | None = None, progress=None) -> FlightResult:
    """Design the loop for the scenario and fly it once."""
    return ClosedLoop(insect, scenario or Scenario()).fly(progress)
