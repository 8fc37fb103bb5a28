"""A planned maneuver as the reference of a wingbeat-rate controller, and LQR tracking of it.

The planner (ocp.maneuver.ManeuverProblem) plans on the prescribed-kinematics averaged model
from the hover trim (ocp.trim.hover_trim): body states x_k (12) at the wingbeat boundaries and
8 control parameters z_k per wingbeat. The closed loop (analysis.closed_loop) commands the
commanded plant (vifs_sym.generator.CommandedModel) in the 6 control axes v around its own
periodic orbit, z = z_orbit + M v, and measures at phase 0 of that orbit. `plan_reference` turns
the plan into the design model's coordinates (ocp.design: s = plant state - orbit state at
phase 0, previous command), and says what that costs:

- Commands. v_ref,k = M^+ (z_k - z_hover): the plan's change from its own hover (the trim's
  control parameters), projected onto the axes by least squares, applied around the plant's
  orbit (z_orbit is not the trim's z: the wings driven through the thorax hover with other
  parameters). The axes do not span the collective mid-stroke angle of attack and the
  collective rotation timing: that part of the plan is lost (`lost`: the largest lost change
  per parameter, and what it did, the averaged model's acceleration with the plan's z minus
  with the projected one, at the planned states). M's columns are orthogonal, so the rest is
  kept exactly.
- States. The plan's states are the averaged model's, whose hover is the trim state; the loop
  measures the plant at phase 0 of its orbit, which differs from the trim by the orbit's
  ripple (the pitch rate at phase 0 alone is rad/s off the mean) and by where the orbit is put
  (the height). The reference is the planned state plus that offset, delta = x_orbit - x_trim
  (body states), its position part rotated about the vertical by the plan's yaw change (the
  orbit's ripple turns with the body; velocities and rates are body-frame and attitude offsets
  small, so those parts are added as they are): s_ref,k = (x_k - x_trim) + (Rz(yaw_k - yaw_0)
  - I) delta_position, in the body rows. The offset is that of hover: the ripple of a
  maneuvering body differs from it by the change of the wingbeat's motion, not modelled.
- Wings and previous command. The previous-command rows are v_ref,k-1 (the feedback acts on
  them: the generator's blend depends on the previous command). The wings' rows are where the
  design model's linear wing rows take the wings along the planned body states and commands,
  from the orbit (they are stable and fast: the thorax settles within a wingbeat or two).
- Past the plan's end: hover at the end state (commands zero, the wings back on the orbit).

`Tracking` wraps a controller with the plan: v_k = v_ref,k + controller.step(s_k, s_ref,k),
feedforward of the planned commands plus the controller's feedback of the deviation from the
planned state (the LQR: -K (s - s_ref)).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vifs_sym.body import BODY
from vifs_sym.controls import CONTROLS
from vifs_sym.forward import MAX_SPEED
from vifs_sym.kinematics import PRESET_ATTRIBUTE
from vifs_sym.params import ParameterError, read_json, schema, shown

from .design import AXES, PREVIOUS, DesignModel
from .lqr import Controller


@dataclass
class Plan:
    """The reference of a planned maneuver in the design model's coordinates: s (n+1, ns) the
    state deviation from the orbit at each wingbeat boundary (design.states), v (n, 6) the
    commands' axes. Past the end, `state` and `command` give hover at the end state."""

    s: np.ndarray
    v: np.ndarray
    states: list[str]
    kind: str = "plan"
    lost: dict = field(default_factory=dict)
    offset: dict = field(default_factory=dict)
    model: str = "averaged"  # what the plan was solved on (ocp.exact_plan: "exact")
    check: dict = field(default_factory=dict)  # a verification's figures, where one was run

    @property
    def n_beats(self) -> int:
        return len(self.v)

    def command(self, k: int) -> np.ndarray:
        return self.v[k] if 0 <= k < len(self.v) else np.zeros(self.v.shape[1])

    def state(self, k: int) -> np.ndarray:
        if k <= len(self.v):
            return self.s[max(k, 0)]
        s = self.s[-1].copy()
        wings = [i for i, n in enumerate(self.states) if n.startswith(("stroke", "rotation"))]
        s[wings] = 0.0
        s[[self.states.index(n) for n in PREVIOUS]] = self.command(k - 1)
        return s

    def states_over(self, k: int, n: int) -> np.ndarray:
        """(n, ns): the reference at boundaries k .. k + n - 1."""
        return np.array([self.state(j) for j in range(k, k + n)])

    def commands_over(self, k: int, n: int) -> np.ndarray:
        return np.array([self.command(j) for j in range(k, k + n)])

    def on(self, states: list[str]) -> Plan:
        """The same plan in another design's state list (another set of sensors on the same
        plant and orbit): the states both have carried over, the others (sensor filters) 0."""
        s = np.zeros((len(self.s), len(states)))
        for j, name in enumerate(states):
            if name in self.states:
                s[:, j] = self.s[:, self.states.index(name)]
        return dataclasses.replace(self, s=s, states=list(states))

    def to_dict(self) -> dict:
        return {"kind": self.kind, "n_beats": self.n_beats, "model": self.model,
                "projection_lost": self.lost, "state_offset": self.offset,
                **({"check": self.check} if self.check else {})}


