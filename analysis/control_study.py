"""Which design model's LQR stabilises the full flapping model (docs/control.md).

For each preset, two linear design models of the hovering plant at the wingbeat rate
(ocp.design.design_model, no sensors, 40 RK4 steps per wingbeat): "wingbeat", the exact
one-wingbeat map of the full model flown through its actuators by the wing-trajectory generator,
linearised at its periodic orbit, and "averaged", the same map with the body rows replaced by the
averaged model's (its other rows are the exact map's). An LQR (ocp.lqr.LQR, position feedback,
Bryson weights with a stated input weight) is designed on each and judged twice:

- linearly, on the exact map: the eigenvalues of Phi_w - Gamma_w K over the LQR's states are
  the closed-loop Floquet multipliers of the full model at the wingbeat boundaries; spectral
  radius below 1 is the prediction "stabilises";
- by a short truth-feedback flight of the full nonlinear model with the torque limit
  (analysis.closed_loop, 5 deg roll + 5 deg pitch over 0.5 s by default): recovered or not, and
  the peak commanded actuator torque against the limit. An input weight search over a few
  values gives the smallest weight whose flight recovers without the generator asking for more
  than the limit.

A vehicle (or one design of it) that cannot be designed - no trim, no periodic orbit, no
Riccati solution - is a row with the reason, not a crash of the study.

`lqr_vs_mpc` is the second study: on one vehicle, the LQR and the linear MPC with the same
weights from a large start, and the largest roll = pitch start each recovers from with truth
and with onboard feedback (ocelli, compass, halteres, optic flow; one design reused, it takes
~30 s to build).

Run: python -m analysis.control_study [--presets ...] [--json] [--skip-mpc]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field

import numpy as np

import vifs_sym as vs
from ocp.design import DESIGNS, DesignModel, averaged_design, design_model
from ocp.lqr import LQR
from ocp.mpc import MPCError
from vifs_sym.body import BODY
from vifs_sym.sensors import make_sensors

from .closed_loop import ONBOARD_SENSORS, ClosedLoop, Scenario

PRESETS = ("blowfly_mfi", "drosophila", "bumblebee", "hawkmoth", "robobee")
STUDY_WEIGHT = 30.0  # the stability table's (truth feedback; vifs fly's LQR uses 100, whose
# margin the onboard filter's first, large corrections need: analysis.controllers.CONTROLLERS)
WEIGHT_GRID = (1.0, 3.0, 10.0, 30.0, 100.0, 300.0)
STABILITY_START = {"roll": math.radians(5), "pitch": math.radians(5)}
STABILITY_DURATION = 0.5  # s
LATERAL = ("y", "roll", "yaw", "vy", "wx", "wz")  # the rest of the body is longitudinal
# Bryson scales of the body (ocp.lqr.STATE_SCALES) to compare eigenvector entries in one unit
_BODY_SCALE = {"position": 1e-3, "attitude": math.radians(1.0), "velocity": 1e-2,
               "angular_velocity": 0.1}


@dataclass
class Multiplier:
    """A Floquet multiplier mu (one wingbeat), its exponent log(mu)/T (1/s), the body state
    that dominates its eigenvector and the lateral states' share of the eigenvector's body
    part (entries divided by the Bryson scales, squared)."""

    mu: complex
    exponent: complex
    dominant: str
    lateral_share: float

    @property
    def group(self) -> str:
        return "lateral" if self.lateral_share > 0.5 else "longitudinal"

    def to_dict(self) -> dict:
        return {"abs": abs(self.mu), "mu": [self.mu.real, self.mu.imag],
                "exponent_per_s": [self.exponent.real, self.exponent.imag],
                "dominant": self.dominant, "lateral_share": self.lateral_share,
                "group": self.group}


@dataclass
class FlightCheck:
    """One truth-feedback flight of the full model (analysis.closed_loop summary entries)."""

    input_weight: float
    recovered: bool
    recovery_time_s: float | None
    attitude_recovery_time_s: float | None
    peak_torque_commanded_Nm: float
    torque_limit_Nm: float
    saturated_time_s: float
    final_attitude_error_deg: float
    final_velocity_error_m_s: float
    peak_attitude_error_deg: float
    clipped_commands: int
    diverged: str | None = None

    @property
    def attitude_recovered(self) -> bool:
        """Attitude within the tolerance from some wingbeat to the end (velocity not judged:
        without position feedback the onboard loop's velocity wanders by ~1-2 cm/s with the
        sensor noise, at the edge of the 2 cm/s tolerance of `recovered`)."""
        return self.attitude_recovery_time_s is not None and self.diverged is None

    @property
    def inside_limit(self) -> bool:
        """The generator never asked for more than the actuator's limit."""
        return self.peak_torque_commanded_Nm <= self.torque_limit_Nm

    @property
    def good(self) -> bool:
        return self.recovered and self.inside_limit

    def to_dict(self) -> dict:
        return {**asdict(self), "inside_limit": self.inside_limit,
                "attitude_recovered": self.attitude_recovered}


