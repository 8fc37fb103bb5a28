"""`vifs sweep` and `vifs montecarlo`: the studies' commands (analysis.study, sweep, montecarlo)."""

from __future__ import annotations

import logging
import math
import sys
from pathlib import Path

from vifs_sym.params import schema

from . import cli
from .cli import EXIT_OK, PROG, UsageError, _cut, _emit, _key_values, _number, _positive_int
from .io import save_figure, write_json
from .progress import closing
from .study import StudyError, check_resume, run_study

MAX_TASKS = 100_000


def _study_options(p, default_out: str) -> None:
    g = p.add_argument_group("where and how the study runs")
    g.add_argument("--out", metavar="DIR", default=default_out,
                   help=f"the study's directory: results.csv (one row per task, written as "
                        f"each arrives), manifest.json and the plots (default {default_out})")
    g.add_argument("--workers", metavar="N", default=None, type=_positive_int(1, 1024),
                   help="worker processes of the local Dask cluster (default: one per core)")
    g.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run on an existing Dask cluster instead (e.g. tcp://host:8786); its "
                        "workers must have vifs-sym installed, and share VIFS_CACHE_DIR where "
                        "they share a file system")
    g.add_argument("--resume", action="store_true",
                   help="continue the study in --out: compute only the tasks without a row")


def add_commands(sub, common) -> None:
    from .sweep import EVALUATIONS

    p = sub.add_parser(
        "sweep", parents=[common], help="a parameter study: a grid or random sample over "
                                        "preset fields, on Dask",
        description="Evaluate the vehicle at every point of a grid (or a random sample) over "
                    "preset fields, in parallel on a local Dask cluster (one worker per core) "
                    "or an existing one (--scheduler). Each point is one evaluation: forces "
                    "(the preset's own wingbeat), trim (hover trim: kinematics, hover power "
                    "per mass), stability (the trim, the averaged model's eigenvalues per "
                    "subsystem and their margins, the Floquet multipliers' largest modulus) or "
                    "wingbeat (the optimal free wingbeat against the best kinematics-family "
                    "one). Rows are written to DIR/results.csv as they arrive (a point that "
                    "fails is a row with its reason); an interrupted study continues with "
                    "--resume. Plots: the outputs over one varied field (lines), a heat map "
                    "over two, eigenvalue loci for stability.")
    p.add_argument("--vary", metavar="SECTION.KEY=A:B:N|V1,V2,..", action="append",
                   default=[], required=True,
                   help="a preset field to vary, in the preset's units: N points from A to B, "
                        "or the listed values (A:B with --sample: a range to draw from); "
                        "repeatable (the grid is every combination)")
    p.add_argument("--eval", dest="evaluation", default="trim", choices=list(EVALUATIONS),
                   help="what each point computes (default trim)")
    p.add_argument("--outputs", metavar="NAME,...", default=None,
                   help="the outputs to keep (default: all of the evaluation's; "
                        + "; ".join(f"{k}: {', '.join(v[:4])}{', ...' if len(v) > 4 else ''}"
                                    for k, v in EVALUATIONS.items()) + ")")
    p.add_argument("--sample", metavar="N", default=None, type=_positive_int(1, MAX_TASKS),
                   help="N random points instead of the grid, each field uniform in its range "
                        "or among its values")
    p.add_argument("--seed", metavar="N", default=0, type=_positive_int(0),
                   help="seed of --sample (default 0)")
    p.add_argument("--plot", metavar="OUTPUT", default=None,
                   help="the output to plot (default: the first kept; the heat map shows one)")
    _study_options(p, "sweep")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser(
        "montecarlo", parents=[common],
        help="closed-loop Monte Carlo of vifs fly's hover recovery, on Dask",
        description="N closed-loop flights of vifs fly's scenario (hover recovery, onboard "
                    "sensors by default), each with a random start, gust, sensor noise and "
                    "model mismatch drawn from the distributions below (one seed per run, "
                    "the draws kept in the table), flown by each controller on the same "
                    "draws. Prints the success rate (recovered, not diverged) with its 95 %% "
                    "Wilson interval and the distributions of recovery time, peak torque and "
                    "position RMS error; writes DIR/results.csv, summary.json, "
                    "montecarlo.png and DIR/worst/*.json, the worst runs, each flown again "
                    "by vifs fly --replay FILE. About 1 s per run of 1 s on a core (LQR, "
                    "compiled end to end; the MPC ~1.5 s), plus ~10 s per worker to design "
                    "the loop.")
    p.add_argument("--runs", metavar="N", default=100, type=_positive_int(1, MAX_TASKS),
                   help="random runs (default 100), each flown by every controller")
    p.add_argument("--controller", default="lqr,mpc", metavar="LIST",
                   help="comma-separated controllers: lqr, mpc (default lqr,mpc)")
    p.add_argument("--feedback", choices=["onboard", "mocap", "truth"], default="onboard",
                   help="as vifs fly (default onboard)")
    p.add_argument("--duration", metavar="S", default=1.0, type=_number(
        lambda x: 0 < x <= 10, "a number of s in (0, 10]"), help="each flight (default 1 s)")
    p.add_argument("--start-spread", metavar="K=V,...", default=None,
                   help="the start's deviations, each uniform in +-V, units as vifs fly "
                        "--start (default roll=15,pitch=15,x=5,y=5,z=5; 'none' for hover)")
    p.add_argument("--gust-spread", metavar="SPEED", default=0.3, type=_number(
        lambda x: 0 <= x <= 5, "a peak speed from 0 to 5 m/s"),
                   help="the gust's peak speed is uniform in [0, SPEED] m/s, its horizontal "
                        "direction uniform, its start uniform in 0.05-0.3 s, 50 ms long "
                        "(default 0.3; 0: no gust)")
    p.add_argument("--mismatch-spread", metavar="K=V,...", default=None,
                   help="relative changes of mass and inertia, each uniform in +-V (default "
                        "inertia=0.1; 'none' for the nominal vehicle)")
    p.add_argument("--noise", metavar="SCALE", default=1.0, type=_number(
        lambda x: 0 <= x <= 1000, "a number from 0 to 1000"),
                   help="sensor noise as a multiple of the filter's levels (default 1)")
    p.add_argument("--seed", metavar="N", default=0, type=_positive_int(0),
                   help="the study's seed; each run's is drawn from it (default 0)")
    p.add_argument("--worst", metavar="K", default=5, type=_positive_int(0, 1000),
                   help="replay files of the K worst runs per controller (default 5)")
    _study_options(p, "montecarlo")
    p.set_defaults(func=cmd_montecarlo)


