"""Benchmark: solve times of the optimal-control problems, cold and warm, with IPOPT iterations.

    python benchmarks/ocp.py [--species blowfly_mfi] [--intervals 40] [--json]

In one process:
  wingbeat, cold   WingbeatProblem built and solved from the nominal-kinematics guess
                   (build = the problem statement; solve = transcription to an NLP, IPOPT's
                   set-up, and its iterations: the transcription is made on the first solve)
  wingbeat, warm   a 1 % heavier vehicle (a new problem: the mass is a number in the model)
                   warm-started from the cold optimum's primal and dual values
  wingbeat, kinematic   the best kinematics-family wingbeat (phase quadrature, IPOPT)
  maneuvers        climb, hop, yaw in minimum time on the averaged model (--no-maneuvers skips)
Each figure is the best of --repeats runs. Aims (issue): hovering wingbeat under 2 s cold and
under 0.5 s warm on a 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

# Run as a script, this file's folder comes first on sys.path and its name would shadow the
# `ocp` package it benchmarks.
_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]

import vifs_sym as vs  # noqa: E402
from ocp import wingbeat as wb  # noqa: E402

AIMS = {"wingbeat_cold_s": 2.0, "wingbeat_warm_s": 0.5}


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def best(fn, repeats):
    runs = [timed(fn) for _ in range(repeats)]
    return min(runs, key=lambda r: r[0])


def wingbeat_figures(ins, n_intervals, repeats) -> dict:
    def cold():
        t_build, prob = timed(lambda: wb.WingbeatProblem(ins, "positive_power", n_intervals))
        t_solve, sol = timed(prob.solve)
        return {"build_s": t_build, "solve_s": t_solve, "total_s": t_build + t_solve,
                "iterations": sol.stats["iterations"], "solution": sol}

    c = min((cold() for _ in range(repeats)), key=lambda r: r["total_s"])
    heavier = ins.replace("body.mass_mg", ins.body.mass * 1e6 * 1.01)

    def warm():
        t_build, prob = timed(lambda: wb.WingbeatProblem(heavier, "positive_power",
                                                         n_intervals))
        t_solve, sol = timed(lambda: prob.solve(warm=c["solution"]))
        return {"build_s": t_build, "solve_s": t_solve, "total_s": t_build + t_solve,
                "iterations": sol.stats["iterations"]}

    w = min((warm() for _ in range(repeats)), key=lambda r: r["total_s"])

    def kin():
        t_build, prob = timed(lambda: wb.KinematicProblem(ins, "positive_power"))
        t_solve, sol = timed(prob.solve)
        return {"build_s": t_build, "solve_s": t_solve, "total_s": t_build + t_solve,
                "iterations": sol.stats.get("iterations", sol.stats.get("iter_count"))}

    k = min((kin() for _ in range(repeats)), key=lambda r: r["total_s"])
    c.pop("solution")
    return {"cold": c, "warm_1pct_heavier": w, "kinematic": k}


def maneuver_figures(ins, kinds=("climb", "hop", "yaw")) -> dict:
    """Each standard maneuver in minimum time (the whole study: trim, NLPs, verification,
    playback), with the optimiser's share: NLPs, IPOPT iterations and their wall time."""
    from analysis.maneuver_report import run_maneuver_study
    from ocp.collocation import OCPError

    out = {}
    for kind in kinds:
        try:
            t, rep = timed(lambda kind=kind: run_maneuver_study(ins, kind))
        except OCPError as e:  # a maneuver without a solution is a figure too
            out[kind] = {"error": " ".join(str(e).split())}
            continue
        r = rep.result
        out[kind] = {"study_s": t, "n_beats": r.n_beats, "nlps": len(r.solves),
                     "iterations": r.iterations, "solver_s": r.solve_time,
                     "time_problem_converged": r.minimum_time["time_problem_converged"]}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--species", default="blowfly_mfi")
    ap.add_argument("--intervals", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--no-maneuvers", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    ins = vs.Insect.preset(args.species)
    r = {"species": ins.name, "intervals": args.intervals,
         "wingbeat": wingbeat_figures(ins, args.intervals, args.repeats)}
    if not args.no_maneuvers:
        r["maneuvers"] = maneuver_figures(ins)
    w = r["wingbeat"]
    r["aims"] = {"wingbeat_cold_s": {"aim": AIMS["wingbeat_cold_s"],
                                     "reached": w["cold"]["total_s"]},
                 "wingbeat_warm_s": {"aim": AIMS["wingbeat_warm_s"],
                                     "reached": w["warm_1pct_heavier"]["total_s"]}}
    for v in r["aims"].values():
        v["met"] = v["reached"] <= v["aim"]
    if args.json:
        print(json.dumps(r, indent=2, default=str))
        return 0
    print(f"{ins.name}: optimal hovering wingbeat, {args.intervals} intervals, Radau degree 3")
    for name, v in w.items():
        print(f"  {name:18s} build {v['build_s']:6.3f} s + solve {v['solve_s']:6.3f} s = "
              f"{v['total_s']:6.3f} s, {v['iterations']} IPOPT iterations")
    for name, v in r["aims"].items():
        print(f"  aim {name} <= {v['aim']} s: reached {v['reached']:.3f} s "
              f"({'met' if v['met'] else 'NOT met'})")
    for kind, v in r.get("maneuvers", {}).items():
        if "error" in v:
            print(f"  maneuver {kind:6s} no solution: {v['error']}")
            continue
        print(f"  maneuver {kind:6s} minimum time {v['n_beats']} wingbeats: whole study "
              f"{v['study_s']:6.1f} s; {v['nlps']} NLPs, {v['iterations']} IPOPT iterations, "
              f"{v['solver_s']:.1f} s in IPOPT (T* converged: {v['time_problem_converged']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