@dataclass
class DesignResult:
    """An LQR designed on one design model, judged on the exact map and in flight."""

    kind: str
    input_weight: float
    spectral_radius_design: float | None = None  # on its own design model
    spectral_radius_exact: float | None = None  # on the exact one-wingbeat map
    multipliers: list[Multiplier] = field(default_factory=list)  # on the exact map, largest first
    flight: FlightCheck | None = None  # at input_weight
    search: list[FlightCheck] = field(default_factory=list)
    search_radius: dict[float, float] = field(default_factory=dict)  # weight -> on exact map
    error: str | None = None

    @property
    def stable(self) -> bool | None:
        return None if self.spectral_radius_exact is None else self.spectral_radius_exact < 1

    @property
    def prediction_confirmed(self) -> bool | None:
        """The linear prediction (stable or not) agrees with the flight's recovered or not."""
        if self.stable is None or self.flight is None:
            return None
        return self.stable == self.flight.recovered

    @property
    def smallest_weight_inside(self) -> float | None:
        good = [c.input_weight for c in self.search if c.good]
        return min(good) if good else None

    def to_dict(self) -> dict:
        return {"kind": self.kind, "input_weight": self.input_weight,
                "spectral_radius_design": self.spectral_radius_design,
                "spectral_radius_exact": self.spectral_radius_exact, "stable": self.stable,
                "multipliers": [m.to_dict() for m in self.multipliers],
                "flight": None if self.flight is None else self.flight.to_dict(),
                "prediction_confirmed": self.prediction_confirmed,
                "search": [c.to_dict() for c in self.search],
                "search_spectral_radius_exact": {f"{w:g}": r
                                                 for w, r in self.search_radius.items()},
                "smallest_weight_inside": self.smallest_weight_inside, "error": self.error}


@dataclass
class PresetResult:
    insect: str
    frequency_hz: float | None = None
    open_loop: list[Multiplier] = field(default_factory=list)  # the plant's, largest first
    averaged_open_loop: list[Multiplier] = field(default_factory=list)  # the averaged design's
    designs: dict[str, DesignResult] = field(default_factory=dict)
    error: str | None = None  # the exact map could not be built: nothing else could be
    wall_s: float = 0.0

    def to_dict(self) -> dict:
        return {"insect": self.insect, "frequency_hz": self.frequency_hz,
                "open_loop": [m.to_dict() for m in self.open_loop],
                "averaged_open_loop": [m.to_dict() for m in self.averaged_open_loop],
                "designs": {k: d.to_dict() for k, d in self.designs.items()},
                "error": self.error, "wall_s": self.wall_s}


def _reason(e: Exception) -> str:
    return f"{type(e).__name__}: {e}"


def multipliers(design: DesignModel, A: np.ndarray, states: list[str]) -> list[Multiplier]:
    """The eigenvalues of a one-wingbeat map A over `states` (names of design.states), largest
    first, with the body state that dominates each eigenvector."""
    T = design.period
    mu, V = np.linalg.eig(A)
    scale = {n: _BODY_SCALE[block] for block, names in BODY.blocks for n in names}
    body = [(i, n, scale[n]) for i, n in enumerate(states) if n in scale]
    lateral = np.array([n in LATERAL for _, n, _ in body])
    out = []
    for k in np.argsort(-np.abs(mu), kind="stable"):
        scaled = np.array([abs(V[i, k]) / s for i, _, s in body]) ** 2
        dominant = body[int(np.argmax(scaled))][1] if body else "-"
        share = float(scaled[lateral].sum() / scaled.sum()) if scaled.sum() > 0 else 0.0
        exponent = np.log(complex(mu[k])) / T if mu[k] != 0 else complex(-np.inf)
        out.append(Multiplier(mu=complex(mu[k]), exponent=exponent, dominant=dominant,
                              lateral_share=share))
    return out