# --- running a study ---------------------------------------------------------------------------


def _run(args, study, what: str):
    """run_study with the CLI's progress bar and errors; an interrupt says what is kept."""
    if len(study.tasks) > MAX_TASKS:
        raise UsageError(f"the study has {len(study.tasks)} tasks; expected at most "
                         f"{MAX_TASKS} (fewer --vary points or --runs)")
    out = cli._out_dir(args.out)
    bar = cli._progress(args, what, unit="task")
    if args.resume:  # a directory of another study is refused before anything is said
        try:
            check_resume(out, study)
        except StudyError as e:
            raise UsageError(str(e)) from e
    if not args.json:
        where = args.scheduler or f"{args.workers or 'one per core'} local worker(s)"
        print(f"{PROG}: {what}: {len(study.tasks)} tasks on {where}, rows to "
              f"{out / 'results.csv'}", file=sys.stderr)
    logging.getLogger("distributed").setLevel(logging.ERROR)
    try:
        with closing(bar):
            return run_study(study, out, workers=args.workers, scheduler=args.scheduler,
                             resume=args.resume, progress=bar)
    except StudyError as e:
        raise UsageError(str(e)) from e
    except KeyboardInterrupt:
        from .study import read_table

        kept = len(read_table(out / "results.csv")[1]) if (out / "results.csv").is_file() else 0
        print(f"{PROG}: {what} stopped: {kept} of {len(study.tasks)} rows kept in "
              f"{out / 'results.csv'}; the same command with --resume computes the rest",
              file=sys.stderr)
        raise


