"""Tracking a planned maneuver in the closed loop: NMPC (both prediction models) against the
LQR with the plan's feedforward (docs/control.md, "Nonlinear MPC").

    python -m analysis.tracking_study [--feedback truth,mocap,onboard] [--duration 0.45]
                                      [--cases climb:5:10,climb:5:30,hop:3:30,yaw:10:30]
                                      [--plan-models averaged,exact] [--json out.json]

Each case KIND:SIZE:BEATS is planned by ocp.maneuver.ManeuverProblem (the averaged model from
the hover trim, minimum effort in BEATS wingbeats; SIZE in mm, deg for yaw), turned into the
loop's reference by each plan model (analysis.closed_loop.planned_maneuver: "averaged", the
acceleration-matching projection onto the axes, ocp.tracking.plan_reference; "exact", the plan
solved on the exact one-wingbeat map near it, ocp.exact_plan, made once per feedback's design
and printed with its solve time, open-loop end error and peak torque) and flown from hover for
--duration s (the plan, then hover at its end state) by each controller, with each feedback.
Printed per flight: the tracking error against the plan at the
wingbeat boundaries (position RMS and max, attitude RMS and max), what was flown against what
was planned, the peak commanded torque against the limit and the time saturated, the
controller's time per wingbeat (median, 99th percentile; on a shared machine these vary by 2x
with the load). One design model per feedback is shared by all its flights.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import vifs_sym as vs
from ocp.exact_plan import PLAN_MODELS

from .closed_loop import ClosedLoop, ManeuverSpec, Scenario

CONTROLLERS = {"LQR + plan": {"controller": "lqr"},
               "NMPC wingbeat": {"controller": "nmpc", "nmpc_prediction": "wingbeat"},
               "NMPC averaged": {"controller": "nmpc", "nmpc_prediction": "averaged"}}


def plan_file(insect, kind: str, size: float, beats: int, directory) -> str:
    """The plan of one case written where a ManeuverSpec can read it (x, z_rad)."""
    from ocp.maneuver import Maneuver, ManeuverProblem
    from ocp.trim import hover_trim

    from .io import write_json

    trim = hover_trim(insect)
    problem = ManeuverProblem(insect, trim.u, trim.x)
    si = math.radians(size) if kind == "yaw" else size * 1e-3
    res = problem.solve(Maneuver.standard(kind, insect, si), beats)
    path = directory / f"plan_{kind}_{size:g}_{beats}.json"
    write_json(path, {"result": {"maneuver": res.maneuver.to_dict(), "x": res.x.tolist(),
                                 "z_rad": res.z.tolist()}})
    return str(path)


def fly_case(insect, plan: str, feedback: str, duration: float, design, controllers,
             plan_model: str = "averaged", planned=None):
    """Each controller flies the plan file's maneuver (with plan_model's reference; planned:
    that reference made already on this feedback's design)."""
    rows = {}
    spec = ManeuverSpec(plan_file=plan, plan_model=plan_model)
    for label, opts in controllers.items():
        sc = Scenario(feedback=feedback, duration=duration, start={}, maneuver=spec, **opts)
        loop = ClosedLoop(insect, sc, design=design, plan=planned)
        design, planned = loop.exact, loop.plan
        r = loop.fly()
        s = r.summary
        tr = s["tracking"]
        rows[label] = {
            "diverged": s["diverged"],
            "position_rms_mm": tr["position_rms_m"] * 1e3,
            "position_max_mm": tr["position_max_m"] * 1e3,
            "attitude_rms_deg": tr["attitude_rms_deg"], "attitude_max_deg": tr["attitude_max_deg"],
            "flown": tr["flown_change"], "planned": tr["planned_change"],
            "peak_torque_uNm": s["peak_torque_commanded_Nm"] * 1e6,
            "torque_limit_uNm": s["torque_limit_Nm"] * 1e6,
            "saturated_ms": s["saturated_time_s"] * 1e3,
            "controller_median_ms": s["controller_median_s"] * 1e3,
            "controller_p99_ms": s["controller_p99_s"] * 1e3,
            "qp_failures": s.get("nmpc_qp_failures"),
            "projection_lost": s["plan"]["projection_lost"]}
    return rows, design, planned


def _change(c: dict) -> str:
    parts = [f"{k[1]} {c[k] * 1e3:+.2f} mm" for k in ("dx_m", "dy_m", "dz_m")
             if abs(c[k]) > 2e-4]
    if abs(c["dyaw_rad"]) > math.radians(0.5):
        parts.append(f"yaw {math.degrees(c['dyaw_rad']):+.1f} deg")
    return ", ".join(parts) or "-"