def open_loop_multipliers(exact: DesignModel) -> list[Multiplier]:
    """The Floquet multipliers of the plant itself: its one-wingbeat map at a fixed command
    (the previous-command rows of s are zero and add only zero multipliers)."""
    plant = list(exact.model.state.names)
    idx = exact.index(plant)
    return multipliers(exact, exact.Phi[np.ix_(idx, idx)], plant)


def averaged_multipliers(averaged: DesignModel) -> list[Multiplier]:
    """The body block of the averaged design's map, exp(A T) of the averaged model's A: what
    the averaged design believes the open-loop multipliers are."""
    idx = averaged.index(BODY.names)
    return multipliers(averaged, averaged.Phi[np.ix_(idx, idx)], list(BODY.names))


def exact_closed_loop(exact: DesignModel, lqr: LQR) -> np.ndarray:
    """Phi_w - Gamma_w K over the LQR's states: the closed loop of the exact one-wingbeat map
    under the gain K designed on whichever design model lqr was built on."""
    idx = exact.index(lqr.weights.states)
    return exact.Phi[np.ix_(idx, idx)] - exact.Gamma[idx, :] @ lqr.K


def fly_check(insect: vs.Insect, design: DesignModel, input_weight: float,
              start: dict = STABILITY_START, duration: float = STABILITY_DURATION,
              controller: str = "lqr", feedback: str = "truth",
              compiled: bool = True) -> FlightCheck:
    """One flight of the full model under a controller designed on `design` (reused);
    compiled=False integrates through CasADi's virtual machine (no C compilation)."""
    sc = Scenario(controller=controller, design=design.kind, feedback=feedback,
                  duration=duration, start=dict(start), input_weight=input_weight,
                  steps_per_beat=design.steps_per_beat, compiled=compiled)
    s = ClosedLoop(insect, sc, design=design).fly().summary
    r = None if not s["diverged"] else "diverged"
    return FlightCheck(
        input_weight=input_weight, recovered=s["recovered"],
        recovery_time_s=s["recovery_time_s"],
        attitude_recovery_time_s=s["attitude_recovery_time_s"],
        peak_torque_commanded_Nm=s["peak_torque_commanded_Nm"],
        torque_limit_Nm=s["torque_limit_Nm"], saturated_time_s=s["saturated_time_s"],
        final_attitude_error_deg=s["final_attitude_error_deg"],
        final_velocity_error_m_s=s["final_velocity_error_m_s"],
        peak_attitude_error_deg=s["peak_attitude_error_deg"],
        clipped_commands=s["clipped_commands"], diverged=r)


def study_design(insect: vs.Insect, exact: DesignModel, design: DesignModel,
                 input_weight: float = STUDY_WEIGHT, weights=WEIGHT_GRID,
                 start: dict = STABILITY_START,
                 duration: float = STABILITY_DURATION) -> DesignResult:
    """The LQR of one design model: its closed loop on the exact map at input_weight, the
    flight at input_weight and at every weight of the search."""
    out = DesignResult(kind=design.kind, input_weight=input_weight)
    checks = {}
    for w in sorted({*weights, input_weight}):
        try:
            lqr = LQR(design, position=True, input_weight=w)
        except (ValueError, np.linalg.LinAlgError) as e:  # no stabilising Riccati solution
            out.error = f"input weight {w:g}: {_reason(e)}"
            continue
        ms = multipliers(exact, exact_closed_loop(exact, lqr), lqr.weights.states)
        out.search_radius[w] = abs(ms[0].mu)
        if w == input_weight:
            out.spectral_radius_design = lqr.spectral_radius
            out.multipliers = ms
            out.spectral_radius_exact = abs(ms[0].mu)
        try:
            checks[w] = fly_check(insect, design, w, start, duration)
        except ValueError as e:  # e.g. ClosedLoop.fly on a divergence in the first wingbeat
            out.error = f"input weight {w:g}, flight: {_reason(e)}"
    out.flight = checks.get(input_weight)
    out.search = [checks[w] for w in sorted(checks) if w in weights]
    return out