def _vary(texts: list[str]) -> dict:
    from .sweep import parse_vary

    fields = {f"{f.section}.{f.key}": f for f in schema()}
    vary = {}
    for text in texts:
        try:
            key, spec = parse_vary(text)
        except ValueError as e:
            raise UsageError(str(e)) from e
        f = fields.get(key)
        if f is None:
            import difflib

            close = difflib.get_close_matches(key, list(fields), n=1, cutoff=0.8)
            raise UsageError(f"--vary: unknown parameter {_cut(key)!r}; "
                             + (f"did you mean {close[0]}?" if close
                                else "expected a preset field such as wing.length_mm"))
        if f.kind != "float" or f.size != 1:
            raise UsageError(f"--vary {key}: a {'list' if f.size > 1 else f.kind} field; "
                             "expected a field of one number")
        values = spec.get("values") or list(spec["range"])
        for v in values:
            if not f.lo <= v <= f.hi:
                raise UsageError(f"--vary {key}: {v:g} is out of range; expected {f.unit} "
                                 f"between {f.lo:g} and {f.hi:g}")
        if key in vary:
            raise UsageError(f"--vary {key}: given twice")
        vary[key] = spec
    return vary


def cmd_sweep(args) -> int:
    from .study_plots import eigenvalue_loci_figure, sweep_figure
    from .sweep import make_sweep

    cli.load_insect(args.species, args.set)  # the base vehicle: bad --species/--set first
    vary = _vary(args.vary)
    outputs = None if args.outputs is None else [o.strip() for o in args.outputs.split(",")]
    try:
        study = make_sweep(args.species or cli.DEFAULT_SPECIES, args.set, vary, args.evaluation,
                           outputs, sample=args.sample, seed=args.seed)
    except ValueError as e:
        raise UsageError(str(e)) from e
    plot = args.plot or study.outputs[0]
    if plot not in study.outputs:
        raise UsageError(f"--plot: {plot!r} is not a kept output; expected one of "
                         f"{', '.join(study.outputs)}")
    r = _run(args, study, "sweep")
    written = [r.table, r.directory / "manifest.json"]
    keys = list(vary)
    written.append(save_figure(r.directory / "sweep.png",
                               sweep_figure(r.rows, keys, plot, args.sample is None), dpi=120))
    if args.evaluation == "stability":
        written.append(save_figure(r.directory / "eigenvalues.png",
                                   eigenvalue_loci_figure(r.rows, keys[0]), dpi=120))
    record = {"study": "sweep", "tasks": len(study.tasks), "computed": r.computed,
              "failed": r.failed, "wall_s": r.wall_s, "workers": r.workers,
              "directory": str(r.directory), "rows": r.rows}
    text = [f"sweep of {', '.join(keys)} ({args.evaluation}): {len(r.rows)} rows, {r.failed} "
            f"failed, {r.computed} computed now in {r.wall_s:.1f} s on {r.workers} worker(s)"]
    for row in r.rows[:20]:
        ins = "  ".join(f"{k}={row[k]:g}" for k in keys)
        val = row.get(plot)
        text.append(f"  {ins}  {plot} = "
                    + (f"{val:.5g}" if isinstance(val, float) else str(row["error"] or val)))
    if len(r.rows) > 20:
        text.append(f"  ... ({len(r.rows) - 20} more in the table)")
    text.append("wrote " + ", ".join(str(p) for p in written))
    _emit(args, record, "\n".join(text))
    return EXIT_OK


def _spread(option: str, text: str | None, known: dict, default):
    if text is None:
        return None if default is None else dict(default)
    if text.strip() == "none":
        return {}
    kv = _key_values(option, text, known)
    for k, v in kv.items():
        if v < 0:
            raise UsageError(f"{option}: {k} = {v:g}; expected a spread >= 0")
    return kv