# The largest |value| a plan may hold, per body state (SI): past any maneuver the planner
# plans (vifs maneuver goes to 1 m and two turns), inside where the model holds (pitch short of
# the ZYX singularity at 90 deg, speeds below vifs_sym.forward.MAX_SPEED); beyond them a plan
# is not a maneuver's, and would only fly to inf
_PLAN_STATE_LIMITS = {"x": 1e3, "y": 1e3, "z": 1e3, "roll": math.pi / 2, "pitch": math.pi / 2,
                      "yaw": 8 * math.pi, "vx": MAX_SPEED, "vy": MAX_SPEED, "vz": MAX_SPEED,
                      "wx": 1e3, "wy": 1e3, "wz": 1e3}


def _plan_control_limits() -> list[tuple[float, float]]:
    """Each control parameter's range (rad): its preset field's (vifs_sym.params)."""
    fields = {f.attr: f for f in schema() if f.section == "kinematics"}
    out = []
    for name in CONTROLS:
        f = fields[PRESET_ATTRIBUTE[name.rsplit("_", 1)[0]]]
        out.append((f.lo * f.scale, f.hi * f.scale))
    return out


def load_plan(path, label: str = "plan") -> dict:
    """The plan of a `vifs maneuver --out DIR` record (maneuver_KIND.json, the plan under
    "maneuver"), of a maneuver study's (under "result") or a ManeuverResult.to_dict() itself:
    body states x (n+1, 12), control parameters z (n, 8), kind. Anything else is one
    ValueError (a vifs_sym ParameterError, `label` first) naming the file and the key."""
    from .maneuver import KINDS

    name = repr(str(path))
    rec = read_json(Path(path), label, expected="a maneuver_KIND.json of vifs maneuver --out")

    def refuse(key: str, what: str):
        return ParameterError(f"{label}: {name}: {key} {what}", field=key)

    if not isinstance(rec, dict):
        raise refuse("the file", f"holds a {type(rec).__name__}; expected a JSON object, a "
                                 "maneuver record")
    where, res = "", rec
    if isinstance(rec.get("result"), dict):
        where, res = "result.", rec["result"]
    elif isinstance(rec.get("maneuver"), dict) and {"x", "z_rad"} & set(rec["maneuver"]):
        where, res = "maneuver.", rec["maneuver"]  # (a result's own "maneuver" is its kind)
    x = _plan_table(res, where + "x", BODY.names, _PLAN_STATE_LIMITS.values(), refuse)
    z = _plan_table(res, where + "z_rad", CONTROLS, _plan_control_limits(), refuse)
    if len(x) != len(z) + 1:
        raise refuse(where + "x", f"has {len(x)} states and z_rad {len(z)} wingbeats; expected "
                                  "one state more than wingbeats")
    maneuver = res.get("maneuver", {})
    if not isinstance(maneuver, dict):
        raise refuse(where + "maneuver", "is not an object; expected the maneuver's kind and "
                                         "size")
    kind = maneuver.get("kind", rec.get("kind", "plan"))
    # a label for the reports: a standard kind or one of the user's own (docs/your-own-work.md)
    if not (isinstance(kind, str) and 0 < len(kind) <= 40 and kind.isprintable()):
        raise refuse(where + "maneuver.kind", f"= {shown(kind)}; expected the maneuver's name "
                                              f"(e.g. {', '.join(KINDS)}), at most 40 "
                                              "printable characters")
    return {"x": x, "z": z, "kind": kind}


