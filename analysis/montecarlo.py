"""Closed-loop Monte Carlo (`vifs montecarlo`): N flights of `vifs fly`'s hover-recovery scenario,
each with its own random start, gust, sensor noise and model mismatch, run as a Study
(analysis.study), and what they add up to.

The draws (made when the study is made, from one child SeedSequence per run, and written into the
table as the run's inputs, so the table says what each run met):
- start: each state named in `start_spread` uniform in +-its value (deg, mm, cm/s, rad/s as
  `vifs fly --start`), the others at hover;
- gust: a "1 - cosine" gust (vifs_sym.environment.DiscreteGust: its numbers are parameters of the
  compiled plant, so no run compiles) of peak speed uniform in [0, gust_speed] m/s, horizontal
  direction uniform on the circle, start uniform in [0.05, 0.3] s, lasting 50 ms;
- mismatch: each of mass and inertia uniform in +-its relative change (parameters of the
  compiled plant too; a thorax mismatch would compile a plant per run and is not drawn);
- noise: the sensor noise (onboard sensors, motion capture) of the run's seed, at noise_scale.
Each run is flown by every controller asked for, on the same draws (paired runs).

A run succeeds where it recovered (analysis.closed_loop: attitude within 2 deg and body velocity
within 2 cm/s of the hover orbit from some wingbeat to the end) and did not diverge. Per
controller: the success rate with its 95 % Wilson score interval, and the distributions
(median, 90th percentile, largest) of the recovery time, the peak commanded torque over the
limit and the position RMS error; the worst runs (failures first, then the longest recoveries)
are saved as replay files for `vifs fly --replay`.
"""

from __future__ import annotations

import json
import math

import numpy as np

from .closed_loop import START_UNITS
from .study import Study, task_seeds

DEFAULT_START_SPREAD = {"roll": 15.0, "pitch": 15.0, "x": 5.0, "y": 5.0, "z": 5.0}
# inertia only by default: with onboard feedback (no position sensed, no integral action) a
# heavier vehicle settles into a steady sink faster than the recovery's 2 cm/s
DEFAULT_MISMATCH_SPREAD = {"inertia": 0.1}
GUST_START = (0.05, 0.3)  # s
GUST_DURATION = 0.05  # s
OUTPUTS = ["success", "recovered", "diverged", "recovery_time_s", "peak_torque_to_limit",
           "saturated_time_s", "position_rms_m", "attitude_rms_deg", "peak_attitude_error_deg",
           "final_position_error_m"]
REPLAY_FORMAT = "vifs-replay-1"


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (95 % by default)."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (max(0.0, centre - half), min(1.0, centre + half))


def draw(rng: np.random.Generator, start_spread: dict, gust_speed: float,
         mismatch_spread: dict) -> dict:
    """One run's disturbances (module docstring), in the units of `vifs fly`'s options."""
    out = {f"start_{k}": float(rng.uniform(-a, a)) for k, a in start_spread.items()}
    speed = float(rng.uniform(0.0, gust_speed)) if gust_speed > 0 else 0.0
    heading = float(rng.uniform(0.0, 2 * math.pi))
    out.update({"gust_speed_m_s": speed, "gust_heading_deg": math.degrees(heading),
                "gust_start_s": float(rng.uniform(*GUST_START))})
    out.update({f"mismatch_{k}": float(rng.uniform(-a, a)) for k, a in mismatch_spread.items()})
    return out


