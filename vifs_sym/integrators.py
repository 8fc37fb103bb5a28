"""Fixed-step integration of a FlightModel as CasADi Functions, and C code generation.

- `explicit_rk_step(dynamics, method)`: one step of an explicit Runge-Kutta method (RK4 default)
  as a Function (x, u, p, t, h) -> x_next, written as SX so it can be code-generated.
- `Simulator`: whole runs. One wingbeat of `steps_per_beat` steps is a mapaccum of the step (the
  outputs y are sampled at the start of every step); it is compiled to C once (cached on disk,
  keyed by a hash of the generated source and the compiler command) and a run of n wingbeats is
  a mapaccum of the compiled wingbeat, so a whole simulation is one call from Python.
- `compile_function(fn)`: C code generation, `cc -O3`, cache, `casadi.external`. Where no compiler
  works it warns once and returns the Function itself (CasADi's virtual machine): same numbers,
  slower.

The input u is held constant over each step. With prescribed kinematics u is usually constant over
a wingbeat (the control rate); with the actuator drive it can change every step.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from .layout import Layout

TABLEAUS = {
    "euler": ([[]], [1.0], [0.0]),
    "midpoint": ([[], [0.5]], [0.0, 1.0], [0.0, 0.5]),
    "rk4": ([[], [0.5], [0.0, 0.5], [0.0, 0.0, 1.0]], [1 / 6, 1 / 3, 1 / 3, 1 / 6],
            [0.0, 0.5, 0.5, 1.0]),
}


class SimulationError(RuntimeError):
    """A simulation left the model's domain (non-finite state, Euler singularity)."""


def explicit_rk_step(dynamics: ca.Function, method: str = "rk4") -> ca.Function:
    """x_next = x + h sum b_i k_i for the Butcher tableau of `method`."""
    if method not in TABLEAUS:
        raise ValueError(f"method = {method!r}; expected one of {sorted(TABLEAUS)}")
    a, b, c = TABLEAUS[method]
    nx, nu, npar = (dynamics.size1_in(i) for i in range(3))
    x, u, p = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("p", npar)
    t, h = ca.SX.sym("t"), ca.SX.sym("h")
    ks = []
    for i in range(len(b)):
        xi = x + h * sum((a[i][j] * ks[j] for j in range(i) if a[i][j] != 0), ca.SX.zeros(nx))
        ks.append(dynamics(xi, u, p, t + c[i] * h))
    x_next = x + h * sum((b[i] * ks[i] for i in range(len(b)) if b[i] != 0), ca.SX.zeros(nx))
    # The stages repeat much of the right-hand side (the wing kinematics of stages 2 and 3 are
    # identical): common-subexpression elimination removes a third of the operations.
    x_next = ca.cse(x_next)
    return ca.Function(f"{method}_step", [x, u, p, t, h], [x_next],
                       ["x", "u", "p", "t", "h"], ["x_next"])


def one_beat_map(model, steps_per_beat: int, method: str = "rk4") -> ca.Function:
    """(x0, u, p) -> x(T): the flow of the model over one wingbeat from phase 0, with the
    integrator the Simulator uses (steps_per_beat fixed steps of `method`, u held), as SX.

    This is the exact one-wingbeat map x_{k+1} = F(x_k, u_k, p) of the discrete system a
    controller acting once per wingbeat sees; its Jacobian in x at a periodic orbit is the
    monodromy matrix (Floquet multipliers), in u the input matrix of the per-wingbeat
    linearisation (ocp.linearize)."""
    step = explicit_rk_step(model.dynamics, method)
    x, u, p = (ca.SX.sym(n, s) for n, s in (("x", model.nx), ("u", model.nu),
                                           ("p", model.param.size)))
    f = p[model.param.index("frequency")]
    h = 1 / (f * steps_per_beat)
    xk = x
    for k in range(steps_per_beat):
        xk = step(xk, u, p, k * h, h)
    return ca.Function("one_beat", [x, u, p], [xk], ["x0", "u", "p"], ["xT"])


# ----------------------------------------------------------------------------------------------
# C code generation

_warned_no_compiler = False


def cache_dir() -> Path:
    return Path(os.environ.get("VIFS_CACHE_DIR", Path.home() / ".cache" / "vifs_sym"))


def compiler() -> str | None:
    return os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")