def _plan_table(res: dict, key: str, columns, limits, refuse) -> np.ndarray:
    """res[key] as an (n, len(columns)) array of numbers, n >= 1, each column inside its
    limits: (lo, hi) or |value| <= limit."""
    rows = res.get(key.rpartition(".")[2])
    if rows is None:
        raise refuse(key, f"is missing; expected a list of rows of {len(columns)} numbers")
    if not (isinstance(rows, list) and rows and all(
            isinstance(r, list) and len(r) == len(columns) for r in rows)):
        raise refuse(key, f"is not a list of rows of {len(columns)} numbers "
                          f"({', '.join(columns)})")
    bad = next(((k, v) for k, r in enumerate(rows) for v in r
                if isinstance(v, bool) or not isinstance(v, int | float)), None)
    if bad is not None:  # (an integer of more digits than Python reads is kept as a string)
        raise refuse(key, f"row {bad[0]}: {shown(bad[1])} is not a number")
    try:
        a = np.array(rows, float)
    except OverflowError:  # an integer past any float
        raise refuse(key, "holds a number past any float") from None
    for j, (column, limit) in enumerate(zip(columns, limits, strict=True)):
        lo, hi = limit if isinstance(limit, tuple) else (-limit, limit)
        bad = np.flatnonzero(~((a[:, j] >= lo) & (a[:, j] <= hi)))  # NaN too
        if bad.size:
            k = int(bad[0])
            raise refuse(key, f"row {k}: {column} = {a[k, j]:g} is out of range; expected a "
                              f"number from {lo:.6g} to {hi:.6g} (SI)")
    return a


