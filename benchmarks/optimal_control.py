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
                   20 wingbeats, each by a new ManeuverProblem: before, as the maneuvers were
                   solved with interpreted derivatives (the 16-phase quadrature in CasADi's
                   virtual machine, corrected towards 128 phases; BEFORE below), and after,
                   as the default (the same
                   model and torque samples as compiled C with their first and second
                   derivatives, corrected towards 512 phases; --model fitted: the fitted
                   averaged model instead). The time is the problem's
                   construction and solve (not the hover trim, made once, nor the verification
                   and playback); the first construction of a vehicle's problem also fits and
                   compiles its model (~1 min), so it is done once before the timings and
                   reported apart ("first construction").
  maneuvers, after   the minimum-time hop (33 mm), 90 deg yaw turn and saccade (33 mm forward
                   with a 90 deg turn), and warm re-solves of the hop at its wingbeats after a
                   change of size (33 -> 30 mm) and of max_tilt (a limit: 60 -> 50 deg).
  --long           also the minimum-time hop, yaw turn and saccade as before (6-15 min each).
Each wingbeat figure is the best of --repeats runs, each maneuver figure too. Aims:
each maneuver in minimum time under 10 s, a warm re-solve under 2 s. What will run and about how
long it takes is printed first (on stderr); the maneuvers print their IPOPT iterations as they
go.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import vifs_sym as vs

AIMS = {"wingbeat_cold_s": 2.0, "wingbeat_warm_s": 0.5, "maneuver_s": 10.0, "resolve_s": 2.0}
# ManeuverProblem with the derivatives interpreted and a 128-phase correction
BEFORE = {"model": "quadrature", "compiled": False, "n_reference": 128,
          "correction_tol": 3e-3}
# measured on the 2-core machine (s per run), for the plan printed up front
EXPECTED_S = {"wingbeat": 5, "climb": 30, "hop_fixed": 5, "hop_min_time": 600, "yaw": 600,
              "saccade": 900, "first": 100}
EXPECTED_AFTER_S = {"climb": 12, "hop_fixed": 4, "hop_min_time": 65, "yaw": 225, "saccade": 255}
# the maneuvers timed before and after: (name, kind, size in m or rad, wingbeats or None)
COMPARED = [("climb", "climb", None, None), ("hop_fixed", "hop", 0.01, 20)]
AFTER = [("hop_min_time", "hop", None, None), ("yaw", "yaw", None, None),
         ("saccade", "saccade", None, None)]
DESCRIBE = {"climb": "climb 33 mm, minimum time", "hop_fixed": "hop 10 mm in 20 wingbeats",
            "hop_min_time": "hop 33 mm, minimum time", "yaw": "yaw 90 deg, minimum time",
            "saccade": "saccade (33 mm forward, 90 deg turn), minimum time"}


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


def maneuver_run(ins, trim, kind, size, n_beats, options: dict, what: str = "maneuver",
                 keep: bool = False) -> dict:
    """One maneuver by a new ManeuverProblem(**options): wall time of construction and solve,
    and what the optimiser did (NLP solves, correction rounds, IPOPT iterations and time,
    solver builds and the time they took). On a terminal a bar on stderr counts the IPOPT
    iterations (through the problem's progress callback). keep: also return the problem and
    the result (for warm re-solves)."""
    from analysis.maneuver_report import N_GUESS
    from analysis.progress import ProgressBar, closing
    from ocp.collocation import OCPError
    from ocp.maneuver import Maneuver, ManeuverProblem
    from ocp.maneuver_search import minimum_time

    man = Maneuver.standard(kind, ins, size)

    bar = ProgressBar.on_terminal(what, " it")
    made = {}

    def run():
        made["problem"] = problem = ManeuverProblem(ins, trim.u, trim.x, progress=bar,
                                                    **options)
        if n_beats is None:
            return minimum_time(problem, man, n_guess=N_GUESS[kind], verify=False)
        return problem.solve(man, n_beats)

    try:
        with closing(bar):
            wall, res = timed(run)
    except OCPError as e:  # a maneuver without a solution is a figure too
        return {"error": " ".join(str(e).split())}
    out = _figures(res, wall)
    if n_beats is None:
        mt = res.minimum_time
        out.update(time_problem_converged=mt["time_problem_converged"],
                   minimum_time_beats=mt["minimum_time_beats"])
    if keep:
        out.update(problem=made["problem"], result=res)
    return out