def compile_function(fn: ca.Function, flags: tuple[str, ...] = ("-O3",)) -> ca.Function:
    """fn as compiled C (cached); fn itself, with one warning, where no compiler works."""
    global _warned_no_compiler
    cc = compiler()
    name = fn.name()
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    cg.add(fn)
    source = cg.dump()
    command = [cc or "cc", *flags, "-fPIC", "-shared"]
    key = hashlib.sha256((source + " ".join(command) + ca.__version__).encode()).hexdigest()[:20]
    target = cache_dir() / f"{name}_{key}.so"
    if not target.exists():
        try:
            if cc is None:
                raise FileNotFoundError("no C compiler found (set CC, or install gcc)")
            target.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
                src = Path(tmp) / f"{name}.c"
                src.write_text(source)
                so = Path(tmp) / f"{name}.so"
                subprocess.run([*command, str(src), "-o", str(so), "-lm"], check=True,
                               capture_output=True, text=True)
                os.replace(so, target)  # atomic: a half-written library is never loaded
        except (OSError, subprocess.CalledProcessError) as e:
            if not _warned_no_compiler:
                detail = getattr(e, "stderr", "") or str(e)
                warnings.warn(
                    f"vifs_sym: C compilation failed ({detail.strip()[:200]}); using CasADi's "
                    "virtual machine instead (same results, slower)", RuntimeWarning, stacklevel=2
                )
                _warned_no_compiler = True
            return fn
    return ca.external(name, str(target))


# ----------------------------------------------------------------------------------------------
# Simulation