def plan_line(case: str, fb: str, plan) -> str:
    """The exact plan's figures: solve, open-loop check (ocp.exact_plan.check_plan)."""
    st, c = plan.stats, plan.check
    sim = c["simulator"]
    return (f"{case} ({fb}): exact plan of {plan.n_beats} wingbeats ({plan.n_plan} + hover) in "
            f"{c['solve_s']:.1f} s, {st.iterations} SQP iterations "
            f"({st.outcome}; map {st.model_s:.1f} s, QP {st.qp_s:.1f} s); torque beyond "
            f"{plan.torque_margin:g} x limit {st.slack_max * 100:.1f} % of it; open loop on "
            f"the Simulator: end error {sim['end']['position_m'] * 1e3:.2g} mm, "
            f"{math.degrees(sim['end']['attitude_rad']):.2g} deg, peak torque "
            f"{sim['peak_torque_Nm'] * 1e6:.2f} of {sim['torque_limit_Nm'] * 1e6:g} uN m")


def report(results: dict) -> str:
    lines = ["| case | feedback | controller | position RMS / max (mm) | attitude RMS / max "
             "(deg) | flown (planned) | peak torque (uN m), saturated | controller median / "
             "p99 (ms) |", "|---|---|---|---|---|---|---|---|"]
    for case, by_fb in results.items():
        for fb, rows in by_fb.items():
            for label, r in rows.items():
                lines.append(
                    f"| {case} | {fb} | {label} | {r['position_rms_mm']:.2f} / "
                    f"{r['position_max_mm']:.2f} | {r['attitude_rms_deg']:.2f} / "
                    f"{r['attitude_max_deg']:.2f} | {_change(r['flown'])} "
                    f"({_change(r['planned'])}) | {r['peak_torque_uNm']:.2f} of "
                    f"{r['torque_limit_uNm']:g}, {r['saturated_ms']:.1f} ms | "
                    f"{r['controller_median_ms']:.2f} / {r['controller_p99_ms']:.2f}"
                    + (f", {r['qp_failures']} QPs unfinished" if r["qp_failures"] else "")
                    + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    import tempfile
    from pathlib import Path

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--feedback", default="truth")
    ap.add_argument("--duration", type=float, default=0.45)
    ap.add_argument("--cases", default="climb:5:10,climb:5:30,hop:3:30,yaw:10:30")
    ap.add_argument("--controllers", default=",".join(CONTROLLERS))
    ap.add_argument("--plan-models", default="averaged",
                    help="averaged, exact or both (comma-separated)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    ins = vs.Insect.preset("blowfly_mfi")
    controllers = {k: CONTROLLERS[k] for k in args.controllers.split(",")}
    models = args.plan_models.split(",")
    for m in models:
        if m not in PLAN_MODELS:
            ap.error(f"--plan-models: {m!r}; expected {', '.join(PLAN_MODELS)}")
    results, t0 = {}, time.perf_counter()
    designs: dict = {}
    plan_lines = []
    with tempfile.TemporaryDirectory() as tmp:
        for case in args.cases.split(","):
            kind, size, beats = case.split(":")
            print(f"planning {case} ...", file=sys.stderr, flush=True)
            t_plan = time.perf_counter()
            plan = plan_file(ins, kind, float(size), int(beats), Path(tmp))
            print(f"  planned in {time.perf_counter() - t_plan:.1f} s", file=sys.stderr,
                  flush=True)
            for m in models:
                label = case if len(models) == 1 else f"{case} {m}"
                results[label] = {}
                first = None  # the exact plan is solved once, on the first feedback's design
                for fb in args.feedback.split(","):
                    print(f"  flying {label}, {fb} feedback ...", file=sys.stderr, flush=True)
                    if first is not None and designs.get(fb) is None:
                        designs[fb] = ClosedLoop(ins, Scenario(feedback=fb, controller="lqr",
                                                               start={})).exact
                    given = None if first is None else first.on(designs[fb].states)
                    rows, designs[fb], planned = fly_case(
                        ins, plan, fb, args.duration, designs.get(fb), controllers, m, given)
                    results[label][fb] = rows
                    if m == "exact":
                        if first is None:
                            first = planned
                            plan_lines.append(plan_line(case, fb, planned))
                            print("  " + plan_lines[-1], file=sys.stderr, flush=True)
                        for r in rows.values():
                            r["plan"] = planned.to_dict()
    print(report(results))
    if plan_lines:
        print("\n" + "\n".join(plan_lines))
    print(f"\n({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    if args.json:
        from .io import write_json

        write_json(Path(args.json), {"cases": results, "duration_s": args.duration})
    return 0


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["CONTROLLERS", "fly_case", "main", "plan_file", "plan_line", "report"]