def study_preset(name: str, input_weight: float = STUDY_WEIGHT, weights=WEIGHT_GRID,
                 start: dict = STABILITY_START, duration: float = STABILITY_DURATION,
                 steps_per_beat: int = 40, kinds=DESIGNS) -> PresetResult:
    """Both design models of one preset, their LQRs on the exact map and in flight."""
    t0 = time.perf_counter()
    out = PresetResult(insect=name)
    try:
        insect = vs.Insect.preset(name)
        out.frequency_hz = insect.kinematics.frequency
        exact = design_model(insect, (), kind="wingbeat", steps_per_beat=steps_per_beat)
    except Exception as e:  # noqa: BLE001 - any failure to design is the row's reason
        out.error = _reason(e)
        out.wall_s = time.perf_counter() - t0
        return out
    out.open_loop = open_loop_multipliers(exact)
    for kind in kinds:
        try:
            design = exact if kind == "wingbeat" else averaged_design(exact)
        except Exception as e:  # noqa: BLE001 - as above, for this design only
            out.designs[kind] = DesignResult(kind=kind, input_weight=input_weight,
                                             error=_reason(e))
            continue
        if kind == "averaged":
            out.averaged_open_loop = averaged_multipliers(design)
        out.designs[kind] = study_design(insect, exact, design, input_weight, weights,
                                         start, duration)
    out.wall_s = time.perf_counter() - t0
    return out


# --- LQR against MPC ------------------------------------------------------------------------

DEMO_WEIGHT = 3.0
DEMO_START = {"roll": math.radians(15), "pitch": math.radians(15), "x": 5e-3}
DEMO_DURATION = 2.0  # s: long enough that the largest starts that recover have recovered
START_STEPS_DEG = (5, 10, 15, 20, 25, 30, 35, 40, 45, 50, 55, 60)


@dataclass
class StartScan:
    """Flights from roll = pitch = a (a in START_STEPS_DEG) plus the demonstration's x offset."""

    controller: str
    feedback: str
    angles_deg: list[float]
    checks: list[FlightCheck | str]  # a string where the flight raised (e.g. an MPC failure)

    def largest(self, attitude_only: bool = True) -> float | None:
        """The largest angle up to which every start recovered (inside the torque limit or
        not): its attitude, or attitude and velocity (FlightCheck.recovered)."""
        best = None
        for a, c in zip(self.angles_deg, self.checks, strict=True):
            ok = isinstance(c, FlightCheck) and (
                c.attitude_recovered if attitude_only else c.recovered)
            if not ok:
                break
            best = a
        return best

    def to_dict(self) -> dict:
        return {"controller": self.controller, "feedback": self.feedback,
                "angles_deg": self.angles_deg,
                "checks": [c.to_dict() if isinstance(c, FlightCheck) else c
                           for c in self.checks],
                "largest_attitude_recovered_deg": self.largest(True),
                "largest_recovered_deg": self.largest(False)}


@dataclass
class MPCStudy:
    insect: str
    input_weight: float
    start: dict
    duration_s: float
    demo: dict[str, FlightCheck | str]  # controller -> the flight from DEMO_START, truth
    scans: list[StartScan]
    wall_s: float = 0.0

    def to_dict(self) -> dict:
        return {"insect": self.insect, "input_weight": self.input_weight,
                "start": self.start, "duration_s": self.duration_s,
                "demo": {k: c.to_dict() if isinstance(c, FlightCheck) else c
                         for k, c in self.demo.items()},
                "scans": [s.to_dict() for s in self.scans], "wall_s": self.wall_s}


def _try_flight(insect, design, weight, start, duration, controller, feedback):
    try:
        return fly_check(insect, design, weight, start, duration, controller, feedback)
    except (MPCError, ValueError) as e:  # ValueError: ClosedLoop.fly's first-wingbeat crash
        return _reason(e)


