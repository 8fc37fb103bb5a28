"""Benchmark: one second of blowfly flight, compiled CasADi vs CasADi's VM vs plain NumPy.

    python benchmarks/simulate.py [--seconds 1.0] [--steps-per-beat 40] [--json]

One process, one thread (BLAS/OpenMP threads set to 1; --pin CPU also pins it to one CPU).
The same flight, nominal blowfly kinematics from rest, is integrated by

  (a) compiled   Simulator(m, steps_per_beat).run(...): the C-compiled wingbeat, default path
  (b) vm         Simulator(m, steps_per_beat, compiled=False).run(...): CasADi's virtual machine
  (c) solve_ivp  benchmarks/numpy_model.rhs through scipy.integrate.solve_ivp, RK45 held at the
                 same fixed step (first_step = max_step = h, tolerances so loose that no step is
                 rejected)
  (d) numpy_rk4  benchmarks/numpy_model.rhs in a plain Python RK4 loop: same method, same steps

Trajectory: open-loop hover is unstable, the body pitches over within ~0.2 s and tumbles. The
runs are made with run(..., check=False); the cost of a step does not depend on the state (fixed
step, branch-free C code, no NaN or Inf appears): the script checks this by timing the compute of
the first wingbeats (from rest) and of the last ones (tumbling) separately, per step. The NumPy
baselines are timed on a shorter run (--numpy-seconds) and scaled per step; one full-length NumPy
RK4 run is made for the agreement check and its time is printed too.

Build and compile times are measured separately (the C compile uses a fresh temporary cache
unless --cached). Timings are the best of a few repeats.

Two costs a closed loop pays are measured too:

  (g) Simulator.step, one wingbeat per call from Python, against the compute of that wingbeat
      (the compiled wingbeat through a FunctionBuffer bound once, the same state and inputs),
      and against the same call with DM conversion;
  (h) the first run of 1000 wingbeats on a new Simulator against a repeated one (a run must not
      pay for a length it has not seen), with, for reference, what building the mapaccum of the
      compiled wingbeat for that length costs (how run() worked before it looped over wingbeats).

Run it as a script from the repository (the package installed, e.g. `pip install -e .`):
Python puts this folder first on the module path, which is how numpy_model is found.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # single-threaded timing; must precede the NumPy import

import argparse  # noqa: E402
import collections  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402
import numpy_model as nm  # noqa: E402  (this script's folder)
import scipy  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

import vifs_sym as vs  # noqa: E402
from vifs_sym import integrators  # noqa: E402
from vifs_sym.integrators import Simulator, bind_buffer  # noqa: E402

# (aim, sense): reached >= aim, or reached <= aim
AIMS = {"compiled_vs_vm": (5.0, ">="), "compiled_vs_numpy_rk4": (300.0, ">="),
        "real_time_factor": (100.0, ">="), "step_overhead_us": (5.0, "<="),
        "first_vs_repeated_run_1000": (1.5, "<=")}
TRANSCENDENTAL = {"SIN", "COS", "TAN", "ASIN", "ACOS", "ATAN", "ATAN2", "TANH", "EXP", "LOG",
                  "SQRT", "POW", "CONSTPOW"}


def log(*a):
    print(*a, file=sys.stderr, flush=True)


def best_of(fn, repeats):
    """(best wall time, last result) of fn() over `repeats` calls."""
    best, out = float("inf"), None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def op_counts(fn: ca.Function) -> collections.Counter:
    names = {getattr(ca, k): k[3:] for k in dir(ca) if k.startswith("OP_")}
    return collections.Counter(names.get(fn.instruction_id(k), "?")
                               for k in range(fn.n_instructions()))


def arithmetic_split(c: collections.Counter) -> dict:
    bookkeeping = {"INPUT", "OUTPUT", "CONST", "PARAMETER"}
    trans = sum(n for k, n in c.items() if k in TRANSCENDENTAL)
    book = sum(n for k, n in c.items() if k in bookkeeping)
    return {"total": sum(c.values()), "transcendental": trans,
            "arithmetic": sum(c.values()) - trans - book}


def run(args) -> dict:
    if args.pin is not None:
        os.sched_setaffinity(0, {args.pin})
    tmp = None
    if not args.cached:
        tmp = tempfile.TemporaryDirectory(prefix="vifs_bench_")
        os.environ["VIFS_CACHE_DIR"] = tmp.name  # a real compile, not a cache hit

    ins = vs.Insect.preset(args.species)
    f = ins.kinematics.frequency
    S = args.steps_per_beat
    n_beats = max(1, round(args.seconds * f))
    n_steps = n_beats * S
    h = 1.0 / (f * S)
    sim_seconds = n_beats / f
    x0 = np.zeros(12)  # at rest, level, at the origin

    # --- build / compile ------------------------------------------------------------------------
    log("building the model ...")
    t0 = time.perf_counter()
    m = vs.FlightModel(ins, drive="prescribed")
    t_model = time.perf_counter() - t0
    t0 = time.perf_counter()
    sim = Simulator(m, S)
    t_compile = time.perf_counter() - t0
    if not sim.compiled:
        log("warning: no C compiler; (a) runs on the virtual machine")
    t0 = time.perf_counter()
    vm = Simulator(m, S, compiled=False)
    t_vm_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    sim.run(n_beats, check=False)  # the first run (nothing is built per run length)
    t_first = time.perf_counter() - t0
    u0, P = m.u0, nm.params_from_insect(ins)

    # --- (a) compiled, (b) VM ---------------------------------------------------------------------
    log(f"(a) compiled: {n_beats} beats x {S} steps, best of {args.repeats} ...")
    t_comp, r_comp = best_of(lambda: sim.run(n_beats, x0=x0, check=False), args.repeats)
    log(f"(b) virtual machine, best of {args.vm_repeats} ...")
    vm.run(1, check=False)
    t_vm, r_vm = best_of(lambda: vm.run(n_beats, x0=x0, check=False), args.vm_repeats)

    # --- (c) solve_ivp, (d) NumPy RK4 on a shorter run, scaled per step -------------------------
    n_np_beats = max(1, min(n_beats, round(args.numpy_seconds * f)))
    n_np = n_np_beats * S

    def ivp():
        # the bound a hair short of n_np h so that rounding in t cannot add a sliver of a step
        return solve_ivp(lambda t, y: nm.rhs(t, y, u0, P), (0.0, n_np * h * (1 - 1e-12)), x0,
                         method="RK45", first_step=h, max_step=h, rtol=1e6, atol=1e6)

    log(f"(c) solve_ivp RK45 at fixed step: {n_np} steps, best of {args.numpy_repeats} ...")
    t_ivp_short, sol = best_of(ivp, args.numpy_repeats)
    ivp_steps = len(sol.t) - 1
    log(f"(d) NumPy RK4: {n_np} steps, best of {args.numpy_repeats} ...")
    t_rk4_short, _ = best_of(lambda: nm.rk4(x0, u0, P, h, n_np), args.numpy_repeats)
    log(f"(d) NumPy RK4 over the whole run ({n_steps} steps) for the agreement check ...")
    t_rk4_full, X_np = best_of(lambda: nm.rk4(x0, u0, P, h, n_steps), 1)

    per_step = {
        "compiled": t_comp / n_steps,
        "vm": t_vm / n_steps, "solve_ivp": t_ivp_short / ivp_steps,
        "numpy_rk4": t_rk4_short / n_np, "numpy_rk4_full_run": t_rk4_full / n_steps,
    }
    wall = {k: per_step[k] * n_steps for k in ("compiled", "vm", "solve_ivp", "numpy_rk4")}
    diff = np.abs(r_comp.x - X_np).max(axis=0)
    diff_vm = float(np.abs(r_comp.x - r_vm.x).max())
    diff_ivp = float(np.abs(sol.y[:, -1] - r_comp.x[ivp_steps]).max())

    # --- what else a user runs: state-only runs, and runs with the sensors -----------------------
    log("(e) compiled, states only (no outputs y) ...")
    sim_x = Simulator(m, S, outputs=False)
    sim_x.run(n_beats, check=False)
    t_states, _ = best_of(lambda: sim_x.run(n_beats, x0=x0, check=False), args.repeats)
    # Sensor costs are measured with the body held at hover, 10 cm above the ground: the
    # tumbling open-loop run would point the optic-flow rays at the sky, where they hit the
    # ground far away and the texture's cos() gets huge arguments (slow in libm), which is
    # not what a sensor costs in flight. The reference is the same held model without sensors.
    def held_run(sensors):
        ms = vs.FlightModel(ins, drive="prescribed", sensors=sensors, body_fixed=True)
        x_start = ms.x0.copy()
        x_start[ms.state.index("z")] = 0.1
        t0 = time.perf_counter()
        ss = Simulator(ms, S)
        t_build = time.perf_counter() - t0
        ss.run(n_beats, x0=x_start, check=False)
        t_s, _ = best_of(lambda: ss.run(n_beats, x0=x_start, check=False), args.repeats)
        return ms, ss, t_s, t_build

    _, _, t_held, _ = held_run([])
    sensor_runs = {}
    for label, sensors in sensor_sets():
        log(f"(f) compiled with sensors: {label} ...")
        ms, ss, t_s, t_build = held_run(sensors)
        sensor_runs[label] = {"wall_s": t_s, "cost_vs_no_sensors": t_s / t_held,
                              "states": ms.nx, "outputs": ms.output.size,
                              "sx_ops_step": sim_step_ops(ss), "build_and_compile_s": t_build}

    # --- (g) one wingbeat per call, (h) first and repeated runs of 1000 wingbeats ----------------
    log("(g) Simulator.step against the compute of one wingbeat ...")
    closed_loop = step_costs(sim, args.repeats)
    log("(h) first run of 1000 wingbeats against a repeated one ...")
    first_vs_repeated = first_and_repeated_run(m, S, 1000, args.repeats)
    log("divergence check: checked against unchecked runs of the held body ...")
    _, held_sim, _, _ = held_run([])  # held at hover: a checked run does not stop
    x_held = held_sim.model.x0.copy()
    x_held[held_sim.model.state.index("z")] = 0.1
    t_check = interleaved_best(
        {"checked": lambda: held_sim.run(n_beats, x0=x_held),
         "unchecked": lambda: held_sim.run(n_beats, x0=x_held, check=False)},
        {"checked": 1, "unchecked": 1}, 3 * args.repeats)  # a small difference: more rounds
    check_cost = t_check["checked"] / t_check["unchecked"]

    # --- where the time goes ----------------------------------------------------------------------
    log("diagnostics: operation counts, trajectory independence ...")
    step_ops = op_counts(sim.step_function)
    dyn_ops = op_counts(m.dynamics)
    # the compute of the first wingbeats (from rest) and of the last ones (tumbling)
    n_seg = max(1, min(n_beats // 2, round(0.05 * f)))
    segments = {}
    for name, b0 in (("first_beats_from_rest", 0), ("last_beats_tumbling", n_beats - n_seg)):
        k0 = b0 * S
        pitch = r_comp.s("pitch")[k0:k0 + n_seg * S + 1]
        t_seg, _ = best_of(lambda k0=k0, b0=b0: sim.run(n_seg, x0=r_comp.x[k0], t0=b0 / f,
                                                       check=False), args.repeats)
        segments[name] = {"beats": n_seg, "per_step_us": t_seg / (n_seg * S) * 1e6,
                          "pitch_range_deg": [float(np.degrees(pitch.min())),
                                              float(np.degrees(pitch.max()))]}

    ratios = {
        "compiled_vs_vm": t_vm / t_comp,
        "compiled_vs_solve_ivp": wall["solve_ivp"] / t_comp,
        "compiled_vs_numpy_rk4": wall["numpy_rk4"] / t_comp,
    }
    rtf = {k: sim_seconds / v for k, v in wall.items()}
    reached = {"compiled_vs_vm": ratios["compiled_vs_vm"],
               "compiled_vs_numpy_rk4": ratios["compiled_vs_numpy_rk4"],
               "real_time_factor": rtf["compiled"],
               "step_overhead_us": closed_loop["overhead_us"]["step"],
               "first_vs_repeated_run_1000": first_vs_repeated["first_vs_repeated"]}
    if tmp is not None:
        tmp.cleanup()
    return {
        "setup": {
            "species": ins.name, "simulated_seconds": sim_seconds, "wingbeats": n_beats,
            "steps_per_beat": S, "steps": n_steps, "step_s": h, "start": "rest (x0 = 0)",
            "check": "off for the full run (open-loop hover diverges); on for the short run",
            "numpy_timed_steps": n_np, "repeats": {"compiled": args.repeats, "vm": args.vm_repeats,
                                                   "numpy": args.numpy_repeats},
            "cpu": platform.processor() or platform.machine(), "python": platform.python_version(),
            "casadi": ca.__version__, "numpy": np.__version__, "scipy": scipy.__version__,
            "compiler": integrators.compiler(), "compiled": sim.compiled,
            "threads": "1 (CasADi map serial, BLAS/OpenMP threads 1)",
            "pinned_cpu": args.pin,
        },
        "build_s": {"model": t_model, "simulator_codegen_and_compile": t_compile,
                    "simulator_vm": t_vm_build, "first_run_overhead": t_first - t_comp,
                    "compile_cache": "cached" if args.cached else "fresh"},
        "wall_s": wall,
        "per_step_us": {k: v * 1e6 for k, v in per_step.items()},
        "real_time_factor": rtf,
        "ratios": ratios,
        "aims": {k: {"aim": aim, "sense": sense, "reached": reached[k],
                     "met": reached[k] >= aim if sense == ">=" else reached[k] <= aim}
                 for k, (aim, sense) in AIMS.items()},
        "solve_ivp": {"steps": ivp_steps, "rhs_evaluations": int(sol.nfev),
                      "rhs_per_step": sol.nfev / ivp_steps, "status": sol.message},
        "numpy_rhs_us": t_rk4_short / (4 * n_np) * 1e6,
        "agreement": {
            "compiled_vs_numpy_rk4_max_abs": float(diff.max()),
            "compiled_vs_numpy_rk4_max_abs_per_state": dict(zip(m.state.names,
                                                                diff.tolist(), strict=True)),
            "max_abs_state": float(np.abs(r_comp.x).max()),
            "compiled_vs_vm_max_abs": diff_vm,
            "compiled_vs_solve_ivp_rk45_at_numpy_end": diff_ivp,
            "final_pitch_rad": float(r_comp.s("pitch")[-1]),
        },
        "states_only": {"wall_s": t_states, "real_time_factor": sim_seconds / t_states,
                        "vs_numpy_rk4": wall["numpy_rk4"] / t_states},
        "sensors": sensor_runs,
        "closed_loop_step": closed_loop,
        "first_vs_repeated_run_1000": first_vs_repeated,
        "divergence_check_cost_vs_unchecked": check_cost,
        "diagnostics": {
            "sx_ops_step_with_outputs": arithmetic_split(step_ops),
            "sx_ops_dynamics": arithmetic_split(dyn_ops),
            "transcendental_step": {k: n for k, n in step_ops.most_common()
                                    if k in TRANSCENDENTAL},
            "ns_per_op_compiled": t_comp / n_steps / step_ops.total() * 1e9,
            "trajectory_independence": segments,
        },
    }


def interleaved_best(calls: dict, n_calls: dict, rounds: int) -> dict:
    """Best time per call of each callable, the callables taking turns in every round, so that
    a slow spell of the (shared) machine hits all of them alike."""
    best = dict.fromkeys(calls, float("inf"))
    for _ in range(rounds):
        for k, fn in calls.items():
            t0 = time.perf_counter()
            for _ in range(n_calls[k]):
                fn()
            best[k] = min(best[k], (time.perf_counter() - t0) / n_calls[k])
    return best


def step_costs(sim, repeats) -> dict:
    """(g) The per-call cost of Simulator.step over the compute of the same wingbeat.

    The compute is the compiled wingbeat evaluated through a FunctionBuffer bound once to NumPy
    arrays holding the same state and inputs (the least a call from Python can cost). Every call
    below integrates the same wingbeat: from rest at t = 0 with the nominal input."""
    m, S, beat = sim.model, sim.steps_per_beat, sim.beat
    x, u, p = m.x0.copy(), m.u0, m.p0
    h = 1.0 / (p[m.param.index("frequency")] * S)
    U = np.ascontiguousarray(np.broadcast_to(u, (S, m.nu)))
    args = [x, U, p.copy(), np.zeros(1), np.array([h])]
    results = [np.empty(beat.nnz_out(i)) for i in range(beat.n_out())]
    buf, compute = bind_buffer(beat, args, results)
    sim.step(x)
    compute()
    assert np.array_equal(results[0], sim.step(x))  # the same wingbeat
    U_dm = ca.DM(U.T)
    calls = {
        "compute": compute,
        "step": lambda: sim.step(x),
        "step_u_p_t0": lambda: sim.step(x, u, p, 0.0),
        "step_checked": lambda: sim.step(x, check=True),
        "dm_call": lambda: beat(x, U_dm, p, 0.0, h)[0].full(),
    }
    n_calls = dict.fromkeys(calls, 200)
    n_calls["dm_call"] = 50
    best = interleaved_best(calls, n_calls, max(5, repeats))
    us = {k: v * 1e6 for k, v in best.items()}
    return {"steps_per_beat": S, "per_call_us": us,
            "overhead_us": {k: us[k] - us["compute"] for k in calls if k != "compute"}}


def first_and_repeated_run(m, S, n_beats, repeats) -> dict:
    """(h) run(n_beats) on a new Simulator, first call and best of repeats; and, for reference,
    building and calling the mapaccum of the compiled wingbeat over n_beats once."""
    sim = Simulator(m, S)  # the library comes from the compile cache
    x0 = np.zeros(m.nx)
    t0 = time.perf_counter()
    first = sim.run(n_beats, x0=x0, check=False)
    t_first = time.perf_counter() - t0
    t_repeat, again = best_of(lambda: sim.run(n_beats, x0=x0, check=False), max(3, repeats // 2))
    assert np.array_equal(first.x, again.x)
    N, nu = n_beats * S, m.nu
    h = 1.0 / (m.p0[m.param.index("frequency")] * S)
    t0 = time.perf_counter()
    acc = sim.beat.mapaccum(n_beats)
    t_build = time.perf_counter() - t0
    args = [x0, np.ascontiguousarray(np.broadcast_to(m.u0, (N, nu))),
            np.ascontiguousarray(np.broadcast_to(m.p0, (n_beats, m.param.size))),
            h * S * np.arange(n_beats), np.full(n_beats, h)]
    results = [np.empty(acc.nnz_out(i)) for i in range(acc.n_out())]
    buf, evaluate = bind_buffer(acc, args, results)
    t0 = time.perf_counter()
    evaluate()
    t_acc_first = time.perf_counter() - t0
    t_acc, _ = best_of(evaluate, max(3, repeats // 2))
    same = np.array_equal(results[1].reshape(N, m.nx), first.x[1:])
    return {"wingbeats": n_beats, "first_s": t_first, "repeated_s": t_repeat,
            "first_vs_repeated": t_first / t_repeat,
            "result_mb": (first.t.nbytes + first.x.nbytes + first.y.nbytes) / 1e6,
            "mapaccum_per_length": {"build_s": t_build, "first_call_s": t_acc_first,
                                    "repeated_call_s": t_acc,
                                    "first_vs_repeated_run": (t_build + t_acc_first) / t_repeat,
                                    "bitwise_same_states": bool(same)}}


def sim_step_ops(sim) -> int:
    return sim.step_function.n_instructions()


def sensor_sets():
    """(label, sensors): each sensor module alone with its defaults, and all together."""
    from vifs_sym.sensors import available
    found = [(name, cls()) for name, cls in available().items()]
    return [(name, [s]) for name, s in found] + [("all", [s for _, s in found])]


def report(r: dict) -> str:
    s, w, rt, ra = r["setup"], r["wall_s"], r["real_time_factor"], r["ratios"]
    ps, b, a, d = r["per_step_us"], r["build_s"], r["agreement"], r["diagnostics"]
    iv = r["solve_ivp"]
    lines = [
        f"{s['species']}: {s['simulated_seconds']:.3f} s of flight = {s['wingbeats']} wingbeats x "
        f"{s['steps_per_beat']} RK4 steps = {s['steps']} steps (h = {s['step_s'] * 1e6:.2f} us), "
        f"from rest; one thread; casadi {s['casadi']}, numpy {s['numpy']}, scipy {s['scipy']}",
        f"build: model {b['model']:.3f} s, codegen + gcc -O3 ({b['compile_cache']} cache) "
        f"{b['simulator_codegen_and_compile']:.3f} s, VM simulator {b['simulator_vm']:.3f} s, "
        f"first-run overhead {b['first_run_overhead']:.3f} s (not in the timings)",
        "",
        f"{'':34s}{'wall / run':>12s}{'per step':>12s}{'real-time x':>13s}",
    ]
    rows = [("(a) compiled (Simulator default)", "compiled"), ("(b) CasADi VM", "vm"),
            ("(c) NumPy + solve_ivp RK45 fixed", "solve_ivp"), ("(d) NumPy RK4 loop", "numpy_rk4")]
    for label, k in rows:
        lines.append(f"{label:34s}{w[k]:10.4f} s{ps[k]:9.2f} us{rt[k]:12.2f}")
    lines += [
        f"  (c), (d) timed on {s['numpy_timed_steps']} steps and scaled per step; the full-length "
        f"NumPy RK4 run took {ps['numpy_rk4_full_run'] * s['steps'] / 1e6:.3f} s "
        f"({ps['numpy_rk4_full_run']:.2f} us/step); one NumPy rhs call {r['numpy_rhs_us']:.1f} us",
        f"  solve_ivp: {iv['steps']} steps, {iv['rhs_evaluations']} rhs evaluations "
        f"({iv['rhs_per_step']:.2f} per step), none rejected",
        "",
        f"ratios: compiled/VM {ra['compiled_vs_vm']:.1f}x, compiled/solve_ivp "
        f"{ra['compiled_vs_solve_ivp']:.0f}x, compiled/NumPy-RK4 "
        f"{ra['compiled_vs_numpy_rk4']:.0f}x",
    ]
    for k, v in r["aims"].items():
        lines.append(f"  aim {k:26s} {v['sense']} {v['aim']:5.1f}: reached {v['reached']:8.2f}  "
                     f"{'met' if v['met'] else 'NOT met'}")
    lines += [
        "",
        f"agreement: max |x_compiled - x_numpy_rk4| = {a['compiled_vs_numpy_rk4_max_abs']:.2e} "
        f"over the run (largest state {a['max_abs_state']:.3g}; final pitch "
        f"{a['final_pitch_rad']:.2f} rad); compiled vs VM {a['compiled_vs_vm_max_abs']:.1e}; "
        f"RK45 vs RK4 (different methods, truncation error) at the end of the short run "
        f"{a['compiled_vs_solve_ivp_rk45_at_numpy_end']:.1e}",
        "",
        f"(e) compiled, states only: {r['states_only']['wall_s'] * 1e3:.2f} ms, real-time "
        f"x{r['states_only']['real_time_factor']:.0f}, {r['states_only']['vs_numpy_rk4']:.0f}x "
        "NumPy RK4",
        "(f) compiled, with sensors, body held at hover 10 cm up (cost relative to the same "
        "held run without sensors):",
    ]
    for k, v in r["sensors"].items():
        lines.append(f"    {k:11s} {v['wall_s'] * 1e3:8.2f} ms  x{v['cost_vs_no_sensors']:5.2f}  "
                     f"{v['states']:4d} states {v['outputs']:4d} outputs, "
                     f"{v['sx_ops_step']} SX ops per step, build+compile "
                     f"{v['build_and_compile_s']:.1f} s")
    cl, fr = r["closed_loop_step"], r["first_vs_repeated_run_1000"]
    pc, ov, ma = cl["per_call_us"], cl["overhead_us"], fr["mapaccum_per_length"]
    lines += [
        f"    divergence check (every {Simulator.CHECK_BEATS} wingbeats), held run: "
        f"x{r['divergence_check_cost_vs_unchecked']:.3f} of unchecked",
        "",
        f"(g) one wingbeat ({cl['steps_per_beat']} steps) per call from Python, best of "
        f"interleaved rounds: compute {pc['compute']:.1f} us (FunctionBuffer bound once)",
        f"    Simulator.step(x)                {pc['step']:7.1f} us  overhead "
        f"{ov['step']:+6.2f} us ({ov['step'] / pc['compute']:.1%} of the compute)",
        f"    Simulator.step(x, u, p, t0)      {pc['step_u_p_t0']:7.1f} us  overhead "
        f"{ov['step_u_p_t0']:+6.2f} us",
        f"    Simulator.step(x, check=True)    {pc['step_checked']:7.1f} us  overhead "
        f"{ov['step_checked']:+6.2f} us",
        f"    Function call with DM conversion {pc['dm_call']:7.1f} us  overhead "
        f"{ov['dm_call']:+6.2f} us",
        f"(h) {fr['wingbeats']} wingbeats: first run {fr['first_s'] * 1e3:.1f} ms, repeated "
        f"{fr['repeated_s'] * 1e3:.1f} ms: x{fr['first_vs_repeated']:.2f} (the first also "
        f"touches {fr['result_mb']:.0f} MB of fresh result memory); for reference, a "
        f"mapaccum per run length: build {ma['build_s']:.2f} s + first call "
        f"{ma['first_call_s']:.2f} s = x{ma['first_vs_repeated_run']:.0f} of the repeated run "
        f"(repeated call {ma['repeated_call_s'] * 1e3:.1f} ms, states bitwise the same: "
        f"{ma['bitwise_same_states']})",
        "",
        "where the compiled time goes:",
        f"  SX ops per step (RK4 = 4 rhs + outputs y, after CSE): "
        f"{d['sx_ops_step_with_outputs']}; one rhs {d['sx_ops_dynamics']}",
        f"  transcendental per step: {d['transcendental_step']}",
        f"  {d['ns_per_op_compiled']:.2f} ns per SX op, whole run() included",
        "  per step, same length: " + "; ".join(
            f"{k} (pitch {v['pitch_range_deg'][0]:.0f}..{v['pitch_range_deg'][1]:.0f} deg) "
            f"{v['per_step_us']:.2f} us" for k, v in d["trajectory_independence"].items()),
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1.0, help="simulated time (default 1 s)")
    ap.add_argument("--steps-per-beat", type=int, default=40)
    ap.add_argument("--species", default="blowfly_mfi")
    ap.add_argument("--repeats", type=int, default=10, help="repeats of the compiled run")
    ap.add_argument("--vm-repeats", type=int, default=5)
    ap.add_argument("--numpy-seconds", type=float, default=0.2,
                    help="length of the timed NumPy runs (scaled per step; default 0.2 s)")
    ap.add_argument("--numpy-repeats", type=int, default=3)
    ap.add_argument("--cached", action="store_true",
                    help="use the normal compile cache (default: a fresh one, a real compile)")
    ap.add_argument("--pin", type=int, default=None, metavar="CPU",
                    help="pin the process to this CPU (default: let the OS place the one thread)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON only")
    args = ap.parse_args(argv)
    if args.seconds <= 0 or args.numpy_seconds <= 0 or args.steps_per_beat < 1:
        ap.error("--seconds and --numpy-seconds must be > 0, --steps-per-beat >= 1")
    log(f"simulate benchmark: {args.species}, {args.seconds:g} s of flight at "
        f"{args.steps_per_beat} RK4 steps per wingbeat: (a) compiled C and (b) CasADi's "
        "virtual machine, (c, d) two NumPy baselines, (e) states only, (f) each sensor, "
        "(g) Simulator.step, (h) the first run against a repeated one, the divergence "
        "check. Expect ~25 s on a 2-core machine (compiling the model is most of it).")
    result = run(args)
    print(json.dumps(result, indent=2) if args.json else report(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