def make_montecarlo(species: str, sets: list, runs: int, controllers: list[str],
                    feedback: str = "onboard", duration: float = 1.0, seed: int = 0,
                    start_spread: dict | None = None, gust_speed: float = 0.3,
                    mismatch_spread: dict | None = None, noise_scale: float = 1.0) -> Study:
    start_spread = dict(DEFAULT_START_SPREAD if start_spread is None else start_spread)
    mismatch_spread = dict(DEFAULT_MISMATCH_SPREAD if mismatch_spread is None
                           else mismatch_spread)
    seeds = task_seeds(seed, runs)
    tasks = []
    for run, s in enumerate(seeds):
        d = draw(np.random.default_rng(s), start_spread, gust_speed, mismatch_spread)
        for c in controllers:
            tasks.append({"task": len(tasks), "run": run, "controller": c, "seed": s, **d})
    inputs = [k for k in tasks[0] if k != "task"] if tasks else []
    describe = {"runs": runs, "controllers": controllers, "seed": seed,
                "distributions": {
                    "start": {k: f"uniform +-{a:g} {START_UNITS[k][1]}"
                              for k, a in start_spread.items()},
                    "gust": (f"peak speed uniform in [0, {gust_speed:g}] m/s, horizontal "
                             f"direction uniform, start uniform in [{GUST_START[0]:g}, "
                             f"{GUST_START[1]:g}] s, {GUST_DURATION * 1e3:g} ms long"),
                    "mismatch": {k: f"uniform +-{a:g} (relative)"
                                 for k, a in mismatch_spread.items()},
                    "noise": f"the sensors' noise of the run's seed, scale {noise_scale:g}"}}
    setup = {"species": species, "sets": [list(s) for s in sets], "feedback": feedback,
             "duration_s": duration, "noise_scale": noise_scale}
    return Study(kind="montecarlo", evaluate="analysis.montecarlo:evaluate", setup=setup,
                 tasks=tasks, inputs=inputs, outputs=list(OUTPUTS), describe=describe)


def scenario_of(task: dict, setup: dict):
    """The run's analysis.closed_loop.Scenario (SI)."""
    from vifs_sym.environment import DiscreteGust

    from .closed_loop import Scenario

    start = {k[6:]: v * START_UNITS[k[6:]][0] for k, v in task.items()
             if k.startswith("start_")}
    gust = None
    if task.get("gust_speed_m_s", 0.0) > 0:
        h = math.radians(task["gust_heading_deg"])
        gust = DiscreteGust(speed=task["gust_speed_m_s"], direction=(math.cos(h), math.sin(h),
                                                                     0.0),
                            start=task["gust_start_s"], duration=GUST_DURATION)
    mismatch = {k[9:]: v for k, v in task.items() if k.startswith("mismatch_") and v}
    return Scenario(controller=task["controller"], feedback=setup["feedback"],
                    duration=setup["duration_s"], start=start, gust=gust, mismatch=mismatch,
                    seed=int(task["seed"]), noise_scale=setup["noise_scale"])


_BUILT: dict = {}  # (species, sets, repr of the structure) -> loop, per worker process


def _built(species: str, sets: list, structure):
    """A loop of this vehicle and scenario structure (Scenario.structure), compiled end to
    end where its controller is (analysis.compiled_loop.flight_runner), built once per worker
    process (its design a memo of the cache: made once, loaded by every later worker): the
    runs rerun it with their own numbers (ClosedLoop.rerun)."""
    import vifs_sym as vs

    from .closed_loop import ClosedLoop
    from .compiled_loop import flight_runner

    key = (species, json.dumps(sets), repr(structure))
    if key not in _BUILT:
        ins = vs.Insect.load(species).replace_many([tuple(s) for s in sets],
                                                   where=f"{species} with --set")
        _BUILT[key] = flight_runner(ClosedLoop(ins, structure))
    return _BUILT[key]


def fly_run(task: dict, setup: dict):
    """The run's FlightResult, flown as `vifs fly` flies it (the LQR's loop compiled end to
    end, the MPC's QP from Python between compiled wingbeats), by a loop of its structure
    built once per worker (the same numbers as a loop built for the run: tests/test_study.py)."""
    sc = scenario_of(task, setup)
    return _built(setup["species"], setup["sets"], sc.structure()).rerun(sc).fly()