def _figures(res, wall: float) -> dict:
    solves = res.solves
    return {"wall_s": wall, "n_beats": res.n_beats, "cost": res.cost,
            "nlp_solves": len(solves), "iterations": res.iterations,
            "ipopt_s": res.solve_time,
            "corrections": sum(s.get("corrections") or 0 for s in solves),
            "solver_builds": sum(s.get("solver_builds") or 0 for s in solves),
            "build_s": sum(s.get("build_s") or 0.0 for s in solves),
            "x_end": res.x[-1].tolist()}


def resolves(ins, hop: dict, log) -> dict:
    """Warm re-solves of the minimum-time hop's problem at its wingbeats, each from the hop's
    optimum (its primal and dual values and corrections: ManeuverProblem.solve(warm=...)): a
    smaller hop, and a tighter tilt limit (data of the same NLP)."""
    import math

    from ocp.maneuver import Maneuver

    problem, res = hop.pop("problem"), hop.pop("result")
    out = {}
    man = Maneuver.standard("hop", ins, 0.030)
    wall, r = timed(lambda: problem.solve(man, res.n_beats, warm=res))
    out["size_33_to_30mm"] = _figures(r, wall)
    log(f"  re-solve, hop 30 mm in {res.n_beats} wingbeats from the 33 mm optimum: "
        f"{_line(out['size_33_to_30mm'])}")
    problem.max_tilt = math.radians(50)
    wall, r = timed(lambda: problem.solve(Maneuver.standard("hop", ins), res.n_beats,
                                          warm=res))
    out["max_tilt_60_to_50deg"] = _figures(r, wall)
    log(f"  re-solve, hop 33 mm, tilt within 50 deg: {_line(out['max_tilt_60_to_50deg'])}")
    return out


def best_run(runs: list[dict]) -> dict:
    ok = [r for r in runs if "error" not in r]
    return min(ok, key=lambda r: r["wall_s"]) if ok else runs[0]


def maneuver_figures(ins, repeats: int, long: bool, log, after_options: dict) -> dict:
    from ocp.maneuver import ManeuverProblem
    from ocp.trim import hover_trim

    trim = hover_trim(ins)
    out = {}
    # fit and compile the vehicle's model (kept in the cache), so the timings below are those
    # of any later run; a machine's first run pays this once per vehicle
    t_first, _ = timed(lambda: ManeuverProblem(ins, trim.u, trim.x, **after_options))
    out["first_construction_s"] = t_first
    log(f"  first construction of the problem (fit and compile, once per vehicle): "
        f"{t_first:.1f} s")
    for name, kind, size, n_beats in COMPARED:
        before, after = [], []
        for _ in range(repeats):  # alternate, so that both see the same machine load
            before.append(maneuver_run(ins, trim, kind, size, n_beats, BEFORE,
                                       what=f"{name}, before"))
            log(f"  {DESCRIBE[name]}, before: {_line(before[-1])}")
            after.append(maneuver_run(ins, trim, kind, size, n_beats, after_options,
                                      what=f"{name}, after"))
            log(f"  {DESCRIBE[name]}, after:  {_line(after[-1])}")
        b, a = best_run(before), best_run(after)
        fig = {"before": b, "after": a}
        if "error" not in a and "error" not in b:
            fig["ratio_after_before"] = {k: a[k] / b[k] for k in ("wall_s", "ipopt_s")
                                         if b[k] > 0}
            fig["same_result"] = {
                "n_beats": (a["n_beats"], b["n_beats"]),
                "cost_relative_difference": abs(a["cost"] - b["cost"]) / abs(b["cost"]),
                "end_state_max_difference": max(abs(p - q) for p, q in zip(
                    a["x_end"], b["x_end"], strict=True))}
        out[name] = fig
    for name, kind, size, n_beats in AFTER:
        out[name] = {"after": maneuver_run(ins, trim, kind, size, n_beats, after_options,
                                           what=name, keep=name == "hop_min_time")}
        log(f"  {DESCRIBE[name]}: {_line(out[name]['after'])}")
        if long:
            out[name]["before"] = maneuver_run(ins, trim, kind, size, n_beats, BEFORE,
                                               what=f"{name}, before")
            log(f"  {DESCRIBE[name]}, before: {_line(out[name]['before'])}")
    hop = out["hop_min_time"]["after"]
    if "error" not in hop:
        out["resolves"] = resolves(ins, hop, log)
    return out


