"""Benchmark: one second of closed-loop hover, each controller against the open-loop plant.

    python benchmarks/closed_loop.py [--seconds 1.0] [--feedback truth,onboard] [--chunk 10]
                                     [--rounds 5] [--species blowfly_mfi] [--json]

What it runs, in one process and one thread, for each feedback ("truth": the simulated state;
"onboard": ocelli, compass, halteres and optic flow through the Kalman filter):

  open loop     Simulator.run of the loop's own plant (the commanded model with those sensors)
                from the hover orbit with the orbit's command held: the plant's compute alone,
                the baseline every ratio is taken against
  LQR, Python   analysis.closed_loop.ClosedLoop.fly with the LQR (NumPy between wingbeats)
  LQR, compiled analysis.compiled_loop.CompiledLoop.fly: the same loop compiled end to end
  MPC           ClosedLoop.fly with the linear MPC (OSQP's update/solve from Python)

over the same --seconds of flight from the scenario's default start (5 + 5 deg of roll and
pitch, which both controllers recover). Each run is timed from outside (the whole fly() call,
the summary included). Then, per wingbeat, where the time goes:

  Python loops  the plant (Simulator.step with the divergence check, replayed on the run's
                states and commands), the filter (KalmanFilter.update replayed on the run's
                readings; its extended prediction, the nominal vehicle's wingbeat from each
                estimate, ClosedLoop.predict, separately), the command's clipping
                (DesignModel.feasible_command replayed), the controller (the loop's own
                per-wingbeat timing; for the MPC also OSQP's update + solve alone), and the
                rest of the loop (reading the wingbeat means, noise, logging) as what is left
  compiled loop the plant's compiled wingbeat alone and the compiled chunks (plant + readings +
                filter, its predicted wingbeat included, + LQR + logs in C), each through
                buffers bound once and along the run's own states, and what fly() adds around
                the chunks (noise draw, binding, divergence check, the log); the plant's
                compute on the orbit too, since its cost depends on the state (libm's sin,
                cos ... cost more for some arguments)

  NMPC          ClosedLoop.fly with ocp.nmpc.NonlinearMPC (5-wingbeat horizon, HPIPM), for each
                prediction model: the exact one-wingbeat map with exact Jacobians at the first
                node only (the closed loop's default) and at all 5, and the averaged model's
                sensitivities on the exact map's values; per wingbeat the whole step (median,
                99th percentile), its feedback phase (from the estimate to the command: the
                first node's map and Jacobians at the estimate, the QP, the exact torque check)
                and its parts, from the controller's own timing, each loop's best of --rounds
                flights, flown in the same interleaved rounds as the LQR and linear MPC loops
                again, whose steps the ratios take (--skip-nmpc leaves it out); the load
                average over those rounds, and the step's and feedback phase's CPU time (the
                thread's: the wall time less the spells a loaded machine ran others)

The runs and the parts are timed in the same rounds, best of --rounds, each taking its turn in
every round, so that a slow spell of the shared machine hits all of them alike and the ratios
and shares compare times from the same spells.

Aims (reached >= or <= aim): the compiled LQR loop at least 50 % of the open-loop speed; the
MPC's solve under 0.2 ms at the median; the MPC loop faster than real time by 20x.

How long: designing the loops takes ~5-15 s (truth) and ~10-60 s (onboard: the Jacobian
through the optic flow sensor), depending on the machine's load; compiling the compiled loops
1-5 s the first time (cached after); the timed rounds ~3 s per round at 1 s of flight. About
40 s in all on a quiet machine, 2-3 minutes on a busy one.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # single-threaded timing; must precede the NumPy import

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402

import vifs_sym as vs  # noqa: E402
from analysis.closed_loop import ClosedLoop, Scenario  # noqa: E402
from analysis.compiled_loop import CompiledLoop  # noqa: E402
from vifs_sym import integrators  # noqa: E402
from vifs_sym.integrators import bind_buffer  # noqa: E402

FEEDBACKS = ("truth", "onboard")
# (aim, sense): reached >= aim, or reached <= aim
AIMS = {"lqr_compiled_vs_open_loop": (0.5, ">="), "mpc_solve_median_ms": (0.2, "<="),
        "mpc_real_time_factor": (20.0, ">=")}
LOOPS = ("open_loop", "lqr_python", "lqr_compiled", "mpc")


def log(*a):
    print(*a, file=sys.stderr, flush=True)


def interleaved_best(calls: dict, rounds: int) -> tuple[dict, dict]:
    """(best wall time per callable, the result of that best call), the callables taking
    turns each round."""
    best, result = dict.fromkeys(calls, float("inf")), {}
    for _ in range(rounds):
        for k, fn in calls.items():
            t0 = time.perf_counter()
            out = fn()
            wall = time.perf_counter() - t0
            if wall < best[k]:
                best[k], result[k] = wall, out
    return best, result


def bound_compute(fn: ca.Function, args: list[np.ndarray]):
    """fn's evaluation through a FunctionBuffer bound once to these inputs (the least a call
    from Python costs), as a callable that keeps the buffer alive."""
    args = [np.ascontiguousarray(a, dtype=float).reshape(-1) for a in args]
    results = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
    buf, evaluate = bind_buffer(fn, args, results)

    def compute():  # evaluate needs the buffer alive
        buf.bound_arrays  # noqa: B018
        evaluate()
    return compute


def repeated(fn, n: int):
    def calls():
        for _ in range(n):
            fn()
    return calls


def python_loop_parts(loop: ClosedLoop, result) -> dict:
    """The Python loop's parts as callables over a whole run, replayed on the run's own
    states, commands and readings: the plant (Simulator.step, checked), the filter
    (KalmanFilter.update), the command's clipping (DesignModel.feasible_command)."""
    d, plant, sim, kf = loop.design, loop.plant, loop.simulator, loop.filter
    lg, T = result.log, d.period
    z_prev = np.vstack([d.z_orbit, lg.z[:-1]])
    inputs = [(lg.x[k], plant.command(lg.z[k], z_prev[k], k * T), k * T)
              for k in range(len(lg.v))]

    def plant_steps():
        for x, u, t0 in inputs:
            sim.step(x, u, t0=t0, check=True)

    def clipping():
        for v in lg.v:
            d.feasible_command(v)

    parts = {"plant_step": plant_steps, "clipping": clipping}
    if kf is not None:
        def filter_updates():  # correction and linear prediction
            kf.reset()
            for y, v in zip(lg.readings, lg.v, strict=True):
                kf.update(y, v)
        parts["filter"] = filter_updates
        if loop.predictor is not None:  # the extended prediction: the nominal wingbeat
            def predictions():
                for (_, u, t0), s, v in zip(inputs, lg.estimate, lg.v, strict=True):
                    loop.predict(s, v, u, t0)
            parts["prediction"] = predictions
    return parts


