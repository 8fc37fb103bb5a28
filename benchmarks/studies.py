"""Benchmark: closed-loop Monte Carlo throughput, serial against Dask on 1 and 2 workers.

    python benchmarks/studies.py [--runs 64] [--controller lqr] [--duration 1.0]
                                 [--workers 1,2] [--no-serial] [--json]

In one process, the same study (analysis.montecarlo: --runs flights of vifs fly's hover
recovery with random starts, gusts, inertia mismatch and noise, the blowfly, onboard sensors):

  serial, rebuilt   a plain loop over the runs in this process, each run's ClosedLoop (and the
                    LQR's compiled loop) built for it, as one `vifs fly` per run would
                    (the design made once before, as the compiled-code cache is warm; the
                    baseline every ratio is taken against)
  serial, rerun     the same loop over the runs with the loop built once and rerun with each
                    run's numbers (ClosedLoop.rerun: what a study's worker does)
  dask, N workers   analysis.study.run_study on a LocalCluster of N single-threaded worker
                    processes, from the cluster's start to the last row written (each worker
                    designs and builds its loop once: that is in the time)

--no-serial skips both serial loops (for a large study: ratios against 1 worker only).
Printed: the wall time, runs per second and per second per core (per worker), the speed-up
against the serial rebuilt loop and against 1 worker, and whether every study's rows are the
same (they must be: each run's draws come from its own seed). The aim: 2 workers at
least 1.7x faster than 1 on a 2-core machine for 64 tasks. Machine load changes every figure;
compare ratios within one run of this script.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time


def _rows(rows):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=64)
    ap.add_argument("--controller", default="lqr", choices=["lqr", "mpc"])
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--no-serial", action="store_true")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)

    import vifs_sym as vs
    from analysis.closed_loop import ClosedLoop
    from analysis.compiled_loop import CompiledLoop
    from analysis.montecarlo import evaluate, make_montecarlo, scenario_of
    from analysis.study import read_table, run_study

    study = make_montecarlo("blowfly_mfi", [], a.runs, [a.controller], duration=a.duration)
    ins = vs.Insect.load("blowfly_mfi")
    say = (lambda *m: print(*m, file=sys.stderr)) if a.json else print
    say(f"{a.runs} runs of {a.duration:g} s, {a.controller.upper()}, onboard feedback; "
        f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    results = {}

    serial_rows = []
    if not a.no_serial:
        # the design once (what the warm cache and a worker's first run pay once)
        base = ClosedLoop(ins, scenario_of(study.tasks[0], study.setup))
        design = base.design

        def rebuilt(task):
            loop = ClosedLoop(ins, scenario_of(task, study.setup), design=design)
            return (CompiledLoop(loop) if a.controller == "lqr" else loop).fly()

        t0 = time.perf_counter()
        for task in study.tasks:
            rebuilt(task)
        results["serial_rebuilt"] = {"wall_s": time.perf_counter() - t0, "workers": 1}
        say(f"  serial, rebuilt: {results['serial_rebuilt']['wall_s']:.1f} s")
        t0 = time.perf_counter()
        for task in study.tasks:
            serial_rows.append({**task, **evaluate(task, study.setup)})
        results["serial_rerun"] = {"wall_s": time.perf_counter() - t0, "workers": 1}
        say(f"  serial, rerun: {results['serial_rerun']['wall_s']:.1f} s")

    tables = {}
    for n in (int(w) for w in a.workers.split(",")):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            r = run_study(study, tmp, workers=n)
            wall = time.perf_counter() - t0
            tables[n] = read_table(r.table)[1]
        results[f"dask_{n}"] = {"wall_s": wall, "workers": n, "failed": r.failed}
        say(f"  dask, {n} worker(s): {wall:.1f} s")
    same = len({json.dumps(_rows(t), sort_keys=True) for t in tables.values()}) == 1
    if tables and serial_rows:  # and the serial loop's outputs, through the table's text
        t = next(iter(tables.values()))
        same = same and all(r[o] == s[o] for r, s in zip(t, serial_rows, strict=True)
                           for o in study.outputs)
    ref = results.get("serial_rebuilt", {}).get("wall_s")
    one = results.get("dask_1", {}).get("wall_s")
    for v in results.values():
        v["runs_per_s"] = a.runs / v["wall_s"]
        v["runs_per_s_per_core"] = v["runs_per_s"] / v["workers"]
        v["speedup_vs_serial_rebuilt"] = ref / v["wall_s"] if ref else None
        if one:
            v["speedup_vs_1_worker"] = one / v["wall_s"]
    out = {"runs": a.runs, "controller": a.controller, "duration_s": a.duration,
           "results": results, "rows_identical": same}
    if a.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"\n{'':22}{'wall s':>9}{'runs/s':>9}{'/core':>9}{'vs serial':>11}{'vs 1 w.':>9}")
    for k, v in results.items():
        print(f"{k:22}{v['wall_s']:9.2f}{v['runs_per_s']:9.2f}{v['runs_per_s_per_core']:9.2f}"
              + (f"{v['speedup_vs_serial_rebuilt']:10.2f}x" if ref else f"{'-':>11}")
              + (f"{v['speedup_vs_1_worker']:8.2f}x" if one else ""))
    print(f"rows identical serially and on every worker count: {same}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