def _line(v: dict) -> str:
    if "error" in v:
        return f"no solution: {v['error']}"
    tstar = ""
    if "time_problem_converged" in v:
        tstar = (f"T* = {v['minimum_time_beats']:.2f} wingbeats, "
                 if v["time_problem_converged"] else "free-horizon problem not converged, ")
    return (f"{v['n_beats']} wingbeats, {tstar}{v['wall_s']:.1f} s ({v['nlp_solves']} NLP "
            f"solves, "
            f"{v['corrections']} correction rounds, {v['iterations']} IPOPT iterations in "
            f"{v['ipopt_s']:.1f} s; {v['solver_builds']} solver builds, {v['build_s']:.1f} s)")


def plan(args) -> tuple[list[str], float]:
    lines, total = [], 0.0
    if not args.no_wingbeat:
        s = EXPECTED_S["wingbeat"] * args.repeats
        lines.append(f"optimal hovering wingbeat, cold / warm / kinematic (~{s:.0f} s)")
        total += s
    if not args.no_maneuvers:
        lines.append(f"first construction of the maneuver problem (up to ~{EXPECTED_S['first']} "
                     "s where the model is not fitted and compiled yet)")
        total += EXPECTED_S["first"]
        for name, *_ in COMPARED:
            s = (EXPECTED_S[name] + EXPECTED_AFTER_S[name]) * args.repeats
            lines.append(f"{DESCRIBE[name]}, before and after (~{s:.0f} s)")
            total += s
        for name, *_ in AFTER:
            s = EXPECTED_AFTER_S[name] + (EXPECTED_S[name] if args.long else 0)
            lines.append(f"{DESCRIBE[name]}{', before (6-15 min) and' if args.long else ''} "
                         f"after (~{EXPECTED_AFTER_S[name]} s)")
            total += s
        lines.append("two warm re-solves of the hop (a few s)")
    return lines, total


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--species", default="blowfly_mfi")
    ap.add_argument("--intervals", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--no-wingbeat", action="store_true")
    ap.add_argument("--no-maneuvers", action="store_true")
    ap.add_argument("--long", action="store_true",
                    help="also the minimum-time hop, yaw turn and saccade, derivatives interpreted "
                         "(6-15 min each)")
    ap.add_argument("--model", default="quadrature", choices=["quadrature", "fitted"],
                    help="the maneuvers' NLP model after (ocp.maneuver.ManeuverProblem)")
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
        r["maneuvers"] = maneuver_figures(ins, args.repeats, args.long, log,
                                          {"model": args.model})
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
    mans = r.get("maneuvers", {})
    if mans:
        print(f"maneuvers: first construction of the problem (fit and compile): "
              f"{mans['first_construction_s']:.1f} s")
    for name, v in mans.items():
        if name not in DESCRIBE:
            continue
        print(f"maneuver: {DESCRIBE[name]}")
        for when in ("before", "after"):
            if when in v:
                print(f"  {when:6s} {_line(v[when])}")
        if "ratio_after_before" in v:
            q, same = v["ratio_after_before"], v["same_result"]
            print("  after / before: " + ", ".join(f"{k} {x:.2f}" for k, x in q.items())
                  + f"; wingbeats after, before: {same['n_beats']}, cost differs by "
                  f"{same['cost_relative_difference']:.1e} (relative), end state by "
                  f"{same['end_state_max_difference']:.1e}")
    for name, v in mans.get("resolves", {}).items():
        print(f"warm re-solve of the minimum-time hop, {name}: {_line(v)}")
    if mans:
        worst = max((v["after"]["wall_s"] for k, v in mans.items()
                     if k in DESCRIBE and "wall_s" in v.get("after", {})), default=float("nan"))
        print(f"aim: every maneuver under {AIMS['maneuver_s']:g} s: slowest {worst:.1f} s "
              f"({'met' if worst <= AIMS['maneuver_s'] else 'NOT met'})")
        re = [v["wall_s"] for v in mans.get("resolves", {}).values()]
        if re:
            print(f"aim: a warm re-solve under {AIMS['resolve_s']:g} s: slowest "
                  f"{max(re):.1f} s ({'met' if max(re) <= AIMS['resolve_s'] else 'NOT met'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