def compiled_loop_parts(cl: CompiledLoop, result) -> dict:
    """Callables over the compiled run `result`, each through buffers bound once (no Python
    between the calls but the call): the plant's compiled wingbeat on the orbit (the open
    loop's), the same along the run (each wingbeat from the run's own state and command: the
    plant's cost depends on the state through libm), and the compiled chunks along the run
    (plant + readings + filter + LQR + logs, from the run's own chunk starts and noise)."""
    loop = cl.loop
    d, plant, sim, kf, sc = loop.design, loop.plant, loop.simulator, loop.filter, loop.scenario
    S, C, T, lg = sim.steps_per_beat, cl.chunk, d.period, result.log
    n = len(lg.v)
    h = 1.0 / (plant.p0[plant.param.index("frequency")] * S)

    def held(u):
        return np.broadcast_to(u, (S, plant.nu))
    orbit = bound_compute(sim.beat, [d.x_orbit, held(plant.command(d.z_orbit)), plant.p0,
                                     [0.0], [h]])
    z_prev = np.vstack([d.z_orbit, lg.z[:-1]])
    beats = [bound_compute(sim.beat, [lg.x[k], held(plant.command(lg.z[k], z_prev[k], k * T)),
                                      plant.p0, [k * T], [h]]) for k in range(n)]
    n_chunks = -(-n // C)
    noise = np.zeros((n_chunks * C, cl.n_read))
    if kf is not None:  # CompiledLoop.fly's draws
        rng = np.random.default_rng(sc.seed)
        for k in range(n):
            noise[k] = sc.noise_scale * kf.measurement.std * rng.standard_normal(cl.n_read)
    v_prev = np.vstack([np.zeros(len(d.axes)), lg.v[:-1]])
    chunks = []
    for j in range(n_chunks):
        k = j * C
        start = [lg.x[k], v_prev[k], z_prev[k]]
        if kf is not None:
            start.append(lg.estimate[k, d.index(kf.states)])
        if loop.controller.integral:  # the position sum at the chunk's start
            start.append(lg.estimate[:k, d.index(["x", "y", "z"])].sum(axis=0) if k else
                         np.zeros(3))
        mapped = [np.arange(k, k + C) * T]
        if kf is not None:  # CompiledLoop.fly's noise and per-wingbeat gains
            mapped += [noise[k:k + C], np.array([kf.gain(i).ravel(order="F")
                                                 for i in range(k, k + C)])]
        chunks.append(bound_compute(cl.function, [*start, *mapped, cl.pack_constants()]))

    def along(fns):
        def calls():
            for fn in fns:
                fn()
        return calls
    return {"plant_on_orbit": repeated(orbit, n), "plant_along_run": along(beats),
            "chunks_along_run": along(chunks)}


def _median_ms(t: np.ndarray) -> float | None:
    return float(np.median(t)) * 1e3 if t.size else None


def relative_difference(a: np.ndarray, b: np.ndarray) -> float:
    """max over columns of |a - b| / (the column's largest |b|)."""
    scale = np.abs(b).max(axis=0)
    return float((np.abs(a - b).max(axis=0) / np.where(scale > 0, scale, 1.0)).max())


def bench_feedback(ins, feedback: str, args) -> dict:
    log(f"[{feedback}] designing the LQR and MPC loops ...")
    t0 = time.perf_counter()
    lqr = ClosedLoop(ins, Scenario(controller="lqr", feedback=feedback, duration=args.seconds,
                                   steps_per_beat=args.steps_per_beat))
    t_design = time.perf_counter() - t0
    t0 = time.perf_counter()
    mpc = ClosedLoop(ins, Scenario(controller="mpc", feedback=feedback, duration=args.seconds,
                                   steps_per_beat=args.steps_per_beat), design=lqr.design)
    t_mpc = time.perf_counter() - t0
    log(f"[{feedback}] building and compiling the compiled loop (chunks of {args.chunk}) ...")
    cache = integrators.cache_dir()
    before = set(cache.glob("*.so"))
    t0 = time.perf_counter()
    cl = CompiledLoop(lqr, chunk=args.chunk)
    t_compiled = time.perf_counter() - t0
    fresh = bool(set(cache.glob("*.so")) - before)

    d, plant, sim = lqr.design, lqr.plant, lqr.simulator
    f = ins.kinematics.frequency
    n = max(1, int(round(args.seconds * f)))
    simulated = n / f
    u_orbit = plant.command(d.z_orbit)
    runs = {"open_loop": lambda: sim.run(n, x0=d.x_orbit, u=u_orbit, check=False),
            "lqr_python": lqr.fly, "lqr_compiled": cl.fly, "mpc": mpc.fly}
    first = {k: fn() for k, fn in runs.items()}  # page faults, caches; the replays' inputs
    parts = {**{f"lqr_python/{k}": fn for k, fn in python_loop_parts(lqr, first["lqr_python"])
                .items()},
             **{f"mpc/{k}": fn for k, fn in python_loop_parts(mpc, first["mpc"]).items()},
             **{f"lqr_compiled/{k}": fn
                for k, fn in compiled_loop_parts(cl, first["lqr_compiled"]).items()}}
    log(f"[{feedback}] timing {args.seconds:g} s of flight and the loops' parts, best of "
        f"{args.rounds} interleaved rounds ...")
    # everything in the same rounds, so that the shares and ratios come from the same spells
    wall, last = interleaved_best({**runs, **parts}, args.rounds)
    open_run = last["open_loop"]
    # at the wingbeat boundaries, where the orbit's state is x_orbit (it ripples within one)
    boundaries = open_run.x[::args.steps_per_beat] - d.x_orbit
    drift = np.degrees(np.abs(plant.state.get(boundaries, "attitude")).max())

    costs = {k: {"fly": wall[k] / n} for k in ("lqr_python", "lqr_compiled", "mpc")}
    costs["open_loop"] = {"run": wall["open_loop"] / n}
    for key in parts:
        loop_name, part = key.split("/")
        costs[loop_name][part] = wall[key] / n
    for k in ("lqr_python", "mpc"):  # as the loop measured it, in its best round
        costs[k]["controller"] = float(np.mean(last[k].log.controller_time))
    mpc_solves = [s["wall_s"] for s in last["mpc"].log.solver]
    costs["mpc"]["osqp_update_solve"] = float(np.sum(mpc_solves)) / n

    stats = last["mpc"].log.solver
    solve = np.array([s["wall_s"] for s in stats])
    iterations = np.array([s["iterations"] for s in stats])
    active = np.array([s["active"] for s in stats], dtype=bool)
    step = last["mpc"].log.controller_time
    py, cc = last["lqr_python"], last["lqr_compiled"]
    return {
        "_loops": {"lqr": lqr, "mpc": mpc},  # for the NMPC's (taken out before printing)
        "feedback": feedback, "wingbeats": n, "simulated_s": simulated,
        "states": plant.nx, "design_states": len(d.states),
        "filter_states": None if lqr.filter is None else len(lqr.filter.states),
        "build_s": {"design_and_lqr_loop": t_design, "mpc_loop_on_that_design": t_mpc,
                    "compiled_loop": t_compiled,
                    "compiled_loop_library": "compiled now" if fresh else "from the cache"},
        "wall_s": {k: wall[k] for k in LOOPS},
        "per_wingbeat_us": {k: wall[k] / n * 1e6 for k in LOOPS},
        "real_time_factor": {k: simulated / wall[k] for k in LOOPS},
        "speed_vs_open_loop": {k: wall["open_loop"] / wall[k] for k in LOOPS},
        "open_loop_attitude_drift_deg": float(drift),
        "mpc": {"solve_median_ms": float(np.median(solve)) * 1e3,
                "solve_p99_ms": float(np.percentile(solve, 99)) * 1e3,
                "step_median_ms": float(np.median(step)) * 1e3,
                "step_p99_ms": float(np.percentile(step, 99)) * 1e3,
                "iterations_median": float(np.median(iterations)),
                "constraint_active_share": float(np.mean(active)),
                "iterations_max": int(iterations.max()),
                "solves_over_100_iterations": int(np.sum(iterations > 100)),
                "their_share_of_solve_time": float(solve[iterations > 100].sum() / solve.sum()),
                "solve_median_ms_active": _median_ms(solve[active]),
                "solve_median_ms_inactive": _median_ms(solve[~active]),
                "wingbeat_ms": 1e3 / f, "solves": len(stats)},
        "costs_us": {k: {p: t * 1e6 for p, t in v.items()} for k, v in costs.items()},
        "recovery_time_s": {k: last[k].summary["recovery_time_s"]
                            for k in ("lqr_python", "lqr_compiled", "mpc")},
        "compiled_vs_python_max_relative_difference": {
            "x": relative_difference(cc.log.x, py.log.x),
            "v": relative_difference(cc.log.v, py.log.v)},
    }


NMPC_VARIANTS = {"wingbeat, Jacobians at node 0": {"nmpc_prediction": "wingbeat",
                                                  "nmpc_jacobian_nodes": 1},
                 "wingbeat, Jacobians at all 5": {"nmpc_prediction": "wingbeat",
                                                  "nmpc_jacobian_nodes": None},
                 "averaged (corrected)": {"nmpc_prediction": "averaged"}}


def _step_figures(times: np.ndarray) -> dict:
    return {"median_ms": float(np.median(times)) * 1e3,
            "p99_ms": float(np.percentile(times, 99)) * 1e3}


def bench_nmpc(ins, feedback: str, args, loops: dict) -> dict:
    """Per-wingbeat NMPC time for each prediction model against the LQR's and the linear
    MPC's steps, all flown in the same interleaved rounds (each loop's best of args.rounds
    flights by median step), on the loops' design: the ratios compare steps timed in the
    same spells of the shared machine. The NMPC's step is its whole real-time iteration (the
    loop's own timing); its feedback phase, the part from the estimate to the command (the
    first node's map and Jacobians at the estimate, its torque rows, the QP, the exact torque
    check), and its preparation (the rest, none of it from the estimate) from its stats."""
    design = loops["lqr"].design
    flights = {"lqr": loops["lqr"], "mpc": loops["mpc"]}
    for label, opts in NMPC_VARIANTS.items():
        flights[label] = ClosedLoop(ins, Scenario(controller="nmpc", feedback=feedback,
                                                  duration=args.seconds,
                                                  steps_per_beat=args.steps_per_beat, **opts),
                                    design=design)
        flights[label].fly()  # compiles or loads the prediction's libraries, warms the caches
    load = [os.getloadavg()[0]]
    best = {}
    for _ in range(args.rounds):
        for k, loop in flights.items():
            r = loop.fly()
            if k not in best or (np.median(r.log.controller_time)
                                 < np.median(best[k].log.controller_time)):
                best[k] = r
        load.append(os.getloadavg()[0])
    ref = {k: _step_figures(best[k].log.controller_time) for k in ("lqr", "mpc")}
    out = {"load_average_1min": {"min": min(load), "max": max(load)},
           "lqr_step": ref["lqr"], "mpc_step": ref["mpc"], "predictions": {}}
    for label in NMPC_VARIANTS:
        r = best[label]
        st, step = r.log.solver, r.log.controller_time
        fb = _step_figures(np.array([x["feedback_s"] for x in st]))
        warm = np.array([not x["cold"] for x in st])  # the first step rolls out the guess
        q = {"step_median_ms": float(np.median(step)) * 1e3,
             "step_p99_ms": float(np.percentile(step, 99)) * 1e3,
             "step_p99_warm_ms": float(np.percentile(step[warm], 99)) * 1e3,
             "cold_step_ms": float(step[~warm].max(initial=0.0)) * 1e3,
             "feedback_median_ms": fb["median_ms"], "feedback_p99_ms": fb["p99_ms"],
             "preparation_median_ms": float(np.median([x["preparation_s"] for x in st])) * 1e3,
             "cpu_step_median_ms": float(np.median([x["cpu_s"] for x in st])) * 1e3,
             "cpu_feedback_median_ms": float(np.median([x["feedback_cpu_s"] for x in st])) * 1e3,
             "model_median_ms": float(np.median([x["model_s"] for x in st])) * 1e3,
             "qp_median_ms": float(np.median([x["qp_s"] for x in st])) * 1e3,
             "qp_iterations_median": float(np.median([x["iterations"] for x in st])),
             "recovery_time_s": r.summary["recovery_time_s"],
             "peak_torque_uNm": r.summary["peak_torque_commanded_Nm"] * 1e6}
        for k in ("lqr", "mpc"):
            q[f"step_vs_{k}_step"] = q["step_median_ms"] / ref[k]["median_ms"]
        out["predictions"][label] = q
    return out


def run(args) -> dict:
    t_start = time.perf_counter()
    ins = vs.Insect.preset(args.species)
    out = {"setup": {
        "species": ins.name, "seconds": args.seconds, "steps_per_beat": args.steps_per_beat,
        "chunk": args.chunk, "rounds": args.rounds, "start": Scenario().start,
        "cpu": platform.processor() or platform.machine(), "python": platform.python_version(),
        "casadi": ca.__version__, "numpy": np.__version__, "compiler": integrators.compiler(),
        "threads": 1, "load_average_1min_at_start": os.getloadavg()[0]}, "feedback": {}}
    for fb in args.feedback:
        out["feedback"][fb] = bench_feedback(ins, fb, args)
        if not args.skip_nmpc:
            log(f"[{fb}] the NMPC, {len(NMPC_VARIANTS)} prediction models ...")
            out["feedback"][fb]["nmpc"] = bench_nmpc(ins, fb, args,
                                                     out["feedback"][fb].pop("_loops"))
        out["feedback"][fb].pop("_loops", None)
    reached = {}
    for fb, r in out["feedback"].items():
        reached[fb] = {"lqr_compiled_vs_open_loop": r["speed_vs_open_loop"]["lqr_compiled"],
                       "mpc_solve_median_ms": r["mpc"]["solve_median_ms"],
                       "mpc_real_time_factor": r["real_time_factor"]["mpc"]}
    out["aims"] = {fb: {k: {"aim": aim, "sense": sense, "reached": reached[fb][k],
                            "met": reached[fb][k] >= aim if sense == ">=" else
                            reached[fb][k] <= aim}
                        for k, (aim, sense) in AIMS.items()} for fb in reached}
    out["elapsed_s"] = time.perf_counter() - t_start
    out["load_average_1min_at_end"] = os.getloadavg()[0]
    return out


def _ms(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f} ms"


def report(r: dict) -> str:
    s = r["setup"]
    lines = [f"{s['species']}: {s['seconds']:g} s of closed-loop hover from roll and pitch "
             f"{', '.join(f'{np.degrees(v):g}' for v in s['start'].values())} deg, "
             f"{s['steps_per_beat']} RK4 steps a wingbeat, compiled chunks of {s['chunk']} "
             f"wingbeats; best of {s['rounds']} interleaved rounds; one thread; casadi "
             f"{s['casadi']}, numpy {s['numpy']}, {s['compiler']}"]
    labels = {"open_loop": "open loop (baseline)", "lqr_python": "LQR, Python loop",
              "lqr_compiled": "LQR, compiled loop", "mpc": "MPC (OSQP from Python)"}
    for fb, f in r["feedback"].items():
        b, c, m = f["build_s"], f["costs_us"], f["mpc"]
        lines += [
            "",
            f"== feedback {fb}: {f['states']} plant states, {f['wingbeats']} wingbeats; "
            f"filter states {f['filter_states']}",
            f"build: design + LQR loop {b['design_and_lqr_loop']:.1f} s, MPC loop "
            f"{b['mpc_loop_on_that_design']:.1f} s, compiled loop {b['compiled_loop']:.1f} s "
            f"({b['compiled_loop_library']})",
            f"{'':28s}{'wall / run':>11s}{'per beat':>11s}{'real time':>11s}"
            f"{'vs open loop':>14s}"]
        for k, label in labels.items():
            lines.append(f"{label:28s}{f['wall_s'][k]:9.4f} s{f['per_wingbeat_us'][k]:8.0f} us"
                         f"{f['real_time_factor'][k]:10.1f}x{f['speed_vs_open_loop'][k]:13.2f}x")
        lines += [
            f"  (open loop: the orbit's command held; its attitude stays within "
            f"{f['open_loop_attitude_drift_deg']:.2g} deg of the orbit over the run)",
            f"MPC solve (OSQP update + solve) median {m['solve_median_ms']:.3f} ms, 99th "
            f"percentile {m['solve_p99_ms']:.3f} ms of a {m['wingbeat_ms']:.2f} ms wingbeat "
            f"({m['solve_median_ms'] / m['wingbeat_ms']:.1%} at the median); whole step "
            f"median {m['step_median_ms']:.3f} ms, p99 {m['step_p99_ms']:.3f} ms; "
            f"{m['iterations_median']:.0f} iterations at the median, a constraint active in "
            f"{m['constraint_active_share']:.0%} of {m['solves']} solves",
            f"  solves with a constraint active: median {_ms(m['solve_median_ms_active'])}, "
            f"without: {_ms(m['solve_median_ms_inactive'])}; {m['solves_over_100_iterations']} "
            f"solves over 100 iterations (at most {m['iterations_max']}) take "
            f"{m['their_share_of_solve_time']:.0%} of the solve time",
            "where the time goes, per wingbeat:"]
        for k in ("lqr_python", "mpc"):
            p = c[k]
            parts = [("plant step", p["plant_step"])]
            if "filter" in p:
                parts.append(("filter update", p["filter"]))
            if "prediction" in p:
                parts.append(("filter's predicted wingbeat", p["prediction"]))
            parts += [("controller", p["controller"]), ("clipping", p["clipping"])]
            rest = p["fly"] - sum(t for _, t in parts)
            text = ", ".join(f"{name} {t:.0f} us ({t / p['fly']:.0%})" for name, t in parts)
            extra = (f"; of the controller, OSQP {p['osqp_update_solve']:.0f} us"
                     if "osqp_update_solve" in p else "")
            lines.append(f"  {labels[k]}: {p['fly']:.0f} us = {text}, rest of the loop "
                         f"{rest:.0f} us ({rest / p['fly']:.0%}){extra}")
        p = c["lqr_compiled"]
        lines.append(
            f"  {labels['lqr_compiled']}: {p['fly']:.0f} us = the plant's compute along the run "
            f"{p['plant_along_run']:.0f} us ({p['plant_along_run'] / p['fly']:.0%}), the rest of "
            f"the compiled chunks (readings, filter and its predicted wingbeat, LQR, logs, copies) "
            f"{p['chunks_along_run'] - p['plant_along_run']:+.1f} us, fly() around the chunks "
            f"{p['fly'] - p['chunks_along_run']:.1f} us")
        lines.append(f"  open loop: Simulator.run {c['open_loop']['run']:.0f} us a wingbeat; "
                     f"the plant's compute on the orbit {p['plant_on_orbit']:.0f} us, along the "
                     f"closed-loop run {p['plant_along_run'] / p['plant_on_orbit']:.2f}x that "
                     "(its cost depends on the state)")
        if "nmpc" in f:
            n = f["nmpc"]
            la = n["load_average_1min"]
            lines.append(
                f"NMPC (HPIPM, 5-wingbeat horizon) per wingbeat, in the same rounds as the LQR "
                f"(step median {n['lqr_step']['median_ms']:.3f} ms, p99 "
                f"{n['lqr_step']['p99_ms']:.3f} ms) and the linear MPC (median "
                f"{n['mpc_step']['median_ms']:.3f} ms, p99 {n['mpc_step']['p99_ms']:.3f} ms); "
                f"load average {la['min']:.1f}-{la['max']:.1f} over them:")
            for label, q in n["predictions"].items():
                rt = q["recovery_time_s"]
                lines.append(
                    f"  {label:30s} step median {q['step_median_ms']:.2f} ms "
                    f"({q['step_vs_mpc_step']:.1f}x the linear MPC's, "
                    f"{q['step_vs_lqr_step']:.0f}x the LQR's), p99 {q['step_p99_ms']:.2f} ms "
                    f"({q['step_p99_warm_ms']:.2f} ms without the cold first step, "
                    f"{q['cold_step_ms']:.1f} ms); feedback phase median "
                    f"{q['feedback_median_ms']:.2f} ms, p99 {q['feedback_p99_ms']:.2f} ms")
                lines.append(
                    f"  {'':30s} (CPU time: step median {q['cpu_step_median_ms']:.2f} ms, "
                    f"feedback phase {q['cpu_feedback_median_ms']:.2f} ms; "
                    f"preparation {q['preparation_median_ms']:.2f} ms; map and "
                    f"Jacobians {q['model_median_ms']:.2f} ms, QP {q['qp_median_ms']:.2f} ms, "
                    f"{q['qp_iterations_median']:.0f} iterations); recovered in "
                    f"{'-' if rt is None else f'{rt * 1e3:.0f} ms'}, peak "
                    f"{q['peak_torque_uNm']:.2f} uN m")
        rd = f["compiled_vs_python_max_relative_difference"]
        rt = f["recovery_time_s"]
        lines.append(f"the compiled and Python LQR runs agree to {rd['x']:.1e} (states) and "
                     f"{rd['v']:.1e} (commands) of each column's scale; recovery times "
                     + ", ".join(f"{k} {'-' if v is None else f'{v * 1e3:.0f} ms'}"
                                 for k, v in rt.items()))
    lines += ["", "aims:"]
    for fb, aims in r["aims"].items():
        for k, v in aims.items():
            lines.append(f"  {fb:8s} {k:28s} {v['sense']} {v['aim']:5.2f}: reached "
                         f"{v['reached']:8.3f}  {'met' if v['met'] else 'NOT met'}")
    lines.append(f"\n(whole benchmark {r['elapsed_s']:.0f} s; the machine's load average "
                 f"{s['load_average_1min_at_start']:.1f} at the start, "
                 f"{r['load_average_1min_at_end']:.1f} at the end)")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1.0, help="flight per run (default 1 s)")
    ap.add_argument("--feedback", default=",".join(FEEDBACKS),
                    help=f"comma-separated, some of {', '.join(FEEDBACKS)} (default both)")
    ap.add_argument("--chunk", type=int, default=10, help="wingbeats per compiled call")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved timing rounds")
    ap.add_argument("--steps-per-beat", type=int, default=40)
    ap.add_argument("--species", default="blowfly_mfi")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON only")
    ap.add_argument("--skip-nmpc", action="store_true", help="leave the NMPC out")
    args = ap.parse_args(argv)
    args.feedback = [x.strip() for x in args.feedback.split(",") if x.strip()]
    if not args.feedback or any(x not in FEEDBACKS for x in args.feedback):
        ap.error(f"--feedback: expected some of {', '.join(FEEDBACKS)}")
    if not (args.seconds > 0) or args.chunk < 1 or args.rounds < 1 or args.steps_per_beat < 1:
        ap.error("--seconds must be > 0; --chunk, --rounds and --steps-per-beat >= 1")
    log(f"closed-loop benchmark: {args.species}, {args.seconds:g} s of flight, feedback "
        f"{', '.join(args.feedback)}: the open-loop plant, the LQR (Python and compiled loops) "
        f"and the MPC, {args.rounds} interleaved rounds. Expect about 2 minutes (121 s at "
        "load 1.1: the NMPC's three prediction models are most of it, and the first run "
        "compiles one of them, about 20 s).")
    result = run(args)
    print(json.dumps(result, indent=2) if args.json else report(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