def lqr_vs_mpc(name: str = "blowfly_mfi", input_weight: float = DEMO_WEIGHT,
               start: dict = DEMO_START, duration: float = DEMO_DURATION,
               angles_deg=START_STEPS_DEG, feedbacks=("truth", "onboard"),
               stop_after_failures: int = 2) -> MPCStudy:
    """The LQR and the MPC with the same weights from `start` (truth feedback), then the
    largest roll = pitch start each recovers from (the other start entries kept) with each
    feedback. A scan stops after `stop_after_failures` starts in a row whose attitude did not
    recover."""
    t0 = time.perf_counter()
    insect = vs.Insect.preset(name)
    designs = {"truth": design_model(insect, (), kind="wingbeat")}
    demo = {c: _try_flight(insect, designs["truth"], input_weight, start, duration, c, "truth")
            for c in ("lqr", "mpc")}
    scans = []
    for fb in feedbacks:
        if fb not in designs:
            designs[fb] = design_model(insect, make_sensors(ONBOARD_SENSORS), kind="wingbeat")
        for controller in ("lqr", "mpc"):
            checks, failures = [], 0
            for a in angles_deg:
                s = {**start, "roll": math.radians(a), "pitch": math.radians(a)}
                c = _try_flight(insect, designs[fb], input_weight, s, duration, controller, fb)
                checks.append(c)
                ok = isinstance(c, FlightCheck) and c.attitude_recovered
                failures = 0 if ok else failures + 1
                if failures >= stop_after_failures:
                    break
            scans.append(StartScan(controller, fb, list(angles_deg[:len(checks)]), checks))
    return MPCStudy(insect=name, input_weight=input_weight, start=dict(start),
                    duration_s=duration, demo=demo, scans=scans,
                    wall_s=time.perf_counter() - t0)


# --- tables -----------------------------------------------------------------------------------

def _mu(m: Multiplier) -> str:
    e = m.exponent
    exp = f"{e.real:.3g}" if abs(e.imag) < 1e-9 else f"{e.real:.3g}±{abs(e.imag):.3g}j"
    return f"{abs(m.mu):.4f} ({exp}, {m.dominant}, {m.group[:3]}.)"


def _unstable(ms: list[Multiplier], tol: float = 1e-9) -> list[Multiplier]:
    """Multipliers outside the unit circle, one of each conjugate pair."""
    return [m for m in ms if abs(m.mu) > 1 + tol and m.mu.imag >= 0]


def _flight(c: FlightCheck | str | None) -> str:
    if c is None:
        return "-"
    if isinstance(c, str):
        return c
    rec = (f"recovered in {c.recovery_time_s * 1e3:.0f} ms (attitude "
           f"{c.attitude_recovery_time_s * 1e3:.0f} ms)" if c.recovered else
           "diverged" if c.diverged else
           f"not recovered ({c.final_attitude_error_deg:.1f} deg at the end)")
    sat = "" if c.inside_limit else f", saturated {c.saturated_time_s * 1e3:.1f} ms"
    return (f"{rec}, peak {c.peak_torque_commanded_Nm * 1e6:.3g}/"
            f"{c.torque_limit_Nm * 1e6:.3g} uN m{sat}")


def format_stability(results: list[PresetResult]) -> str:
    w = results[0].designs.get("wingbeat", DesignResult("wingbeat", STUDY_WEIGHT)).input_weight \
        if results and results[0].designs else STUDY_WEIGHT
    lines = ["Open-loop multipliers outside the unit circle: |mu| (log(mu)/T in 1/s, dominant "
             "body state, lateral or longitudinal); the rest are inside or 1 (position, yaw)",
             "", "| preset | f (Hz) | exact one-wingbeat map | averaged design's body block |",
             "|---|---|---|---|"]
    for r in results:
        if r.error:
            lines.append(f"| {r.insect} | - | cannot be designed: {r.error} | - |")
            continue
        lines.append(f"| {r.insect} | {r.frequency_hz:g} | "
                     + "; ".join(_mu(m) for m in _unstable(r.open_loop)) + " | "
                     + "; ".join(_mu(m) for m in _unstable(r.averaged_open_loop)) + " |")
    lines += ["", f"LQR (position feedback, input weight {w:g}) on each design model, closed "
              "loop on the exact one-wingbeat map; truth-feedback flight of the full model, "
              "5 deg roll + 5 deg pitch, 0.5 s", "",
              "| preset | design | radius on design | radius on exact map | largest exact "
              "multiplier | flight | linear prediction |", "|---|---|---|---|---|---|---|"]
    for r in results:
        for kind, d in r.designs.items():
            if d.error and d.spectral_radius_exact is None:
                lines.append(f"| {r.insect} | {kind} | - | - | - | {d.error} | - |")
                continue
            verdict = {True: "confirmed", False: "refuted", None: "-"}[d.prediction_confirmed]
            lines.append(
                f"| {r.insect} | {kind} | {d.spectral_radius_design:.4f} | "
                f"{d.spectral_radius_exact:.4f} {'stable' if d.stable else 'UNSTABLE'} | "
                f"{_mu(d.multipliers[0])} | {_flight(d.flight)} | {verdict} |")
    weights = sorted({c.input_weight for r in results for d in r.designs.values()
                      for c in d.search})
    lines += ["", "Input weight search: truth-feedback flight, 5 + 5 deg, 0.5 s; R = recovered, "
              "peak commanded torque / limit (%), spectral radius on the exact map; "
              "* = recovered inside the limit", "",
              "| preset | design | " + " | ".join(f"w = {x:g}" for x in weights)
              + " | smallest inside |", "|---|---|" + "---|" * (len(weights) + 1)]
    for r in results:
        for kind, d in r.designs.items():
            by_w = {c.input_weight: c for c in d.search}
            cells = []
            for x in weights:
                c = by_w.get(x)
                cells.append("-" if c is None else
                             f"{'*' if c.good else ''}{'R' if c.recovered else 'fail'} "
                             f"{100 * c.peak_torque_commanded_Nm / c.torque_limit_Nm:.0f} %, "
                             f"{d.search_radius[x]:.3f}")
            sw = d.smallest_weight_inside
            lines.append(f"| {r.insect} | {kind} | " + " | ".join(cells)
                         + f" | {'none' if sw is None else f'{sw:g}'} |")
    return "\n".join(lines)


