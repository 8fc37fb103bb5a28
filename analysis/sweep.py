"""Parameter sweeps (`vifs sweep`): a grid or a random sample over preset fields, one evaluation
per point (hover forces, trim, stability or the optimal wingbeat), run as a Study (analysis.study).

A varied field is a preset key in its file's units (`wing.length_mm`), given as a range
`a:b:n` (n points from a to b, both included) or a list `v1,v2,...`. The grid is every
combination (the first field varying slowest); `sample=N` draws N points instead, each field
uniform in its range (a:b, or a:b:n with n ignored) or uniformly among its listed values, from
the study's seed.

Outputs per evaluation (EVALUATIONS; a study keeps the ones asked for):
- forces: the preset's own wingbeat at hover attitude (vertical force over weight, mean
  aerodynamic and actuator power per body mass, peak actuator input over the torque limit);
- trim: the hover trim of the averaged model (its kinematics, pitch, the hover power per body
  mass and the peak actuator input over the limit); a vehicle that cannot hover is a failed row;
- stability: the trim's outputs and the eigenvalues of the averaged model's longitudinal and
  lateral subsystems (sorted by real part, largest first), each subsystem's stability margin
  (minus the largest real part, 1/s: negative is unstable) and the largest Floquet multiplier
  modulus of the full flapping model's hover orbit (above 1 is unstable);
- wingbeat: the optimal free wingbeat against the best kinematics-family trim (positive
  actuator power of each, per body mass, and the saving).
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from .study import Study

EVALUATIONS = {
    "forces": ["vertical_force_to_weight", "aero_power_per_mass_W_kg",
               "actuator_power_per_mass_W_kg", "peak_torque_to_limit"],
    "trim": ["amplitude_deg", "aoa_mid_deg", "rotation_phase_deg", "pitch_deg",
             "aero_power_per_mass_W_kg", "actuator_power_per_mass_W_kg",
             "peak_torque_to_limit"],
    "wingbeat": ["free_positive_power_per_mass_W_kg", "family_positive_power_per_mass_W_kg",
                 "positive_power_saving"],
}
SUBSYSTEMS = {"longitudinal": 4, "lateral": 4}  # the averaged model's, and their sizes
EVALUATIONS["stability"] = EVALUATIONS["trim"] + [
    f"{s}_margin_per_s" for s in SUBSYSTEMS] + ["floquet_max_modulus"] + [
    f"{s}_eig{i}_{part}" for s, n in SUBSYSTEMS.items() for i in range(1, n + 1)
    for part in ("re", "im")]


MAX_AXIS_POINTS = 100_000  # of one varied field (a study's tasks are bounded by the CLI too)


def parse_vary(text: str) -> tuple[str, dict]:
    """'key=a:b:n' or 'key=v1,v2' -> (key, {"range": (a, b), "n": n} or {"values": [...]}).
    ValueError names what is wrong."""
    key, eq, spec = text.partition("=")
    key, spec = key.strip(), spec.strip()
    if not eq or not key or not spec:
        raise ValueError(f"--vary: {text!r} is not of the form SECTION.KEY=A:B:N or "
                         "SECTION.KEY=V1,V2,...")

    def number(s):
        try:
            x = float(s)
        except ValueError:
            raise ValueError(f"--vary {key}: {s.strip()!r} is not a number") from None
        if not math.isfinite(x):
            raise ValueError(f"--vary {key}: {s.strip()} is not a finite number")
        return x

    if ":" in spec:
        parts = spec.split(":")
        if len(parts) not in (2, 3):
            raise ValueError(f"--vary {key}={spec}: expected A:B:N (N points from A to B) or "
                             "A:B (a range to sample)")
        a, b = number(parts[0]), number(parts[1])
        n = None
        if len(parts) == 3:
            try:
                n = int(parts[2])
            except ValueError:
                raise ValueError(f"--vary {key}={spec}: N = {parts[2]!r}; expected a whole "
                                 "number of points >= 2") from None
            if n < 2:
                raise ValueError(f"--vary {key}={spec}: N = {n}; expected >= 2 points")
            if n > MAX_AXIS_POINTS:  # before a grid of them is listed
                raise ValueError(f"--vary {key}: N = {n}; expected at most {MAX_AXIS_POINTS} "
                                 "points")
        if not a < b:
            raise ValueError(f"--vary {key}={spec}: expected A < B")
        return key, {"range": (a, b), "n": n}
    values = [number(s) for s in spec.split(",")]
    if len(set(values)) != len(values):
        raise ValueError(f"--vary {key}={spec}: a value is listed twice")
    return key, {"values": values}


def grid_axes(vary: dict[str, dict]) -> list[list[float]]:
    """The grid's values of each varied field (a range needs its N here); the grid is their
    product, len(axes[0]) x len(axes[1]) x ... points."""
    axes = []
    for k, v in vary.items():
        if "values" in v:
            axes.append(v["values"])
        elif v["n"] is None:
            raise ValueError(f"--vary {k}: a range A:B without N needs --sample; expected "
                             "A:B:N for a grid")
        else:
            axes.append(np.linspace(*v["range"], v["n"]).tolist())
    return axes


def chosen_outputs(evaluation: str, outputs: list[str] | None) -> list[str]:
    """The outputs kept (default: all of the evaluation's), each checked."""
    if evaluation not in EVALUATIONS:
        raise ValueError(f"--eval: {evaluation!r}; expected one of {', '.join(EVALUATIONS)}")
    known = EVALUATIONS[evaluation]
    outputs = list(known) if not outputs else list(outputs)
    for i, o in enumerate(outputs):
        if o not in known:
            raise ValueError(f"--outputs: {o[:40]!r} is not an output of {evaluation}; "
                             f"expected some of {', '.join(known)}")
        if o in outputs[:i]:  # the table would have the column twice
            raise ValueError(f"--outputs: {o} named twice; expected each output once")
    return outputs


def points(vary: dict[str, dict], sample: int | None, seed: int) -> list[dict]:
    """The study's points: {key: value} each (module docstring)."""
    keys = list(vary)
    if sample is None:
        return [dict(zip(keys, combo, strict=True))
                for combo in itertools.product(*grid_axes(vary))]
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(sample):
        p = {}
        for k in keys:
            v = vary[k]
            p[k] = (float(rng.choice(v["values"])) if "values" in v
                    else float(rng.uniform(*v["range"])))
        out.append(p)
    return out


def make_sweep(species: str, sets: list, vary: dict[str, dict], evaluation: str,
               outputs: list[str] | None = None, sample: int | None = None,
               seed: int = 0) -> Study:
    outputs = chosen_outputs(evaluation, outputs)
    pts = points(vary, sample, seed)
    tasks = [{"task": i, **p} for i, p in enumerate(pts)]
    describe = {"vary": {k: {**v, "range": list(v["range"])} if "range" in v else v
                         for k, v in vary.items()},
                "sample": sample, "seed": seed}
    return Study(kind="sweep", evaluate="analysis.sweep:evaluate",
                 setup={"species": species, "sets": [list(s) for s in sets],
                        "evaluation": evaluation, "outputs": outputs},
                 tasks=tasks, inputs=list(vary), outputs=outputs, describe=describe)


def vehicle(setup: dict, task: dict):
    """The task's vehicle: the setup's preset and --set values, then the task's fields (a
    ParameterError names a value the preset refuses)."""
    import vifs_sym as vs

    ins = vs.Insect.load(setup["species"])
    fields = [(k, v) for k, v in task.items() if "." in k]
    return ins.replace_many([tuple(s) for s in setup["sets"]] + fields,
                            where=f"{ins.name} with --set and --vary")


def evaluate(task: dict, setup: dict) -> dict:
    """One point of a sweep (a worker runs it): the setup's evaluation of the task's vehicle,
    its outputs by name."""
    ins = vehicle(setup, task)
    out = _EVALUATE[setup["evaluation"]](ins)
    return {k: out[k] for k in setup["outputs"]}


def _forces(ins) -> dict:
    from .forces import hover_forces

    d = hover_forces(ins).to_dict()
    m = ins.body.mass
    return {"vertical_force_to_weight": d["vertical_force_to_weight"],
            "aero_power_per_mass_W_kg": d["aero_power_mean_W"] / m,
            "actuator_power_per_mass_W_kg": d["actuator_power_mean_W"] / m,
            "peak_torque_to_limit": d["peak_actuator_input_N_m"] / d["torque_limit_N_m"]}


def _trim_outputs(t, ins) -> dict:
    d = t.to_dict()
    k = d["kinematics_deg"]
    m = ins.body.mass
    return {"amplitude_deg": k["amplitude_left"], "aoa_mid_deg": k["aoa_mid_left"],
            "rotation_phase_deg": k["rotation_phase_left"], "pitch_deg": d["pitch_deg"],
            "aero_power_per_mass_W_kg": d["aero_power_W"] / m,
            "actuator_power_per_mass_W_kg": d["actuator_power_W"] / m,
            "peak_torque_to_limit": d["peak_actuator_torque_Nm"] / d["torque_limit_Nm"]}


def _trim(ins) -> dict:
    from ocp.trim import hover_trim

    return _trim_outputs(hover_trim(ins), ins)


def _stability(ins) -> dict:
    from .stability import hover_stability

    rep = hover_stability(ins)
    out = _trim_outputs(rep.trim, ins)
    for name, A in rep.subsystem_A().items():
        lam = sorted(np.linalg.eigvals(A), key=lambda z: (-z.real, -z.imag))
        if len(lam) != SUBSYSTEMS[name]:
            raise RuntimeError(f"the {name} subsystem has {len(lam)} states; expected "
                               f"{SUBSYSTEMS[name]}")
        out[f"{name}_margin_per_s"] = -float(lam[0].real)
        for i, z in enumerate(lam, 1):
            out[f"{name}_eig{i}_re"], out[f"{name}_eig{i}_im"] = float(z.real), float(z.imag)
    mu = np.array(rep.floquet.multipliers)
    out["floquet_max_modulus"] = float(np.abs(mu).max())
    return out


def _wingbeat(ins) -> dict:
    from .wingbeat_report import run_wingbeat_study

    rep = run_wingbeat_study(ins, "positive_power", with_trim=False, refine=False,
                             measure_warm=False)
    ref = rep.kinematic.actuator_replay or rep.kinematic.verification
    m = ins.body.mass
    return {"free_positive_power_per_mass_W_kg": rep.free.verification.positive_power / m,
            "family_positive_power_per_mass_W_kg": ref.positive_power / m,
            "positive_power_saving": rep.positive_power_savings}


_EVALUATE = {"forces": _forces, "trim": _trim, "stability": _stability, "wingbeat": _wingbeat}
