"""Benchmark: solve times of the optimal-control problems, with IPOPT iterations and solver builds.

    python benchmarks/optimal_control.py [--species blowfly_mfi] [--intervals 40] [--repeats 1]
                                         [--no-wingbeat] [--no-maneuvers] [--long] [--json]

In one process:
  wingbeat, cold   WingbeatProblem built and solved from the nominal-kinematics guess
                   (build = the problem statement; solve = transcription to an NLP, IPOPT's
                   set-up, and its iterations: the transcription is made on the first solve)
  wingbeat, warm   a 1 % heavier vehicle (a new problem: the mass is a number in the model)
                   warm-started from the cold optimum's primal and dual values
  wingbeat, kinematic   the best kinematics-family wingbeat (phase quadrature, IPOPT)
  maneuvers, before and after   the standard climb (33 mm) in minimum time and a 10 mm hop in
                   20 wingbeats, each solved by a new ManeuverProblem twice: with
                   rebuild_each_round=True, a new NLP and IPOPT solver for every correction round
                   (how the maneuver code worked before the parametric Collocation: the
                   baseline), and as it is now, one NLP per number of wingbeats re-solved warm
                   with the quadrature correction as parameters and the torque correction as
                   bounds. The time is the problem's construction and solve (not the hover trim,
                   made once, nor the verification and playback, which the change leaves as
                   they were); the figures are after / before ratios and the two results'
                   agreement.
  --long           also the minimum-time hop (33 mm) and 90 deg yaw turn, as they are now only:
                   6 to 15 min each on a 2-core machine.
Each wingbeat figure is the best of --repeats runs, each maneuver figure too. Aims (issue):
hovering wingbeat under 2 s cold and under 0.5 s warm on a 2-core machine. What will run and
about how long it takes is printed first (on stderr).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import vifs_sym as vs

AIMS = {"wingbeat_cold_s": 2.0, "wingbeat_warm_s": 0.5}
# measured on the 2-core machine (s per run), for the plan printed up front
EXPECTED_S = {"wingbeat": 5, "climb": 30, "hop_fixed": 5, "hop_min_time": 600, "yaw": 600}
# the maneuvers timed before and after: (name, kind, size in m or rad, wingbeats or None)
COMPARED = [("climb", "climb", None, None), ("hop_fixed", "hop", 0.01, 20)]
LONG = [("hop_min_time", "hop", None, None), ("yaw", "yaw", None, None)]
DESCRIBE = {"climb": "climb 33 mm, minimum time", "hop_fixed": "hop 10 mm in 20 wingbeats",
            "hop_min_time": "hop 33 mm, minimum time", "yaw": "yaw 90 deg, minimum time"}


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def wingbeat_figures(ins, n_intervals, repeats) -> dict:
    from ocp.wingbeat import WingbeatProblem
    from ocp.wingbeat_kinematic import KinematicProblem

    def cold():
        t_build, prob = timed(lambda: WingbeatProblem(ins, "positive_power", n_intervals))
        t_solve, sol = timed(prob.solve)
        return {"build_s": t_build, "solve_s": t_solve, "total_s": t_build + t_solve,
                "iterations": sol.stats["iterations"], "solution": sol}

    c = min((cold() for _ in range(repeats)), key=lambda r: r["total_s"])
    heavier = ins.replace("body.mass_mg", ins.body.mass * 1e6 * 1.01)

    def warm():
        t_build, prob = timed(lambda: WingbeatProblem(heavier, "positive_power", n_intervals))
        t_solve, sol = timed(lambda: prob.solve(warm=c["solution"]))
        return {"build_s": t_build, "solve_s": t_solve, "total_s": t_build + t_solve,
                "iterations": sol.stats["iterations"]}

    w = min((warm() for _ in range(repeats)), key=lambda r: r["total_s"])

    def kin():
        t_build, prob = timed(lambda: KinematicProblem(ins, "positive_power"))
        t_solve, sol = timed(prob.solve)
        return {"build_s": t_build, "solve_s": t_solve, "total_s": t_build + t_solve,
                "iterations": sol.stats.get("iterations", sol.stats.get("iter_count"))}

    k = min((kin() for _ in range(repeats)), key=lambda r: r["total_s"])
    c.pop("solution")
    return {"cold": c, "warm_1pct_heavier": w, "kinematic": k}


def maneuver_run(ins, trim, kind, size, n_beats, rebuild: bool, what: str = "maneuver"
                 ) -> dict:
    """One maneuver by a new ManeuverProblem: wall time of construction and solve, and what
    the optimiser did (NLP solves, correction rounds, IPOPT iterations and time, solver
    builds and the time they took). On a terminal a bar on stderr counts the IPOPT
    iterations (through the problem's progress callback; its cost, one Python call per IPOPT
    iteration, each of which takes 0.1-1 s, is far below the timing's noise)."""
    from analysis.maneuver_report import N_GUESS
    from analysis.progress import ProgressBar, closing
    from ocp.collocation import OCPError
    from ocp.maneuver import Maneuver, ManeuverProblem
    from ocp.maneuver_search import minimum_time

    man = Maneuver.standard(kind, ins, size)

    bar = ProgressBar.on_terminal(what, " it")

    def run():
        problem = ManeuverProblem(ins, trim.u, trim.x, rebuild_each_round=rebuild,
                                  progress=bar)
        if n_beats is None:
            return minimum_time(problem, man, n_guess=N_GUESS[kind], verify=False)
        return problem.solve(man, n_beats)

    try:
        with closing(bar):
            wall, res = timed(run)
    except OCPError as e:  # a maneuver without a solution is a figure too
        return {"error": " ".join(str(e).split())}
    solves = res.solves
    return {"wall_s": wall, "n_beats": res.n_beats, "cost": res.cost,
            "nlp_solves": len(solves), "iterations": res.iterations,
            "ipopt_s": res.solve_time,
            "corrections": sum(s.get("corrections") or 0 for s in solves),
            "solver_builds": sum(s.get("solver_builds") or 0 for s in solves),
            "build_s": sum(s.get("build_s") or 0.0 for s in solves),
            "x_end": res.x[-1].tolist()}


def best_run(runs: list[dict]) -> dict:
    ok = [r for r in runs if "error" not in r]
    return min(ok, key=lambda r: r["wall_s"]) if ok else runs[0]


def maneuver_figures(ins, repeats: int, long: bool, log) -> dict:
    from ocp.trim import hover_trim

    trim = hover_trim(ins)
    out = {}
    for name, kind, size, n_beats in COMPARED:
        before, after = [], []
        for _ in range(repeats):  # alternate, so that both see the same machine load
            before.append(maneuver_run(ins, trim, kind, size, n_beats, rebuild=True,
                                       what=f"{name}, before"))
            log(f"  {DESCRIBE[name]}, before: {_line(before[-1])}")
            after.append(maneuver_run(ins, trim, kind, size, n_beats, rebuild=False,
                                      what=f"{name}, after"))
            log(f"  {DESCRIBE[name]}, after:  {_line(after[-1])}")
        b, a = best_run(before), best_run(after)
        fig = {"before": b, "after": a}
        if "error" not in a and "error" not in b:
            fig["ratio_after_before"] = {k: a[k] / b[k] for k in ("wall_s", "build_s",
                                                                 "ipopt_s") if b[k] > 0}
            fig["same_result"] = {
                "n_beats": a["n_beats"] == b["n_beats"],
                "cost_relative_difference": abs(a["cost"] - b["cost"]) / abs(b["cost"]),
                "end_state_max_difference": max(abs(p - q) for p, q in zip(
                    a["x_end"], b["x_end"], strict=True))}
        out[name] = fig
    for name, kind, size, n_beats in LONG if long else []:
        out[name] = {"after": maneuver_run(ins, trim, kind, size, n_beats, rebuild=False,
                                           what=name)}
        log(f"  {DESCRIBE[name]}: {_line(out[name]['after'])}")
    return out


def _line(v: dict) -> str:
    if "error" in v:
        return f"no solution: {v['error']}"
    return (f"{v['n_beats']} wingbeats, {v['wall_s']:.1f} s ({v['nlp_solves']} NLP solves, "
            f"{v['corrections']} correction rounds, {v['iterations']} IPOPT iterations in "
            f"{v['ipopt_s']:.1f} s; {v['solver_builds']} solver builds, {v['build_s']:.1f} s)")


def plan(args) -> tuple[list[str], float]:
    lines, total = [], 0.0
    if not args.no_wingbeat:
        s = EXPECTED_S["wingbeat"] * args.repeats
        lines.append(f"optimal hovering wingbeat, cold / warm / kinematic (~{s:.0f} s)")
        total += s
    if not args.no_maneuvers:
        for name, *_ in COMPARED:
            s = 2 * EXPECTED_S[name] * args.repeats
            lines.append(f"{DESCRIBE[name]}, before and after (~{s:.0f} s)")
            total += s
        for name, *_ in LONG if args.long else []:
            lines.append(f"{DESCRIBE[name]}, after only (6-15 min)")
            total += EXPECTED_S[name]
    return lines, total


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--species", default="blowfly_mfi")
    ap.add_argument("--intervals", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--no-wingbeat", action="store_true")
    ap.add_argument("--no-maneuvers", action="store_true")
    ap.add_argument("--long", action="store_true",
                    help="also the minimum-time hop and yaw turn (6-15 min each)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    ins = vs.Insect.preset(args.species)

    def log(line):
        print(line, file=sys.stderr, flush=True)

    lines, total = plan(args)
    about = f"{total:.0f} s" if total < 180 else f"{total / 60:.0f} min"
    log(f"{ins.name}: will run, in about {about} on a 2-core machine:")
    for line in lines:
        log(f"  {line}")
    r = {"species": ins.name, "intervals": args.intervals, "repeats": args.repeats}
    if not args.no_wingbeat:
        log("optimal hovering wingbeat ...")
        r["wingbeat"] = w = wingbeat_figures(ins, args.intervals, args.repeats)
        r["aims"] = {"wingbeat_cold_s": {"aim": AIMS["wingbeat_cold_s"],
                                         "reached": w["cold"]["total_s"]},
                     "wingbeat_warm_s": {"aim": AIMS["wingbeat_warm_s"],
                                         "reached": w["warm_1pct_heavier"]["total_s"]}}
        for v in r["aims"].values():
            v["met"] = v["reached"] <= v["aim"]
    if not args.no_maneuvers:
        log("maneuvers (the hover trim first) ...")
        r["maneuvers"] = maneuver_figures(ins, args.repeats, args.long, log)
    if args.json:
        print(json.dumps(r, indent=2, default=str))
        return 0
    if "wingbeat" in r:
        print(f"{ins.name}: optimal hovering wingbeat, {args.intervals} intervals, "
              "Radau degree 3")
        for name, v in r["wingbeat"].items():
            print(f"  {name:18s} build {v['build_s']:6.3f} s + solve {v['solve_s']:6.3f} s = "
                  f"{v['total_s']:6.3f} s, {v['iterations']} IPOPT iterations")
        for name, v in r["aims"].items():
            print(f"  aim {name} <= {v['aim']} s: reached {v['reached']:.3f} s "
                  f"({'met' if v['met'] else 'NOT met'})")
    for name, v in r.get("maneuvers", {}).items():
        print(f"maneuver: {DESCRIBE[name]}")
        for when in ("before", "after"):
            if when in v:
                print(f"  {when:6s} {_line(v[when])}")
        if "ratio_after_before" in v:
            q, same = v["ratio_after_before"], v["same_result"]
            print("  after / before: " + ", ".join(f"{k} {x:.2f}" for k, x in q.items())
                  + f"; same wingbeats: {same['n_beats']}, cost differs by "
                  f"{same['cost_relative_difference']:.1e} (relative), end state by "
                  f"{same['end_state_max_difference']:.1e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