@dataclass
class SimResult:
    """t (N+1,), x (N+1, nx): states at every step boundary; y (N, ny): outputs at t[:-1]."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    state: Layout
    output: Layout
    steps_per_beat: int
    frequency: float
    meta: dict = field(default_factory=dict)

    def s(self, name: str) -> np.ndarray:
        """One state over time."""
        return self.x[:, self.state.index(name)]

    def o(self, name: str) -> np.ndarray:
        """One output over time (at t[:-1])."""
        return self.y[:, self.output.index(name)]

    def beat_means(self, beat: int = -1) -> dict[str, float]:
        """Every output averaged over one wingbeat (default the last)."""
        n = self.y.shape[0] // self.steps_per_beat
        k = beat % n
        seg = self.y[k * self.steps_per_beat:(k + 1) * self.steps_per_beat]
        return self.output.to_dict(seg.mean(axis=0))

    def beat_peaks(self, beat: int = -1) -> dict[str, float]:
        """max |output| over one wingbeat (default the last)."""
        n = self.y.shape[0] // self.steps_per_beat
        k = beat % n
        seg = self.y[k * self.steps_per_beat:(k + 1) * self.steps_per_beat]
        return self.output.to_dict(np.abs(seg).max(axis=0))


class Simulator:
    """Fixed-step simulation of a FlightModel, compiled to C by default.

    outputs=False records only the states (the model outputs y are not evaluated), which is
    what a closed loop that needs only the state wants; runs are then about a third faster."""

    def __init__(self, model, steps_per_beat: int = 40, method: str = "rk4",
                 compiled: bool = True, outputs: bool = True):
        if steps_per_beat < 1:
            raise ValueError(f"steps_per_beat = {steps_per_beat}; expected >= 1")
        self.model = model
        self.steps_per_beat = steps_per_beat
        self.method = method
        self.outputs = outputs
        step = explicit_rk_step(model.dynamics, method)
        x, u, p, t, h = step.sx_in()
        y = ca.cse(model.y_function(x, u, p, t)) if outputs else ca.SX(0, 1)
        one = ca.Function("vifs_step", [x, u, p, t, h], [step(x, u, p, t, h), y],
                          ["x", "u", "p", "t", "h"], ["x_next", "y"])
        S = steps_per_beat
        # one wingbeat: S steps at t0 + k h; its inputs are per step (U) or per wingbeat (t0)
        acc = one.mapaccum(S)
        x0, U = ca.MX.sym("x0", model.nx), ca.MX.sym("U", model.nu, S)
        pm, t0, hm = ca.MX.sym("p", model.param.size), ca.MX.sym("t0"), ca.MX.sym("h")
        X, Y = acc(x0, U, pm, t0 + hm * ca.DM(np.arange(S)).T, hm)
        beat = ca.Function(f"vifs_beat_{model.drive}_{S}{'' if outputs else '_x'}",
                           [x0, U, pm, t0, hm], [X[:, -1], X, Y],
                           ["x0", "U", "p", "t0", "h"], ["x_end", "X", "Y"])
        self.step = one
        self.beat = compile_function(beat) if compiled else beat
        self.compiled = compiled and self.beat is not beat
        self._runs: dict[int, ca.Function] = {}

    def _run_function(self, n_beats: int) -> ca.Function:
        if n_beats not in self._runs:
            self._runs[n_beats] = self.beat.mapaccum(f"vifs_run_{n_beats}", n_beats)
        return self._runs[n_beats]

    def run(self, n_beats: int, x0=None, u=None, p=None, t0: float = 0.0,
            check: bool = True) -> SimResult:
        """Simulate n_beats wingbeats. u: one input vector (held), one per wingbeat
        (n_beats, nu) or one per step (n_beats * steps_per_beat, nu)."""
        m, S = self.model, self.steps_per_beat
        if n_beats < 1:
            raise ValueError(f"n_beats = {n_beats}; expected >= 1")
        x0 = m.x0 if x0 is None else np.asarray(x0, dtype=float).ravel()
        p = m.p0 if p is None else np.asarray(p, dtype=float).ravel()
        u = m.u0 if u is None else np.asarray(u, dtype=float)
        if x0.size != m.nx:
            raise ValueError(f"x0 has {x0.size} entries; expected {m.nx} ({m.state.names})")
        if p.size != m.param.size:
            raise ValueError(f"p has {p.size} entries; expected {m.param.size}")
        N = n_beats * S
        if u.ndim == 1:
            if u.size != m.nu:
                raise ValueError(f"u has {u.size} entries; expected {m.nu} ({m.input.names})")
            U = np.broadcast_to(u, (N, m.nu))
        elif u.shape == (n_beats, m.nu):
            U = np.repeat(u, S, axis=0)
        elif u.shape == (N, m.nu):
            U = u
        else:
            raise ValueError(f"u has shape {u.shape}; expected ({m.nu},), ({n_beats}, {m.nu}) "
                             f"per wingbeat or ({N}, {m.nu}) per step")
        f = p[m.param.index("frequency")]
        h = 1.0 / (f * S)
        T0 = t0 + h * S * np.arange(n_beats)
        _, X, Y = _call_buffered(self._run_function(n_beats), [
            x0[None, :], U, np.broadcast_to(p, (n_beats, p.size)), T0[:, None],
            np.full((n_beats, 1), h)])
        res = SimResult(t=t0 + h * np.arange(N + 1), x=np.vstack([x0[None, :], X]), y=Y,
                        state=m.state, output=m.output, steps_per_beat=S, frequency=f)
        if check:
            check_result(res)
        return res


def _call_buffered(fn: ca.Function, args: list[np.ndarray]) -> list[np.ndarray]:
    """Evaluate fn on NumPy memory through Function.buffer(), without conversion to DM.

    Each argument and result is given as its transpose in C order (rows = columns of the CasADi
    matrix), which is CasADi's column-major layout: for a run, one row per step."""
    buf, trigger = fn.buffer()
    keep = []
    for i, a in enumerate(args):
        a = np.ascontiguousarray(a, dtype=float)
        if a.size != fn.nnz_in(i):
            raise ValueError(f"input {fn.name_in(i)} has {a.size} numbers; expected "
                             f"{fn.nnz_in(i)}")
        keep.append(a)
        buf.set_arg(i, memoryview(a))
    outs = []
    for i in range(fn.n_out()):
        r = np.zeros((fn.size2_out(i), fn.size1_out(i)))
        outs.append(r)
        buf.set_res(i, memoryview(r))
    trigger()
    return outs


def check_result(res: SimResult) -> None:
    """Raise SimulationError where the run left the model's domain, saying what it reached."""
    bad = ~np.all(np.isfinite(res.x), axis=1)
    pitch = res.x[:, res.state.index("pitch")]
    bad |= np.cos(pitch) < 1e-3  # at or past +-90 deg, even between two samples
    if bad.any():
        k = int(np.argmax(bad))
        last = res.state.to_dict(res.x[max(k - 1, 0)])
        what = ("the state became non-finite" if not np.all(np.isfinite(res.x[k]))
                else f"pitch reached {np.degrees(pitch[k]):.1f} deg, where ZYX Euler angles are "
                     "singular")
        shown = ", ".join(f"{n}={last[n]:.3g}" for n in
                          ("x", "y", "z", "roll", "pitch", "yaw", "vx", "vy", "vz"))
        raise SimulationError(
            f"simulation diverged at t = {res.t[k]:.5f} s (step {k} of {len(res.t) - 1}): {what}; "
            f"last good state: {shown}"
        )