def _largest(angle, grid_end) -> str:
    """">= the grid's end" where every start of the grid recovered."""
    return "none" if angle is None else f">= {angle}" if angle == grid_end else f"{angle}"


def format_mpc(m: MPCStudy) -> str:
    start = ", ".join(f"{k} {math.degrees(v):g} deg" if k in ("roll", "pitch", "yaw") else
                      f"{k} {v * 1e3:g} mm" for k, v in m.start.items())
    lines = [f"{m.insect}: LQR against MPC, input weight {m.input_weight:g}, {m.duration_s:g} s, "
             f"design on the one-wingbeat map", "", f"from {start}, truth feedback:"]
    lines += [f"- {k.upper()}: {_flight(c)}" for k, c in m.demo.items()]
    lines += ["", "largest roll = pitch start recovered (other start entries as above); per "
              "start: R = attitude and velocity recovered, A = attitude only, fail = neither; "
              "attitude recovery time, peak commanded torque", "",
              "| feedback | controller | largest, attitude (deg) | largest, attitude + velocity "
              "(deg) | flights |", "|---|---|---|---|---|"]
    for s in m.scans:
        cells = "; ".join(
            f"{a:g}: " + (c if isinstance(c, str) else
                          ("R" if c.recovered else "A" if c.attitude_recovered else "fail")
                          + (f" {c.attitude_recovery_time_s * 1e3:.0f} ms"
                             if c.attitude_recovered else "")
                          + f" {c.peak_torque_commanded_Nm * 1e6:.1f} uN m")
            for a, c in zip(s.angles_deg, s.checks, strict=True))
        end = s.angles_deg[-1] if len(s.angles_deg) == len(START_STEPS_DEG) else None
        lines.append(f"| {s.feedback} | {s.controller} | {_largest(s.largest(True), end)} | "
                     f"{_largest(s.largest(False), end)} | {cells} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default=",".join(PRESETS))
    ap.add_argument("--input-weight", type=float, default=STUDY_WEIGHT)
    ap.add_argument("--skip-stability", action="store_true")
    ap.add_argument("--skip-mpc", action="store_true")
    ap.add_argument("--feedbacks", default="truth,onboard")
    ap.add_argument("--json", metavar="FILE", help="also write every number to FILE")
    args = ap.parse_args(argv)
    out = {}
    if not args.skip_stability:
        results = []
        for name in [p.strip() for p in args.presets.split(",") if p.strip()]:
            results.append(study_preset(name, input_weight=args.input_weight))
            print(f"{name}: {results[-1].wall_s:.0f} s", file=sys.stderr)
        print(format_stability(results))
        out["stability"] = [r.to_dict() for r in results]
    if not args.skip_mpc:
        m = lqr_vs_mpc(feedbacks=tuple(args.feedbacks.split(",")))
        print()
        print(format_mpc(m))
        out["lqr_vs_mpc"] = m.to_dict()
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1, default=str)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