def _rz(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


PROJECTIONS = ("acceleration", "parameters")


def _acceleration_projection(averaged, x_plan, z_plan, z_hover, M, v0, scale,
                             iterations: int = 10) -> np.ndarray:
    """v_k with the averaged model's body accelerations at (x_k, z_hover + M v_k) those of the
    plan's (x_k, z_k), in the least-squares sense (scaled: linear / g, angular / (g / L)):
    Gauss-Newton from the parameters' projection v0."""
    import casadi as ca

    xs, zs = ca.SX.sym("x", BODY.size), ca.SX.sym("z", len(CONTROLS))
    rows = BODY.indices("velocity") + BODY.indices("angular_velocity")
    a = averaged.dynamics(xs, zs, averaged.p0, 0)[rows] * ca.DM(scale)
    fn = ca.Function("plan_accelerations", [xs, zs], [a, ca.jacobian(a, zs) @ ca.DM(M)])
    out = v0.copy()
    for k in range(len(z_plan)):
        target = fn(x_plan[k], z_plan[k])[0].full().ravel()
        ak, Jk = (m.full() for m in fn(x_plan[k], z_hover + M @ out[k]))
        res = np.linalg.norm(target - ak.ravel())
        for _ in range(iterations):
            step = np.linalg.lstsq(Jk, target - ak.ravel(), rcond=None)[0]
            # a step is taken only where it lowers the residual (halved up to 10 times):
            # the full Gauss-Newton steps ran away on the turns of 30 deg and more (axes of
            # 10^3-10^5 deg at the coning turn's states, where the accelerations asked for
            # are out of the axes' reach)
            for _ in range(10):
                an, Jn = (m.full() for m in fn(x_plan[k], z_hover + M @ (out[k] + step)))
                rn = np.linalg.norm(target - an.ravel())
                if rn < res:
                    break
                step = step / 2
            else:
                break
            out[k] += step
            ak, Jk, res = an, Jn, rn
            if np.max(np.abs(step)) < 1e-10:
                break
    return out


def plan_reference(design: DesignModel, x_plan, z_plan, x_trim, z_hover, averaged=None,
                   kind: str = "plan", projection: str = "acceleration") -> Plan:
    """The Plan of a planned maneuver (module docstring): x_plan (n+1, 12) body states and
    z_plan (n, 8) control parameters of the averaged model from the trim (x_trim, its hover
    control parameters z_hover). averaged: the planner's AveragedModel (input z), to say what
    the projection onto the axes loses in acceleration (None: in rad only, and the parameters'
    projection). projection: "acceleration" (with averaged given), the axes whose averaged
    body accelerations at the planned states are the plan's; "parameters", the least-squares
    projection of z_plan - z_hover onto the axes."""
    if projection not in PROJECTIONS:
        raise ValueError(f"projection = {projection!r}; expected one of {PROJECTIONS}")
    x_plan, z_plan = np.asarray(x_plan, float), np.asarray(z_plan, float)
    x_trim, z_hover = np.asarray(x_trim, float), np.asarray(z_hover, float)
    n = z_plan.shape[0]
    M = design.mixer
    v = np.linalg.lstsq(M, (z_plan - z_hover).T, rcond=None)[0].T  # (n, 6)
    g, L = design.insect.environment.gravity, design.insect.wing.length
    if projection == "acceleration" and averaged is not None and n:
        v = _acceleration_projection(averaged, x_plan, z_plan, z_hover, M, v,
                                     np.r_[np.full(3, 1 / g), np.full(3, L / g)])
    kept = z_hover + v @ M.T
    residual = z_plan - kept
    lost = {"max_rad": {c: float(np.abs(residual[:, i]).max()) for i, c in enumerate(CONTROLS)
                        if np.abs(residual[:, i]).max() > 1e-12},
            "projection": projection if averaged is not None else "parameters",
            "definition": "z_plan - (z_hover + M v_ref): the plan's parameters the 6 axes' "
                          "reference does not reproduce"}
    if averaged is not None and n:
        xs = x_plan[:-1]
        full = np.array([averaged.dynamics(x, z, averaged.p0, 0).full().ravel()
                         for x, z in zip(xs, z_plan, strict=True)])
        proj = np.array([averaged.dynamics(x, z, averaged.p0, 0).full().ravel()
                         for x, z in zip(xs, kept, strict=True)])
        diff = full - proj
        lost["acceleration_max"] = {
            "linear_m_s2": float(np.abs(BODY.get(diff, "velocity")).max()),
            "angular_rad_s2": float(np.abs(BODY.get(diff, "angular_velocity")).max())}
        lost["acceleration_definition"] = ("the averaged model's body acceleration with the "
                                           "plan's z minus with the reference's z, at the "
                                           "planned states (largest over the wingbeats)")
    st = design.model.state
    x_orbit_body = st.get(design.x_orbit, BODY.names)
    delta = x_orbit_body - x_trim
    d_pos = BODY.get(delta, "position")
    yaw0 = BODY.get(x_plan[0], "yaw")
    ns = len(design.states)
    s = np.zeros((n + 1, ns))
    body = design.index(BODY.names)
    for k in range(n + 1):
        dev = x_plan[k] - x_trim
        turn = _rz(BODY.get(x_plan[k], "yaw") - yaw0)
        BODY.set(dev, "position", BODY.get(dev, "position") + (turn - np.eye(3)) @ d_pos)
        s[k, body] = dev
    prev = design.index(PREVIOUS)
    for k in range(1, n + 1):
        s[k, prev] = v[k - 1]
    # the wings along the plan, by the design model's linear wing rows from the orbit
    wings = [i for i, nm in enumerate(design.states) if nm.startswith(("stroke", "rotation"))]
    if wings:
        Phi, Gamma = design.Phi, design.Gamma
        for k in range(n):
            s[k + 1, wings] = Phi[wings] @ s[k] + Gamma[wings] @ v[k]
    offset = {"body_offset": dict(zip(BODY.names, delta.tolist(), strict=True)),
              "definition": "orbit state at phase 0 minus the trim state (body); its position "
                            "part turns with the plan's yaw"}
    return Plan(s=s, v=v, states=list(design.states), kind=kind, lost=lost, offset=offset)


class Tracking(Controller):
    """A controller tracking a Plan: v_k = v_ref,k + controller.step(s_k, s_ref,k), k the
    wingbeats since reset() (module docstring). The wrapped controller's own reference is the
    planned state; its feedback is what it adds to the planned command."""

    def __init__(self, controller: Controller, plan: Plan):
        self.controller, self.plan = controller, plan
        self.name = f"{controller.name}+plan"
        self.k = 0

    @property
    def stats(self):
        return getattr(self.controller, "stats", [])

    def __getattr__(self, name):  # spectral_radius, K, ... of the wrapped controller
        if name == "controller":
            raise AttributeError(name)
        return getattr(self.controller, name)

    def reset(self):
        self.k = 0
        self.controller.reset()

    def step(self, estimate, reference=None):
        k = self.k
        self.k += 1
        return self.plan.command(k) + self.controller.step(estimate, self.plan.state(k))


__all__ = ["AXES", "Plan", "Tracking", "load_plan", "plan_reference"]