def evaluate(task: dict, setup: dict) -> dict:
    """One run (a worker flies it): what the table keeps of it."""
    r = fly_run(task, setup)
    s = r.summary
    lg = r.log
    body = r.design.index(["x", "y", "z"])
    att = r.design.index(["roll", "pitch"])
    dev = lg.truth
    return {"success": bool(s["recovered"] and not s["diverged"]),
            "recovered": bool(s["recovered"]), "diverged": r.diverged,
            "recovery_time_s": s["recovery_time_s"],
            "peak_torque_to_limit": s["peak_torque_commanded_Nm"] / s["torque_limit_Nm"],
            "saturated_time_s": s["saturated_time_s"],
            "position_rms_m": float(np.sqrt(np.mean(np.sum(dev[:, body] ** 2, axis=1)))),
            "attitude_rms_deg": float(np.degrees(np.sqrt(np.mean(np.sum(dev[:, att] ** 2,
                                                                        axis=1))))),
            "peak_attitude_error_deg": s["peak_attitude_error_deg"],
            "final_position_error_m": s["final_position_error_m"]}


def _quantiles(values) -> dict:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], float)
    if not v.size:
        return {"n": 0, "median": None, "p90": None, "max": None}
    return {"n": int(v.size), "median": float(np.median(v)), "p90": float(np.percentile(v, 90)),
            "max": float(v.max())}


def summarize(rows: list[dict]) -> dict:
    """Per controller: runs, successes, the success rate and its Wilson interval, failed
    evaluations, and the distributions of the module docstring."""
    out = {}
    for c in sorted({r["controller"] for r in rows}):
        mine = [r for r in rows if r["controller"] == c]
        ok = [r for r in mine if r["status"] == "ok"]
        n_success = sum(bool(r["success"]) for r in ok)
        lo, hi = wilson_interval(n_success, len(ok))
        out[c] = {"runs": len(mine), "evaluated": len(ok),
                  "failed_evaluations": len(mine) - len(ok), "successes": n_success,
                  "success_rate": n_success / len(ok) if ok else None,
                  "success_rate_95ci": [lo, hi],
                  "recovery_time_s": _quantiles(r["recovery_time_s"] for r in ok),
                  "peak_torque_to_limit": _quantiles(r["peak_torque_to_limit"] for r in ok),
                  "position_rms_m": _quantiles(r["position_rms_m"] for r in ok)}
    return out


def worst(rows: list[dict], controller: str, k: int) -> list[dict]:
    """The k worst runs of a controller: failed evaluations and failures first (largest peak
    attitude error first), then the longest recoveries."""
    mine = [r for r in rows if r["controller"] == controller]

    def badness(r):
        if r["status"] != "ok":
            return (0, 0.0)
        if not r["success"]:
            return (1, -(r["peak_attitude_error_deg"] or 0.0))
        return (2, -(r["recovery_time_s"] or 0.0))

    return sorted(mine, key=badness)[:k]


def replay_record(task: dict, setup: dict) -> dict:
    """What `vifs fly --replay` needs to fly a run again, exactly."""
    return {"format": REPLAY_FORMAT, "species": setup["species"], "set": setup["sets"],
            "setup": setup, "task": {k: v for k, v in task.items()
                                     if k not in ("status", "error", "wall_s", *OUTPUTS)}}


def format_summary(summary: dict) -> str:
    lines = []
    for c, s in summary.items():
        lo, hi = s["success_rate_95ci"]
        rate = "n/a" if s["success_rate"] is None else f"{100 * s['success_rate']:.1f} %"
        lines.append(f"{c.upper():5} {s['successes']}/{s['evaluated']} recovered: {rate} "
                     f"(95 % CI {100 * lo:.1f}-{100 * hi:.1f} %)"
                     + (f", {s['failed_evaluations']} evaluations failed"
                        if s["failed_evaluations"] else ""))
        for key, label, scale, fmt, unit in (
                ("recovery_time_s", "recovery time", 1e3, "8.0f", "ms (of the recovered)"),
                ("peak_torque_to_limit", "peak torque / limit", 1, "8.3f", ""),
                ("position_rms_m", "position RMS", 1e3, "8.1f", "mm")):
            q = s[key]
            if q["n"]:
                lines.append(f"      {label:20} median {q['median'] * scale:{fmt}}  p90 "
                             f"{q['p90'] * scale:{fmt}}  max {q['max'] * scale:{fmt}} {unit}")
    return "\n".join(lines)
