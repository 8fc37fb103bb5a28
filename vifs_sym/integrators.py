"""Fixed-step integration of a FlightModel as CasADi Functions, and C code generation.

- `explicit_rk_step(dynamics, method)`: one step of an explicit Runge-Kutta method (RK4 default)
  as a Function (x, u, p, t, h) -> x_next, written as SX so it can be code-generated.
- `Simulator`: one wingbeat of `steps_per_beat` steps is a mapaccum of the step (the outputs y
  are sampled at the start of every step); it is compiled to C once (cached on disk, keyed by a
  hash of the generated source and the compiler command) and called from Python through a
  Function buffer bound to NumPy memory (~1 us per call, against ~50 us of compute for the
  blowfly at 40 steps): `step` advances one wingbeat (a closed loop), `run` loops over
  wingbeats writing straight into the result arrays, so no Function is built per run length.
- `compile_function(fn)` (vifs_sym.cache): C code generation, `cc -O3`, a cache whose libraries
  are loaded only if private to the user and matching the digest recorded when they were
  compiled, `casadi.external`. Where no compiler works it warns once and returns the Function
  itself (CasADi's virtual machine): same numbers, slower.

The input u is held constant over each step. With prescribed kinematics u is usually constant over
a wingbeat (the control rate); with the actuator drive it can change every step.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from .cache import cache_dir, compile_function, compiler  # noqa: F401 (their home until now)
from .layout import Layout
from .protocol import ModelWithOutputs

TABLEAUS = {
    "euler": ([[]], [1.0], [0.0]),
    "midpoint": ([[], [0.5]], [0.0, 1.0], [0.0, 0.5]),
    "rk4": ([[], [0.5], [0.0, 0.5], [0.0, 0.0, 1.0]], [1 / 6, 1 / 3, 1 / 3, 1 / 6],
            [0.0, 0.5, 0.5, 1.0]),
}


class RunTooLarge(MemoryError):
    """A run whose result arrays would not fit in the memory there is; raised before any is
    allocated (numpy's lazy allocation would otherwise take the pages as the run writes them,
    until the machine swaps or the process is killed). need, available: bytes; fit: the most
    wingbeats that would fit."""

    def __init__(self, message: str, need: int, available: int, fit: int):
        super().__init__(message)
        self.need, self.available, self.fit = need, available, fit


def memory_available() -> int | None:
    """Bytes of memory that can be had now without swapping (Linux MemAvailable), capped by a
    container's cgroup limit and by the address-space limit (ulimit -v) where those are set;
    None where none of that can be told."""
    def number(path: str) -> int | None:
        try:
            with open(path, encoding="ascii") as f:
                return int(f.read().split()[0])
        except (OSError, ValueError, IndexError):  # absent, or "max"
            return None

    found = []
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    found.append(int(line.split()[1]) * 1024)
    except (OSError, ValueError, IndexError):
        pass
    for limit, usage in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                         ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
                          "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        lim, used = number(limit), number(usage)
        if lim is not None and used is not None and lim < 1 << 60:  # v1's "unlimited" is ~2^63
            found.append(max(lim - used, 0))
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        pages = number("/proc/self/statm")
        if soft != resource.RLIM_INFINITY and pages is not None:
            found.append(max(soft - pages * os.sysconf("SC_PAGE_SIZE"), 0))
    except (ImportError, OSError, ValueError):
        pass
    return min(found) if found else None


# The wingbeat Function holds every step: building it takes ~18 kB and ~80 us per step (the
# blowfly at 100000 steps: 1.8 GB and 8 s before the first step is taken), while its wingbeat
# is converged to ~6e-8 (m/s, rad/s) by 1280 steps: past this bound a run only costs more.
MAX_STEPS_PER_BEAT = 10000

# A run's arrays may take this share of the memory available: the rest is for the model, the
# plots and the files written from them, and for whatever else the machine runs.
MEMORY_SHARE = 0.5


def format_bytes(n: float) -> str:
    """1.38 GB; an integer too large for a float (a 400-digit --beats) by its power of ten."""
    if isinstance(n, float) and not math.isfinite(n):
        return "more than any machine has"
    if n >= 1e18:
        return f"~1e{len(str(int(n))) - 1} B"
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if abs(n) < 1000 or unit == "PB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1000
    return f"{n:.3g} PB"


class SimulationError(RuntimeError):
    """A simulation left the model's domain (non-finite state, Euler singularity).

    `result`: the SimResult up to and including the first step outside the domain."""

    def __init__(self, message: str, result: SimResult | None = None):
        super().__init__(message)
        self.result = result


def explicit_rk_step(dynamics: ca.Function, method: str = "rk4", cse: bool = True
                     ) -> ca.Function:
    """x_next = x + h sum b_i k_i for the Butcher tableau of `method`. cse: eliminate common
    subexpressions (below); for a large right-hand side run briefly in the virtual machine the
    elimination can cost more than it saves (4.7 s for a 512-phase averaged model)."""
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
    if cse:
        x_next = ca.cse(x_next)
    return ca.Function(f"{method}_step", [x, u, p, t, h], [x_next],
                       ["x", "u", "p", "t", "h"], ["x_next"])


def one_beat_map(model: ModelWithOutputs, steps_per_beat: int, method: str = "rk4",
                 outputs: bool = False, unrolled: bool = True) -> ca.Function:
    """(x0, u, p) -> x(T): the flow of the model over one wingbeat from phase 0, with the
    integrator the Simulator uses (steps_per_beat fixed steps of `method`, u held).

    This is the exact one-wingbeat map x_{k+1} = F(x_k, u_k, p) of the discrete system a
    controller acting once per wingbeat sees; its Jacobian in x at a periodic orbit is the
    monodromy matrix (Floquet multipliers), in u the input matrix of the per-wingbeat
    linearisation (ocp.linearize).

    outputs=True adds y_mean, the wingbeat mean of the model's outputs y sampled at the start of
    every step (as the Simulator samples them): what a sensor read once per wingbeat averages.
    unrolled=True writes the steps out as one SX expression (fastest to evaluate, and what
    small models want); unrolled=False chains them as an MX mapaccum of the SX step, whose
    Jacobian is built from the step's own (~10x faster to build for a model with sensors, the
    same numbers to round-off)."""
    step = explicit_rk_step(model.dynamics, method)
    if not unrolled:
        x, u, p, t, h = step.sx_in()
        y = model.y_function(x, u, p, t) if outputs else ca.SX(0, 1)
        one = ca.Function("beat_step", [x, u, p, t, h], [step(x, u, p, t, h), y])
        X0, U = ca.MX.sym("x", model.nx), ca.MX.sym("u", model.nu)
        P = ca.MX.sym("p", model.param.size)
        hm = 1 / (P[model.param.index("frequency")] * steps_per_beat)
        X, Y = one.mapaccum(steps_per_beat)(
            X0, ca.repmat(U, 1, steps_per_beat), ca.repmat(P, 1, steps_per_beat),
            hm * ca.DM(np.arange(steps_per_beat)).T, hm)
        res, names = [X[:, -1]], ["xT"]
        if outputs:
            res, names = res + [ca.sum2(Y) / steps_per_beat], names + ["y_mean"]
        return ca.Function("one_beat", [X0, U, P], res, ["x0", "u", "p"], names)
    x, u, p = (ca.SX.sym(n, s) for n, s in (("x", model.nx), ("u", model.nu),
                                           ("p", model.param.size)))
    f = p[model.param.index("frequency")]
    h = 1 / (f * steps_per_beat)
    xk, y_sum = x, 0
    for k in range(steps_per_beat):
        if outputs:
            y_sum = y_sum + model.y_function(xk, u, p, k * h)
        xk = step(xk, u, p, k * h, h)
    if outputs:
        return ca.Function("one_beat", [x, u, p], [xk, y_sum / steps_per_beat],
                           ["x0", "u", "p"], ["xT", "y_mean"])
    return ca.Function("one_beat", [x, u, p], [xk], ["x0", "u", "p"], ["xT"])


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

    The unit of work is the compiled wingbeat `beat` (S steps), always called through a
    Function buffer bound to NumPy memory (no conversion to DM per call):

    - `step(x, u, p, t0)` advances one wingbeat, for a closed loop with a controller between
      wingbeats; the wingbeat's states and outputs are left in `beat_states`, `beat_outputs`;
    - `run(n_beats, ...)` loops over the same wingbeat, each writing straight into its rows of
      the result arrays, and checks for divergence as it goes. Nothing is built per run length.

    outputs=False records only the states (the model outputs y are not evaluated), which is
    what a closed loop that needs only the state wants; runs are then about a third faster."""

    MAX_STEPS_PER_BEAT = MAX_STEPS_PER_BEAT

    # A checked run looks for divergence every CHECK_BEATS wingbeats: at most that many
    # wingbeats of garbage are integrated, and the check costs ~0.5 us per wingbeat, 1-3 % of
    # the blowfly's (benchmarks/simulate.py).
    CHECK_BEATS = 10

    def __init__(self, model: ModelWithOutputs, steps_per_beat: int = 40, method: str = "rk4",
                 compiled: bool = True, outputs: bool = True, cse: bool = True):
        if steps_per_beat < 1:
            raise ValueError(f"steps_per_beat = {steps_per_beat}; expected >= 1")
        if steps_per_beat > self.MAX_STEPS_PER_BEAT:
            raise ValueError(f"steps_per_beat = {steps_per_beat}; expected at most "
                             f"{self.MAX_STEPS_PER_BEAT} (the wingbeat is built with every step)")
        self.model = model
        self.steps_per_beat = steps_per_beat
        self.method = method
        self.outputs = outputs
        step = explicit_rk_step(model.dynamics, method, cse=cse)
        x, u, p, t, h = step.sx_in()
        x_next = step(x, u, p, t, h)
        if outputs and cse:
            # one CSE over the step and the outputs: y repeats the first stage's right-hand side
            # (removes ~16 % of the operations; the values are bitwise the same)
            x_next, y = ca.cse([x_next, model.y_function(x, u, p, t)])
        elif outputs:
            y = model.y_function(x, u, p, t)
        else:
            y = ca.SX(0, 1)
        one = ca.Function("vifs_step", [x, u, p, t, h], [x_next, y],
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
        self.step_function = one
        self.beat = compile_function(beat) if compiled else beat
        self.compiled = compiled and self.beat is not beat
        self._pitch = model.state.index("pitch")
        self._frequency = model.param.index("frequency")
        self._bind_step()

    # ------------------------------------------------------------------------------------------
    # one wingbeat at a time

    def _bind_step(self) -> None:
        """The buffers of step(), bound once. Row 0 of the state block is the wingbeat's input
        x0 and rows 1..S receive its states, so the block reads like SimResult.x."""
        m, S = self.model, self.steps_per_beat
        self._beat_x = np.zeros((S + 1, m.nx))
        self._beat_y = np.zeros((S, self.model.output.size if self.outputs else 0))
        self._beat_u = np.zeros((S, m.nu))
        self._beat_p = np.zeros(m.param.size)
        self._beat_t0, self._beat_h, self._beat_end = np.zeros(1), np.zeros(1), np.zeros(m.nx)
        self._beat_buffer, self._beat_eval = bind_buffer(  # both: evaluate needs the buffer
            self.beat, [self._beat_x[0], self._beat_u, self._beat_p, self._beat_t0, self._beat_h],
            [self._beat_end, self._beat_x[1:], self._beat_y])
        self.beat_states = _read_only(self._beat_x)
        self.beat_outputs = _read_only(self._beat_y)

    def step(self, x, u=None, p=None, t0: float = 0.0, check: bool = False) -> np.ndarray:
        """Advance one wingbeat from state x at time t0; return the state at its end (a new
        array).

        u: one input vector held over the wingbeat (default u0), or one per step
        (steps_per_beat, nu). After the call `beat_states` (S+1, nx) holds the states at the
        wingbeat's step boundaries (row 0 is x) and `beat_outputs` (S, ny) the outputs at the
        start of each step: read-only views of the buffers, overwritten by the next call (copy
        what you keep). The numbers are bitwise those of run(): its wingbeat k starts at
        t0 + (h S) k with h = 1 / (f S). check=True raises SimulationError like run() where the
        wingbeat leaves the model's domain (a few microseconds more)."""
        m = self.model
        x = np.asarray(x, dtype=float)
        if x.shape != (m.nx,):
            raise ValueError(f"x has shape {x.shape}; expected ({m.nx},) ({m.state.names})")
        self._beat_x[0] = x
        if u is None:
            self._beat_u[:] = m.u0
        else:
            u = np.asarray(u, dtype=float)
            if u.shape != (m.nu,) and u.shape != self._beat_u.shape:
                raise ValueError(f"u has shape {u.shape}; expected ({m.nu},) held or "
                                 f"{self._beat_u.shape} per step")
            self._beat_u[:] = u
        if p is None:
            self._beat_p[:] = m.p0
        else:
            p = np.asarray(p, dtype=float)
            if p.shape != self._beat_p.shape:
                raise ValueError(f"p has shape {p.shape}; expected ({m.param.size},)")
            self._beat_p[:] = p
        self._beat_t0[0] = t0
        self._beat_h[0] = 1.0 / (self._beat_p[self._frequency] * self.steps_per_beat)
        self._beat_eval()
        if check:
            bad = _first_bad(self._beat_x, self._pitch)
            if bad is not None:
                res = self._result(t0 + self._beat_h[0] * np.arange(self.steps_per_beat + 1),
                                   self._beat_x, self._beat_y, self._beat_p[self._frequency])
                _raise_diverged(res, bad, self.steps_per_beat)
        return self._beat_end.copy()

    # ------------------------------------------------------------------------------------------
    # whole runs

    @staticmethod
    def run_bytes(model: ModelWithOutputs, n_beats: int, steps_per_beat: int,
                  outputs: bool = True) -> int:
        """The bytes of the arrays that run(n_beats) fills: times, states at every step
        boundary and (outputs=True) the outputs at every step."""
        n = int(n_beats) * int(steps_per_beat)
        ny = model.output.size if outputs else 0
        return 8 * ((n + 1) * (model.nx + 1) + n * ny)

    def run(self, n_beats: int, x0=None, u=None, p=None, t0: float = 0.0,
            check: bool = True) -> SimResult:
        """Simulate n_beats wingbeats. u: one input vector (held), one per wingbeat
        (n_beats, nu) or one per step (n_beats * steps_per_beat, nu).

        check=True looks for divergence (non-finite state, pitch at +-90 deg) every
        CHECK_BEATS wingbeats and stops there with SimulationError, whose `result` holds the
        run up to the first step outside the domain."""
        m, S = self.model, self.steps_per_beat
        if n_beats < 1:
            raise ValueError(f"n_beats = {n_beats}; expected >= 1")
        require_run_fits(m, n_beats, S, self.outputs)
        x0 = m.x0 if x0 is None else np.asarray(x0, dtype=float).ravel()
        p = m.p0 if p is None else np.asarray(p, dtype=float).ravel()
        u = m.u0 if u is None else np.asarray(u, dtype=float)
        if x0.size != m.nx:
            raise ValueError(f"x0 has {x0.size} entries; expected {m.nx} ({m.state.names})")
        if p.size != m.param.size:
            raise ValueError(f"p has {p.size} entries; expected {m.param.size}")
        N = n_beats * S
        held = u.ndim == 1
        if held:
            if u.size != m.nu:
                raise ValueError(f"u has {u.size} entries; expected {m.nu} ({m.input.names})")
            U = np.ascontiguousarray(np.broadcast_to(u, (S, m.nu)))  # bound once
        elif u.shape == (n_beats, m.nu):
            U = np.repeat(u, S, axis=0)
        elif u.shape == (N, m.nu):
            U = np.ascontiguousarray(u)
        else:
            raise ValueError(f"u has shape {u.shape}; expected ({m.nu},), ({n_beats}, {m.nu}) "
                             f"per wingbeat or ({N}, {m.nu}) per step")
        f = p[self._frequency]
        h = 1.0 / (f * S)
        T0 = t0 + h * S * np.arange(n_beats)
        nx, nu = m.nx, m.nu
        X = np.empty((N + 1, nx))
        X[0] = x0
        Y = np.empty((N, self._beat_y.shape[1]))
        ny = Y.shape[1]
        # Wingbeat k reads its start state from row k S of X and writes rows k S + 1 .. (k+1) S:
        # the rows of a C-order array are the columns of CasADi's column-major matrices.
        buf, evaluate = bind_buffer(self.beat, [X[0], U[:S], p, T0[:1], np.array([h])],
                                     [np.empty(nx), X[1:S + 1], Y[:S]])
        xs, ys, us, ts = (memoryview(a.reshape(-1)) for a in (X, Y, U, T0))
        t = t0 + h * np.arange(N + 1)
        checked = 0  # rows of X checked so far
        for k in range(n_beats):
            a, b = k * S, (k + 1) * S
            if k:
                buf.set_arg(0, xs[a * nx:(a + 1) * nx])
                if not held:
                    buf.set_arg(1, us[a * nu:b * nu])
                buf.set_arg(3, ts[k:k + 1])
                buf.set_res(1, xs[(a + 1) * nx:(b + 1) * nx])
                buf.set_res(2, ys[a * ny:b * ny])
            evaluate()
            if check and ((k + 1) % self.CHECK_BEATS == 0 or k + 1 == n_beats):
                bad = _first_bad(X[checked:b + 1], self._pitch)
                if bad is not None:
                    _raise_diverged(self._result(t, X, Y, f), checked + bad, N)
                checked = b + 1
        return self._result(t, X, Y, f)

    def _result(self, t, x, y, frequency) -> SimResult:
        m = self.model
        return SimResult(t=t, x=x, y=y, state=m.state, output=m.output,
                         steps_per_beat=self.steps_per_beat, frequency=frequency)


def require_run_fits(model: ModelWithOutputs, n_beats: int, steps_per_beat: int,
                     outputs: bool = True) -> None:
    """RunTooLarge where Simulator.run's arrays for n_beats wingbeats would take more than
    MEMORY_SHARE of the memory available, saying what they need and how many wingbeats fit."""
    need = Simulator.run_bytes(model, n_beats, steps_per_beat, outputs)
    if need <= 1 << 26:  # 64 MB fits anywhere this runs: no look at /proc per short run
        return
    have = memory_available()
    if have is None or need <= MEMORY_SHARE * have:
        return
    per_beat = (Simulator.run_bytes(model, 2, steps_per_beat, outputs)
                - Simulator.run_bytes(model, 1, steps_per_beat, outputs))
    fit = int(MEMORY_SHARE * have // per_beat)
    raise RunTooLarge(
        f"{n_beats} wingbeats of {steps_per_beat} steps need {format_bytes(need)} for the "
        f"states and outputs, more than {MEMORY_SHARE:.0%} of the {format_bytes(have)} of "
        f"memory available; at most {fit} wingbeats fit", need, have, fit)


def _read_only(a: np.ndarray) -> np.ndarray:
    view = a.view()
    view.flags.writeable = False
    return view


def bind_buffer(fn: ca.Function, args: list[np.ndarray], results: list[np.ndarray]):
    """(FunctionBuffer, evaluate) of fn bound to NumPy memory, without conversion to DM.

    Each argument and result is given as its transpose in C order (rows = columns of the CasADi
    matrix), which is CasADi's column-major layout: for a wingbeat, one row per step. The arrays
    must be C-contiguous; the buffer keeps them alive (it holds raw pointers into them), and so
    must the caller do for anything bound later with set_arg / set_res."""
    buf, evaluate = fn.buffer()
    buf.bound_arrays = (args, results)
    for bind, arrays, size, name in ((buf.set_arg, args, fn.nnz_in, fn.name_in),
                                     (buf.set_res, results, fn.nnz_out, fn.name_out)):
        for i, a in enumerate(arrays):
            if a.size != size(i) or a.dtype != float or not a.flags.c_contiguous:
                raise ValueError(f"{name(i)} of {fn.name()}: {a.size} numbers ({a.dtype}); "
                                 f"expected {size(i)} contiguous floats")
            bind(i, memoryview(a.reshape(-1)))
    return buf, evaluate


_PITCH_CLEAR = math.acos(1e-3) - 1e-9  # the margin covers the rounding of cos


def _first_bad(x: np.ndarray, pitch: int) -> int | None:
    """The first row of the states x (rows = time) outside the model's domain, or None."""
    # cos(pitch) < 1e-3: at or past +-90 deg, even between two samples. The common case first,
    # at a third of the cost: all finite and |pitch| clear of acos(1e-3), which implies
    # cos(pitch) > 1e-3; the row search below runs only where that fails.
    if np.isfinite(x).all() and np.abs(x[:, pitch]).max() < _PITCH_CLEAR:
        return None
    with np.errstate(invalid="ignore"):  # cos(+-inf) is nan; the row is non-finite anyway
        bad = ~np.all(np.isfinite(x), axis=1) | (np.cos(x[:, pitch]) < 1e-3)
    return int(np.argmax(bad)) if bad.any() else None


def _raise_diverged(res: SimResult, k: int, n_steps: int) -> None:
    """SimulationError for the first bad step k of a run of n_steps steps, carrying the run up
    to and including step k."""
    last = res.state.to_dict(res.x[max(k - 1, 0)])
    pitch = res.x[k, res.state.index("pitch")]
    what = ("the state became non-finite" if not np.all(np.isfinite(res.x[k]))
            else f"pitch reached {np.degrees(pitch):.1f} deg, where ZYX Euler angles are "
                 "singular")
    # in the units a person reads them in, each group with its unit (the state itself is SI)
    groups = ((("x", "y", "z"), 1e3, "mm"), (("roll", "pitch", "yaw"), 180 / math.pi, "deg"),
              (("vx", "vy", "vz"), 1.0, "m/s (body frame)"),
              (("wx", "wy", "wz"), 1.0, "rad/s (body frame)"))
    shown = ", ".join(" ".join(f"{n}={last[n] * k_:.3g}" for n in names if n in last) + f" {u}"
                      for names, k_, u in groups if any(n in last for n in names))
    reached = replace(res, t=res.t[:k + 1].copy(), x=res.x[:k + 1].copy(),
                      y=res.y[:k].copy(), meta={**res.meta, "diverged_at_step": k})
    raise SimulationError(
        f"simulation diverged at t = {res.t[k]:.5f} s (step {k} of {n_steps}): {what}; "
        f"last good state: {shown}", result=reached)


def check_result(res: SimResult) -> None:
    """Raise SimulationError where the run left the model's domain, saying what it reached."""
    bad = _first_bad(res.x, res.state.index("pitch"))
    if bad is not None:
        _raise_diverged(res, bad, len(res.t) - 1)