def cmd_montecarlo(args) -> int:
    from .closed_loop import MISMATCH_KEYS
    from .montecarlo import (
        START_UNITS,
        format_summary,
        make_montecarlo,
        replay_record,
        summarize,
        worst,
    )
    from .study_plots import montecarlo_figure

    cli.load_insect(args.species, args.set)
    controllers = [c.strip() for c in args.controller.split(",")]
    for c in controllers:
        if c not in ("lqr", "mpc"):
            raise UsageError(f"--controller: {_cut(c)!r}; expected lqr, mpc or both (lqr,mpc)")
    if len(set(controllers)) != len(controllers):
        raise UsageError(f"--controller: {args.controller!r} names a controller twice")
    start = _spread("--start-spread", args.start_spread,
                    {n: "deg, mm, cm/s or rad/s" for n in START_UNITS}, None)
    for k, v in (start or {}).items():
        limit = cli._START_LIMITS[k]
        if v > limit:
            raise UsageError(f"--start-spread: {k} = {v:g}; expected at most {limit:g}")
    mismatch = _spread("--mismatch-spread", args.mismatch_spread,
                       {k: "a relative change" for k in ("mass", "inertia")}, None)
    for k, v in (mismatch or {}).items():
        if not v < 0.5:
            raise UsageError(f"--mismatch-spread: {k} = {v:g}; expected a relative change "
                             "below 0.5")
    assert set(mismatch or {}) <= set(MISMATCH_KEYS)
    study = make_montecarlo(args.species or cli.DEFAULT_SPECIES, args.set, args.runs,
                            controllers, feedback=args.feedback, duration=args.duration,
                            seed=args.seed, start_spread=start, gust_speed=args.gust_spread,
                            mismatch_spread=mismatch, noise_scale=args.noise)
    r = _run(args, study, "montecarlo")
    summary = summarize(r.rows)
    worst_dir = r.directory / "worst"
    written = [r.table, r.directory / "manifest.json"]
    replays = []
    if args.worst:
        worst_dir.mkdir(exist_ok=True)
        for c in controllers:
            for row in worst(r.rows, c, args.worst):
                path = worst_dir / f"{c}_run{row['run']}.json"
                write_json(path, {**replay_record(row, study.setup),
                                  "row": {k: row[k] for k in study.columns}})
                replays.append(str(path))
    written.append(write_json(r.directory / "summary.json",
                              {"summary": summary, "distributions": study.describe,
                               "worst": replays}))
    written.append(save_figure(r.directory / "montecarlo.png", montecarlo_figure(r.rows),
                               dpi=120))
    record = {"study": "montecarlo", "runs": args.runs, "tasks": len(study.tasks),
              "computed": r.computed, "failed": r.failed, "wall_s": r.wall_s,
              "workers": r.workers, "directory": str(r.directory), "summary": summary,
              "worst": replays}
    text = (f"Monte Carlo: {args.runs} runs x {', '.join(controllers)} ({args.feedback} "
            f"feedback, {args.duration:g} s each): {r.computed} flown now in {r.wall_s:.1f} s "
            f"on {r.workers} worker(s)\n" + format_summary(summary)
            + (f"\nworst runs: vifs fly --replay {replays[0]} (and {len(replays) - 1} more in "
               f"{worst_dir})" if replays else "")
            + "\nwrote " + ", ".join(str(p) for p in written))
    _emit(args, record, text)
    return EXIT_OK


def load_replay(path: str) -> tuple:
    """(insect, Scenario) of a replay file of vifs montecarlo; UsageError names what is
    wrong."""
    import json

    from .montecarlo import REPLAY_FORMAT, scenario_of

    p = Path(path)
    if not p.is_file():
        raise UsageError(f"--replay: {_cut(path)!r} is not a file; expected a worst/*.json of "
                         "vifs montecarlo")
    try:
        rec = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise UsageError(f"--replay: {_cut(path)!r} is not JSON ({e})") from None
    if not isinstance(rec, dict) or rec.get("format") != REPLAY_FORMAT:
        raise UsageError(f"--replay: {_cut(path)!r} has format "
                         f"{rec.get('format') if isinstance(rec, dict) else None!r}; expected "
                         f"{REPLAY_FORMAT!r} (a worst/*.json of vifs montecarlo)")
    ins = cli.load_insect(rec["species"], [tuple(s) for s in rec["set"]])
    try:
        sc = scenario_of(rec["task"], rec["setup"])
        sc.check()
    except (KeyError, TypeError, ValueError) as e:
        raise UsageError(f"--replay: {_cut(path)!r}: the run is not usable ({e})") from None
    if not all(math.isfinite(v) for v in sc.start.values()):
        raise UsageError(f"--replay: {_cut(path)!r}: the start is not finite")
    return ins, sc
