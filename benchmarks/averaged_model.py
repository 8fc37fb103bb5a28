"""Benchmark: the averaged model's phase quadrature, its error over the maneuver envelope, its cost.

    python benchmarks/averaged_model.py [--species blowfly_mfi] [--points 300] [--seed 12]
                                        [--reference 2048] [--compile 8,16] [--no-cost]
                                        [--no-accuracy] [--fitted 3,4] [--json]

The averaged model (vifs_sym.averaging) is the mean over one wingbeat of the full prescribed-
kinematics model at a frozen body state. Its mean wrench (the rows of xdot_mean for the body's
velocity and angular velocity are the mean wrench / mass and / inertia plus terms that do not
depend on the phase, so their error is the wrench's) is measured here, at a seeded random sample
of the envelope the maneuvers use, around the hover trim (ocp.trim.hover_trim):

  body state    roll, pitch within 30 deg; each velocity component within 1 m/s; each rate within
                20 rad/s (a fast yaw turn; the maneuvers allow 0.2 rad per wingbeat, 30 rad/s);
                a second, gentle envelope: 0.25 m/s and 5 rad/s
  controls      each of the 8 control parameters (vifs_sym.controls) around the hover's:
                amplitude 15 deg, offset 10 deg, mid-stroke angle of attack 10 deg, rotation
                timing 20 deg (the maneuvers' max_rotation_timing), inside control_bounds and
                the stroke reach

Accuracy: the error of each quadrature against the --reference-phase rectangle rule, per wrench
component as a fraction of the weight (forces / m g, torques / m g L), max and RMS over the
sample. Quadratures, each with n evaluations of the full model per wingbeat:

  uniform           the rectangle rule over n equally spaced phases (the current model)
  gauss-halfstroke  Gauss-Legendre, n/2 points on each half-stroke, split at the stroke
                    reversals (phases 0 and 1/2 for every stroke shape: kinematics.py)
  gauss-flip        Gauss-Legendre, n/6 points on each of six pieces split at the reversals and
                    at each wing's rotation flips (rotation angle 0: phase -delta / 2 pi mod 1/2)
  gauss-meanflip    Gauss-Legendre, n/4 points on each of four pieces split at the reversals and
                    at the mean of the two wings' flips (the same pieces for symmetric timing)
  gauss-located     Gauss-Legendre split at the reversals and at the phases where either wing's
                    chordwise air velocity u_c changes sign (FlightModel.chord_velocity, found
                    numerically), about n points in all, in proportion to the pieces' lengths
                    (vifs_sym.averaging.located_wingbeat_means); numbers, not yet a
                    differentiable model

and the differentiable located model, AveragedModel(quadrature="located"):
the same pieces as one SX Function of (x, u, p, rule), its rule located at the point itself
("located-model"), and located at a neighbouring point ("located-model, stale": the rule
located at x - dx, u - du, |dv_i| <= 0.1 m/s, |dw_i| <= 2 rad/s, |dz_i| <= 2 deg, about what
changes between two refreshes of a maneuver NLP's rules), its breaks moved to the point by the
model's Newton step on u_c;

and two diagnostics: the reference's half (--reference / 2 phases) against it (a bound on the
reference's own error: past the phases that resolve the 1 cm/s smoothing the rule converges
fast), and the uniform
rule with the rotational force switched off (c_hat = 0), which shows what limits the order.

Cost: evaluation, Jacobian of xdot and Hessian of sum(xdot^2) w.r.t. (x, z) of the averaged
dynamics (12 body states, 8 control parameters) with the uniform rule, as SX (the expanded
graph: what the maneuver NLP uses) and MX (a map of the full model's SX Function over the
phases), interpreted and compiled to C (vifs_sym.cache.compile_function, -O1: as fast as -O3 here
at a fifth of the compile time), per point of a batch of 90 envelope points (one mapped call: a
30-wingbeat maneuver's collocation points, and no Python overhead per point), as ratios to the
16-phase SX model in the same process.
The located model (n = 16, 24, 32) is timed the same way, its rule a parameter per point
(located once per batch: the time per point is printed apart).
--fitted DEGREES: the fitted averaged model (vifs_sym.fitted, the mean
wrench as a polynomial of each degree, fitted to 256-phase means as the maneuvers fit it) over
its own box, the maneuvers' envelope (FitBox.for_maneuvers: each velocity component within
0.5 L f, each rate within the maneuvers' 0.2 rad per wingbeat, amplitude -50..+85 deg, offset
+-15 deg, angle of attack -40..+50 deg, rotation timing +-20 deg), against the
--reference-phase rule at --points points not fitted at, with the 16- and 512-phase uniform
rules on the same points; and the cost of its dynamics interpreted and compiled, as above.
The placement of the nodes does not change the cost: a quadrature of n nodes costs n model
evaluations and the same derivative graph. Compiling takes ~10-20 s per function and n = 16
(once; cached in VIFS_CACHE_DIR); --compile chooses the n that are compiled.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import casadi as ca
import numpy as np

import vifs_sym as vs
from vifs_sym.averaging import (
    AveragedModel,
    flow_reversals,
    gauss_legendre_pieces,
    located_phase_rule,
)
from vifs_sym.body import BODY
from vifs_sym.cache import compile_function
from vifs_sym.controls import ControlMap, control_bounds, stroke_extents

NS = (8, 12, 16, 24, 32, 64)
COMPONENTS = ("force_x", "force_y", "force_z", "torque_x", "torque_y", "torque_z")
# half-widths of the sampled control box around the hover's (amplitude, offset, aoa_mid,
# rotation_phase per wing), rad
CONTROL_BOX = np.radians([15.0, 10.0, 10.0, 20.0] * 2)
ENVELOPES = {"full": (1.0, 20.0), "gentle": (0.25, 5.0)}  # (m/s, rad/s) per component
LOCATED_NS = (16, 24, 32)  # points of the differentiable located model
STALE = (0.1, 2.0, np.radians(2.0))  # m/s, rad/s, rad: the rule's offset in "stale"
BATCH = 90  # points per timed call: a 30-wingbeat maneuver's collocation points


def sample(ins, trim, n_points: int, speed: float, rate: float, rng) -> list[tuple]:
    """n_points (x, u) pairs: body states and 12 kinematic parameters inside the envelope."""
    cmap = ControlMap(trim.u)
    lo, hi = control_bounds(ins)
    pts = []
    while len(pts) < n_points:
        x = np.array(trim.x, float)
        x[BODY.indices(["roll", "pitch"])] += rng.uniform(-1, 1, 2) * np.radians(30)
        x[BODY.indices(["vx", "vy", "vz"])] = rng.uniform(-speed, speed, 3)
        x[BODY.indices(["wx", "wy", "wz"])] = rng.uniform(-rate, rate, 3)
        z = cmap.z_base + rng.uniform(-1, 1, len(CONTROL_BOX)) * CONTROL_BOX
        if (np.any(z < lo) or np.any(z > hi)
                or np.any(stroke_extents(z) > ins.limits.stroke_max)):
            continue
        pts.append((x, cmap.kinematics(z)))
    return pts


def rotation_flips(u) -> np.ndarray:
    """The phases (in [0, 1/2)) where each wing's rotation angle crosses zero, and half a beat
    later: tanh(C sin(2 pi tau + delta)) = 0 (kinematics.py)."""
    delta = np.array([u[5], u[11]])  # rotation_phase of the left and right wing
    return np.mod(-delta / (2 * np.pi), 0.5)


def located_rules(means, pts):
    """(x, u, n) -> nodes and weights: vifs_sym.averaging.located_phase_rule at the flow
    reversals of each point."""
    X, U = np.array([x for x, _ in pts]).T, np.array([u for _, u in pts]).T
    reversals = flow_reversals(means.model, X, U, means.p)
    by_point = {id(u): r for (_, u), r in zip(pts, reversals, strict=True)}
    return lambda x, u, n: located_phase_rule(by_point[id(u)], n)


QUADRATURES = {
    "uniform": lambda x, u, n: (np.arange(n) / n, np.full(n, 1.0 / n)),
    "gauss-halfstroke": lambda x, u, n: gauss_legendre_pieces([0.0, 0.5, 1.0], n // 2),
    "gauss-flip": lambda x, u, n: gauss_legendre_pieces(
        np.sort(np.r_[0.0, 0.5, rotation_flips(u), rotation_flips(u) + 0.5, 1.0]), n // 6),
    "gauss-meanflip": lambda x, u, n: gauss_legendre_pieces(
        np.sort(np.r_[0.0, 0.5, rotation_flips(u).mean() + np.r_[0, 0.5], 1.0]), n // 4),
    "gauss-located": None,  # made per sample: located_rules
}
# the n each quadrature is measured at (its pieces take equal numbers of points)
QUADRATURE_NS = {"uniform": NS + (128,), "gauss-halfstroke": NS, "gauss-meanflip": NS,
                 "gauss-flip": (12, 18, 24, 36, 48, 66), "gauss-located": NS}


class WrenchMeans:
    """Weighted phase sums of the full model's wrench at a list of (x, u) points, scaled by the
    weight (forces / m g, torques / m g L)."""

    def __init__(self, ins, p=None):
        self.model = vs.FlightModel(ins, drive="prescribed")
        self.p = self.model.p0 if p is None else p
        self.f = ins.kinematics.frequency
        w = ins.weight
        self.scale = np.r_[[w] * 3, [w * ins.wing.length] * 3]
        self._maps: dict[int, ca.Function] = {}

    def __call__(self, pts, rule) -> np.ndarray:
        """(points, 6): rule(x, u) -> (phases, weights) per point."""
        nodes = [rule(x, u) for x, u in pts]
        self.nodes_used = [len(t) for t, _ in nodes]
        k = sum(len(t) for t, _ in nodes)
        if k not in self._maps:
            self._maps[k] = self.model.function.map(k)
        both = list(zip(pts, nodes, strict=True))
        X = np.hstack([np.repeat(x[:, None], len(t), 1) for (x, _), (t, _) in both])
        U = np.hstack([np.repeat(u[:, None], len(t), 1) for (_, u), (t, _) in both])
        T = np.concatenate([t for t, _ in nodes]) / self.f
        res = self._maps[k].call({"x": X, "u": U, "p": np.repeat(self.p[:, None], k, 1),
                                  "t": T[None, :]})
        wr = res["wrench"].full() / self.scale[:, None]
        out, i = [], 0
        for t, w in nodes:
            out.append(wr[:, i:i + len(t)] @ w)
            i += len(t)
        return np.array(out)


def error_stats(est, ref) -> dict:
    e = np.abs(est - ref)
    return {"max": e.max(axis=0).tolist(), "rms": np.sqrt((e**2).mean(axis=0)).tolist(),
            "max_all": float(e.max()), "rms_all": float(np.sqrt((e**2).mean()))}


def order(ns, rms) -> float:
    """Least-squares slope of log(rms) against log(n): the convergence order (error ~ n^-p)."""
    return float(-np.polyfit(np.log(ns), np.log(rms), 1)[0])


def accuracy(ins, trim, n_points, seed, n_ref, log) -> dict:
    out = {}
    for env, (speed, rate) in ENVELOPES.items():
        pts = sample(ins, trim, n_points, speed, rate, np.random.default_rng(seed))
        means = WrenchMeans(ins)
        t0 = time.perf_counter()
        ref = means(pts, lambda x, u: QUADRATURES["uniform"](x, u, n_ref))
        half = means(pts, lambda x, u: QUADRATURES["uniform"](x, u, n_ref // 2))
        log(f"  {env}: reference {n_ref} and {n_ref // 2} phases at {n_points} points "
            f"({time.perf_counter() - t0:.1f} s)")
        res = {"reference_error": {**error_stats(half, ref), "n_half": n_ref // 2},
               "quadratures": {}}
        for q, rule in QUADRATURES.items():
            rule = rule or located_rules(means, pts)
            rows = {}
            for n in QUADRATURE_NS[q]:
                est = means(pts, lambda x, u, n=n, rule=rule: rule(x, u, n))
                rows[n] = {**error_stats(est, ref), "nodes": [min(means.nodes_used),
                                                              max(means.nodes_used)]}
            res["quadratures"][q] = rows
        res["located_model"], res["located_model_stale"] = located_model_errors(
            ins, trim, pts, ref, means.scale, np.random.default_rng(seed + 1))
        # the same without the rotational force (c_hat = 0): what limits the order
        p = means.model.p0.copy()
        p[means.model.param.index("c_hat")] = 0.0
        no_rot = WrenchMeans(ins, p)
        ref_nr = no_rot(pts, lambda x, u: QUADRATURES["uniform"](x, u, n_ref))
        res["uniform_without_rotational_force"] = {
            n: error_stats(no_rot(pts, lambda x, u, n=n: QUADRATURES["uniform"](x, u, n)),
                           ref_nr) for n in NS}
        out[env] = res
    return out


def located_model_errors(ins, trim, pts, ref, scale, rng) -> tuple[dict, dict]:
    """Errors of AveragedModel(quadrature="located") against ref: its rule located at each
    point, and located at a neighbouring point (STALE)."""
    X = np.array([x for x, _ in pts]).T
    U = np.array([u for _, u in pts]).T
    cmap = ControlMap(trim.u)
    Z = np.column_stack([cmap.controls(u) for u in U.T])
    dX = np.zeros_like(X)
    dX[BODY.indices(["vx", "vy", "vz"])] = rng.uniform(-1, 1, (3, X.shape[1])) * STALE[0]
    dX[BODY.indices(["wx", "wy", "wz"])] = rng.uniform(-1, 1, (3, X.shape[1])) * STALE[1]
    U_near = np.column_stack([cmap.kinematics(z) for z in
                              (Z - rng.uniform(-1, 1, Z.shape) * STALE[2]).T])
    exact, stale = {}, {}
    for n in LOCATED_NS:
        m = AveragedModel(ins, n, quadrature="located")
        idx = m.output.indices(list(COMPONENTS))
        fn = m.y_function.map(X.shape[1])
        P = np.repeat(m.p0[:, None], X.shape[1], 1)
        for rules, out in ((m.rule(X, U), exact), (m.rule(X - dX, U_near), stale)):
            y = fn(X, U, P, 0, rules).full()[idx].T / scale
            out[n] = error_stats(y, ref)
    return exact, stale


# --- cost ---------------------------------------------------------------------------------------

def cost_functions(ins, cmap, n: int, kind: str) -> dict[str, ca.Function]:
    """(x, z) -> xdot, its Jacobian, the Hessian of sum(xdot^2), for the n-phase uniform rule."""
    extra = []
    if kind == "SX":
        avg = AveragedModel(ins, n, cmap)
        x, z = ca.SX.sym("x", BODY.size), ca.SX.sym("z", 8)
        xdot = avg.dynamics(x, z, avg.p0, 0)
    elif kind == "located":
        avg = AveragedModel(ins, n, cmap, quadrature="located")
        x, z = ca.SX.sym("x", BODY.size), ca.SX.sym("z", 8)
        extra = [ca.SX.sym("rule", avg.located.size)]
        xdot = avg.dynamics(x, z, avg.p0, 0, extra[0])
    else:
        full = vs.FlightModel(ins, drive="prescribed")
        x, z = ca.MX.sym("x", BODY.size), ca.MX.sym("z", 8)
        f = ins.kinematics.frequency
        t = ca.DM(np.arange(n) / (n * f)).T
        u = cmap.expr(z)
        res = full.function.map(n).call({"x": ca.repmat(x, 1, n), "u": ca.repmat(u, 1, n),
                                         "p": ca.repmat(ca.DM(full.p0), 1, n), "t": t})
        xdot = ca.sum2(res["xdot"]) / n
    w = ca.vertcat(x, z)
    name = f"avg_cost_{kind}{n}"
    return {"eval": ca.Function(f"{name}_eval", [x, z, *extra], [xdot]),
            "jacobian": ca.Function(f"{name}_jac", [x, z, *extra], [ca.jacobian(xdot, w)]),
            "hessian": ca.Function(f"{name}_hess", [x, z, *extra],
                                   [ca.hessian(ca.sumsqr(xdot), w)[0]])}


def per_point(fn, args, budget=0.3) -> float:
    """Seconds per point of fn mapped over the columns of args (best of 3 spells)."""
    fn(*args)
    best = np.inf
    for _ in range(3):
        k, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < budget / 3:
            fn(*args)
            k += 1
        best = min(best, (time.perf_counter() - t0) / k)
    return best / args[0].shape[1]


def cost(ins, trim, compiled_ns, log, batch=BATCH) -> dict:
    """Per point of a batch of `batch` states and controls from the full envelope (what one
    evaluation of a maneuver NLP's dynamics costs: 30 wingbeats x 3 collocation points), so
    that Python's per-call overhead does not hide the model's cost."""
    cmap = ControlMap(trim.u)
    pts = sample(ins, trim, batch, *ENVELOPES["full"], np.random.default_rng(1))
    args = (np.array([x for x, _ in pts]).T, np.array([cmap.controls(u) for _, u in pts]).T)
    rows = {}
    for n in NS:
        for kind in ("SX", "MX"):
            t0 = time.perf_counter()
            fns = {k: f.map(batch) for k, f in cost_functions(ins, cmap, n, kind).items()}
            row = {"build_s": time.perf_counter() - t0}
            for what, fn in fns.items():
                row[what] = per_point(fn, args)
            if kind == "SX" and n in compiled_ns:
                for what, fn in fns.items():
                    t0 = time.perf_counter()
                    c = compile_function(fn, ("-O1",))
                    row[f"{what}_compile_s"] = time.perf_counter() - t0
                    row[f"{what}_compiled"] = per_point(c, args)
            rows[f"{kind}{n}"] = row
            log(f"  cost {kind} n={n}: " + ", ".join(
                f"{k} {v * 1e6:.3g} us" for k, v in row.items() if not k.endswith("_s")))
    for n in LOCATED_NS:
        t0 = time.perf_counter()
        fns = {k: f.map(batch) for k, f in cost_functions(ins, cmap, n, "located").items()}
        row = {"build_s": time.perf_counter() - t0}
        avg = AveragedModel(ins, n, cmap, quadrature="located")
        t0 = time.perf_counter()
        rules = avg.rule(*args)
        row["locate"] = (time.perf_counter() - t0) / batch
        for what, fn in fns.items():
            row[what] = per_point(fn, (*args, rules))
        rows[f"located{n}"] = row
        log(f"  cost located n={n}: " + ", ".join(
            f"{k} {v * 1e6:.3g} us" for k, v in row.items() if not k.endswith("_s")))
    return rows


# --- report -------------------------------------------------------------------------------------

def print_accuracy(acc: dict) -> None:
    for env, res in acc.items():
        speed, rate = ENVELOPES[env]
        r = res["reference_error"]
        print(f"\n## Error over the {env} envelope (|v_i| <= {speed} m/s, |w_i| <= {rate} rad/s), "
              f"fraction of the weight")
        print(f"the reference's half ({r['n_half']} phases) against it: max {r['max_all']:.1e}, "
              f"RMS {r['rms_all']:.1e}\n")
        print("| quadrature | n | nodes | max all | RMS all | " + " | ".join(
            f"{c} max/RMS" for c in COMPONENTS) + " |")
        print("|---|---|---|---|---|" + "---|" * len(COMPONENTS))
        tables = dict(res["quadratures"])
        tables["uniform, no rotational force"] = res["uniform_without_rotational_force"]
        tables["located-model"] = res["located_model"]
        tables["located-model, stale"] = res["located_model_stale"]
        for q, rows in tables.items():
            for n, s in rows.items():
                nodes = s.get("nodes", [n, n])
                used = f"{nodes[0]}" if nodes[0] == nodes[1] else f"{nodes[0]}-{nodes[1]}"
                print(f"| {q} | {n} | {used} | {s['max_all']:.1e} | {s['rms_all']:.1e} | "
                      + " | ".join(
                    f"{a:.1e}/{b:.1e}" for a, b in zip(s["max"], s["rms"], strict=True)) + " |")
        print()
        for q, rows in tables.items():
            ns = [int(n) for n in rows]
            print(f"convergence order of the RMS error, {q}: "
                  f"{order(ns, [rows[n]['rms_all'] for n in rows]):.2f} (n = {ns[0]}..{ns[-1]})")


def print_cost(rows: dict) -> None:
    base = rows["SX16"]
    print(f"\n## Cost per point (batches of {BATCH}), ratio to the 16-phase SX model")
    print(f"SX16 interpreted: eval {base['eval'] * 1e6:.3g} us, Jacobian "
          f"{base['jacobian'] * 1e6:.3g} us, Hessian {base['hessian'] * 1e6:.3g} us per point\n")
    print("| model | build s | eval | Jacobian | Hessian | eval C | Jacobian C | Hessian C | "
          "compile s (e/J/H) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, r in rows.items():
        c = [f"{r[f'{w}_compiled'] / base[w]:.2f}" if f"{w}_compiled" in r else "-"
             for w in ("eval", "jacobian", "hessian")]
        comp = ("/".join(f"{r[f'{w}_compile_s']:.0f}" for w in ("eval", "jacobian", "hessian"))
                if "eval_compile_s" in r else "-")
        print(f"| {name} | {r['build_s']:.2f} | {r['eval'] / base['eval']:.2f} | "
              f"{r['jacobian'] / base['jacobian']:.2f} | {r['hessian'] / base['hessian']:.2f} | "
              + " | ".join(c) + f" | {comp} |")
    for name, r in rows.items():
        if "locate" in r:
            print(f"\n{name}: locating its rules (numerically, once per refresh) "
                  f"{r['locate'] * 1e6:.3g} us per point")


def fitted_accuracy(ins, trim, degrees, n_points: int, seed: int, n_ref: int, log) -> dict:
    """The fitted model's error over its box (module docstring), with uniform rules beside it;
    and per point of a 90-point batch the cost of its dynamics (eval, Jacobian, Hessian as in
    cost()) as ratios to the 16-phase SX model, interpreted and compiled."""
    from vifs_sym.fitted import FitBox, FittedAveragedModel, FittedWrench

    cmap = ControlMap(trim.u)
    box = FitBox.for_maneuvers(ins, 0.2 * ins.kinematics.frequency)
    out = {"box": {"speed_m_s": box.speed, "rate_rad_s": box.rate,
                   "below_deg": np.degrees(box.below).tolist(),
                   "above_deg": np.degrees(box.above).tolist()}}
    probe = FittedWrench(ins, cmap, box, degree=1, n_fit=8, n_points=20, cache=False)
    q = probe.sample(n_points, np.random.default_rng(seed + 1000))
    log(f"fitted model: {n_points} points of its box, {n_ref}-phase reference ...")
    ref = probe.quadrature_means(q, n_ref)
    for n in (16, 512):
        out[f"uniform {n}"] = error_stats(probe.quadrature_means(q, n), ref)
    base = cost_functions(ins, cmap, 16, "SX")
    X = np.tile(np.asarray(trim.x, float)[:, None], (1, BATCH))
    X[BODY.indices("velocity")], X[BODY.indices("angular_velocity")] = (
        q[:BATCH, :3].T, q[:BATCH, 3:6].T)
    args = [X, q[:BATCH, 6:].T]
    t_base = {k: per_point(f.map(BATCH), args) for k, f in base.items()}
    for deg in degrees:
        t0 = time.perf_counter()
        model = FittedAveragedModel(ins, cmap, box, degree=deg)
        t_fit = time.perf_counter() - t0
        stats = error_stats(model.wrench.predict(q), ref)
        xs, z = ca.SX.sym("x", BODY.size), ca.SX.sym("z", 8)
        xdot = model.dynamics(xs, z, model.p0, 0)
        w = ca.vertcat(xs, z)
        fns = {"eval": ca.Function(f"fit{deg}_eval", [xs, z], [xdot]),
               "jacobian": ca.Function(f"fit{deg}_jac", [xs, z], [ca.jacobian(xdot, w)]),
               "hessian": ca.Function(f"fit{deg}_hess", [xs, z],
                                      [ca.hessian(ca.sumsqr(xdot), w)[0]])}
        ratios = {}
        for k, f in fns.items():
            ratios[k] = per_point(f.map(BATCH), args) / t_base[k]
            fc = compile_function(f, ("-O1",))
            ratios[f"{k} C"] = per_point(fc.map(BATCH), args) / t_base[k]
        out[f"fitted degree {deg}"] = {**stats, "features": len(model.wrench.features),
                                       "fit_points": model.wrench.n_points,
                                       "first_construction_s": t_fit, "cost": ratios}
        log(f"  degree {deg}: max {stats['max_all']:.2e}, RMS {stats['rms_all']:.2e}")
    return out


def print_fitted(acc: dict) -> None:
    b = acc["box"]
    ranges = ", ".join(f"-{lo:.0f}..+{hi:.0f}" for lo, hi in zip(b["below_deg"][:4],
                                                                b["above_deg"][:4], strict=True))
    print(f"\nfitted averaged model over its box (|v_i| <= {b['speed_m_s']:.3g} m/s, |w_i| <= "
          f"{b['rate_rad_s']:.3g} rad/s, amplitude, offset, angle of attack, timing {ranges} "
          "deg): max / RMS per component, fraction of the weight")
    print(f"  {'model':22s} " + " ".join(f"{c:>17s}" for c in COMPONENTS) + "    all")
    for name, st in acc.items():
        if name == "box":
            continue
        cells = " ".join(f"{m:8.1e}/{r:8.1e}" for m, r in zip(st["max"], st["rms"],
                                                               strict=True))
        print(f"  {name:22s} {cells}  {st['max_all']:.1e}/{st['rms_all']:.1e}")
    for name, st in acc.items():
        if "cost" in st:
            c = st["cost"]
            print(f"  {name}: {st['features']} monomials, fitted to {st['fit_points']} points "
                  f"({st['first_construction_s']:.1f} s, or the cache's); per point vs the "
                  "16-phase SX model: " + ", ".join(f"{k} {v:.2f}" for k, v in c.items()))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--species", default="blowfly_mfi")
    ap.add_argument("--points", type=int, default=300)
    ap.add_argument("--seed", type=int, default=12)
    ap.add_argument("--reference", type=int, default=2048)
    ap.add_argument("--compile", default="8,16",
                    help="comma-separated n whose SX functions are compiled ('' for none)")
    ap.add_argument("--no-cost", action="store_true")
    ap.add_argument("--no-accuracy", action="store_true")
    ap.add_argument("--fitted", default="",
                    help="comma-separated degrees of the fitted model to measure ('' none)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    try:
        compiled_ns = {int(s) for s in a.compile.split(",") if s.strip()}
    except ValueError:
        print(f"--compile = {a.compile!r}; expected comma-separated integers", file=sys.stderr)
        return 2
    from ocp.trim import hover_trim

    def log(s):
        print(s, file=sys.stderr, flush=True)

    ins = vs.Insect.preset(a.species)
    trim = hover_trim(ins)
    log(("" if a.no_accuracy else f"accuracy: {a.points} points per envelope, {len(NS)} n, "
         f"{len(QUADRATURES)} quadratures (~1 min); ")
        + ("" if a.no_cost else f"cost of {2 * len(NS)} models, compiled n = "
           f"{sorted(compiled_ns)} (~30 s each the first time)"))
    out = {"species": a.species, "points": a.points, "seed": a.seed}
    if not a.no_accuracy:
        out["accuracy"] = accuracy(ins, trim, a.points, a.seed, a.reference, log)
    if not a.no_cost:
        out["cost"] = cost(ins, trim, compiled_ns, log)
    degrees = [int(v) for v in a.fitted.split(",") if v.strip()]
    if degrees:
        out["fitted"] = fitted_accuracy(ins, trim, degrees, a.points, a.seed, a.reference, log)
    if a.json:
        print(json.dumps(out, indent=1))
        return 0
    if "accuracy" in out:
        print_accuracy(out["accuracy"])
    if "cost" in out:
        print_cost(out["cost"])
    if "fitted" in out:
        print_fitted(out["fitted"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
