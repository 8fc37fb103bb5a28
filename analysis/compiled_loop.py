"""The LQR loop with its Kalman filter compiled end to end (docs/design-notes.md).

analysis.closed_loop.ClosedLoop.fly runs the loop from Python: one call of the compiled
wingbeat, then NumPy for the readings, the filter and the controller, every wingbeat. With an
LQR everything between two wingbeats is a few constant matrices, so here the whole loop is one
CasADi Function of one closed-loop wingbeat, from the state at a wingbeat boundary to the next:

1. the LQR command v = -K s from the filter's prior (or from the true deviation, feedback
   "truth"; with integral action the position sum carried along as a state of its own),
   its control parameters z = z_orbit + M v clipped into the kinematic ranges and the
   stroke reach as ocp.design.DesignModel.feasible_command does (fmin/fmax), and where that
   clipped, v re-projected onto the axes (least squares, as ClosedLoop.fly);
2. the plant's wingbeat: the RK4 steps of the Simulator's own step function (plant dynamics
   and outputs), the command held over the wingbeat, the same step times;
3. the wingbeat-mean readings plus the wingbeat's noise vector (an input: drawn from the seed
   before the run, one vector per wingbeat, with the same rng calls as ClosedLoop.fly), the
   motion-capture sample where there is one, the Kalman filter's correction (with this
   wingbeat's gain, an input as the noise is: KalmanFilter.gain) and prediction (the linear map,
   or the nominal vehicle's wingbeat from the prior: the same RK4 steps with the nominal
   parameters, or the nominal model's own where a gust or a thorax mismatch changes the plant's
   Function; ClosedLoop.predict);
4. the wingbeat's logs: peak commanded and applied torque, saturated share, mean power.

mapaccum chains a fixed number of these wingbeats (`chunk`) into one Function, compiled to C
once (vifs_sym.integrators.compile_function) and called through a buffer bound to NumPy memory
chunk after chunk, so neither the build nor the compile depends on the run's length. The
loop's numbers (gains, filter matrices, orbit, bounds, plant parameters) are an input, packed
into one vector: a new tuning or noise level reuses the compiled library (the structure is
built in: which states the filter and the LQR use, the readings, the motion capture's latency).

`CompiledLoop(loop).fly()` returns the same FlightResult as `loop.fly()`, summarised by the
same function, so either can serve the CLI. The numbers agree to round-off
(tests/test_compiled_loop.py). Two differences: the controller's time per wingbeat is not
measured (it runs inside the compiled wingbeat; the log holds NaN, the summary's controller
times are NaN), and the run is checked for divergence after every chunk, not every wingbeat
(at most chunk - 1 wingbeats of garbage are integrated; the result stops at the same wingbeat
with the Simulator's message, the last good state it quotes equal to round-off). A run of n
wingbeats computes ceil(n / chunk) chunks; the wingbeats past n are dropped. The default chunk
of 10 wingbeats makes fly()'s own cost per call from Python (binding, divergence check, ~20-30
us) a few us per wingbeat; inside C the loop costs about what the plant's wingbeat costs alone
(benchmarks/closed_loop.py).
"""

from __future__ import annotations

import copy
import math
import time

import casadi as ca
import numpy as np

from ocp.design import AXES, POSITION
from ocp.kalman import position_before_end
from ocp.lqr import LQR
from vifs_sym.body import BODY
from vifs_sym.controls import CONTROLS, control_bounds, control_layout
from vifs_sym.generator import TORQUE_COMMAND
from vifs_sym.integrators import (
    SimResult,
    SimulationError,
    bind_buffer,
    check_result,
    compile_function,
)
from vifs_sym.layout import Layout

from .closed_loop import APPLIED, ClosedLoop, FlightLog, FlightResult, summarize
from .controllers import compiles_end_to_end

# the logs of one wingbeat, as one output vector
BEAT_LOG = Layout([("log", ["torque_commanded", "torque_applied", "saturated", "power",
                            "clipped"])])


def _matrix_layout(shapes: dict[str, tuple[int, int]]) -> Layout:
    """One block per named matrix, its entries column-major (CasADi's order)."""
    return Layout([(name, [f"{name}[{i},{j}]" for j in range(c) for i in range(r)])
                   for name, (r, c) in shapes.items()])


class CompiledLoop:
    """A ClosedLoop with an LQR, flown by one compiled Function per `chunk` wingbeats."""

    def __init__(self, loop: ClosedLoop, chunk: int = 10, compiled: bool = True):
        if not isinstance(loop.controller, LQR):
            raise ValueError(f"the compiled loop takes an LQR; this loop's controller is "
                             f"{type(loop.controller).__name__}")
        if chunk < 1:
            raise ValueError(f"chunk = {chunk}; expected >= 1 wingbeat")
        self.loop, self.chunk = loop, chunk
        d, plant, kf = loop.design, loop.plant, loop.filter
        self.n_read = 0 if kf is None else len(kf.measurement.names)
        nk = len(loop.controller.idx)
        shapes = {"p": (plant.param.size, 1), "h": (1, 1), "x_orbit": (plant.nx, 1),
                  "z_orbit": (len(CONTROLS), 1), "mixer": (len(CONTROLS), len(AXES)),
                  "mixer_pinv": (len(AXES), len(CONTROLS)), "lower": (len(CONTROLS), 1),
                  "upper": (len(CONTROLS), 1), "stroke_max": (1, 1), "torque_limit": (1, 1),
                  "K": (len(AXES), nk + len(loop.controller.position))}
        if kf is not None:
            nf, nm = len(kf.states), self.n_read
            shapes.update({"A": (nf, nf), "B": (nf, len(AXES)), "C": (nm, nf),
                           "D": (nm, len(AXES)), "y0": (nm, 1)})
            if loop.predictor is not None:
                shapes["p_predictor"] = (loop.predictor.model.param.size, 1)
        self.shapes, self.constants = shapes, _matrix_layout(shapes)
        if loop.predictor not in (None, loop.simulator) and (
                loop.predictor.steps_per_beat != loop.simulator.steps_per_beat):
            raise ValueError("the predictor must take the plant's steps per wingbeat")
        beat = self._beat_function()
        n_accum = 3 + (kf is not None) + loop.controller.integral
        acc = beat.mapaccum(f"{beat.name()}_acc", chunk, n_accum)
        # the chunk: the loop's constants given once (mapaccum repeats them for each wingbeat)
        ins = [ca.MX.sym(beat.name_in(i), beat.size1_in(i), beat.size2_in(i) * (
            chunk if n_accum <= i < beat.n_in() - 1 else 1)) for i in range(beat.n_in())]
        fn = ca.Function(f"vifs_lqr_loop_{plant.drive}_{d.steps_per_beat}_{chunk}", ins,
                         acc(*ins), beat.name_in(), beat.name_out())
        self.function = compile_function(fn) if compiled else fn
        self.compiled = compiled and self.function is not fn

    def rerun(self, scenario) -> CompiledLoop:
        """This compiled loop flying ClosedLoop.rerun(scenario): the same compiled Function."""
        out = copy.copy(self)
        out.loop = self.loop.rerun(scenario)
        return out

    # ------------------------------------------------------------------------------------------
    # the Function of one closed-loop wingbeat

    def _beat_function(self) -> ca.Function:
        loop = self.loop
        d, plant, kf, sim = loop.design, loop.plant, loop.filter, loop.simulator
        S = sim.steps_per_beat
        na, nz = len(AXES), len(CONTROLS)
        x, v_prev = ca.MX.sym("x", plant.nx), ca.MX.sym("v_previous", na)
        z_prev, t0 = ca.MX.sym("z_previous", nz), ca.MX.sym("beat_start")
        g = ca.MX.sym("constants", self.constants.size)
        c = {name: ca.reshape(self.constants.get(g, name), *shape)
             for name, shape in self.shapes.items()}
        carry, carry_names = [x, v_prev, z_prev], ["x", "v", "z"]
        if kf is not None:
            prior, noise = ca.MX.sym("prior", len(kf.states)), ca.MX.sym("noise", self.n_read)
            gain = ca.MX.sym("gain", len(kf.states) * self.n_read)  # this wingbeat's L, col-major
            carry.append(prior)
            carry_names.append("prior")
        ctl = loop.controller
        if ctl.integral:  # the LQR's position sum (ocp.lqr.LQR), carried last
            q = ca.MX.sym("position_sum", len(ctl.position))
            carry.append(q)
            carry_names.append("position_sum")

        # 1. the command, from the prior (the filter's states, the rest of s at 0) or the truth
        lqr_states = [d.states[i] for i in loop.controller.idx]
        if kf is None:
            s = ca.vertcat(x - c["x_orbit"], v_prev)
            e = s[loop.controller.idx]
        else:
            # kf.full(): the states the filter leaves out (position, without motion capture) at 0
            e = ca.vertcat(*[prior[kf.states.index(n)] if n in kf.states else ca.MX(0)
                             for n in lqr_states])
        if ctl.integral:
            q_next = q + e[ctl.position]
            e = ca.vertcat(e, q)
        v = -ca.mtimes(c["K"], e)
        z = c["z_orbit"] + ca.mtimes(c["mixer"], v)
        entries = ca.vertsplit(ca.fmin(ca.fmax(z, c["lower"]), c["upper"]))
        lay = control_layout()
        for w in ("left", "right"):
            a, o = lay.index(f"amplitude_{w}"), lay.index(f"offset_{w}")
            entries[a] = ca.fmin(entries[a], 2 * (c["stroke_max"] - ca.fabs(entries[o])))
        z_ok = ca.vertcat(*entries)
        clipped = ca.mmax(ca.fabs(z_ok - z)) > 1e-12
        v = ca.if_else(clipped, ca.mtimes(c["mixer_pinv"], z_ok - c["z_orbit"]), v)

        # 2. the plant's wingbeat: the Simulator's steps and step times, the command held
        steps = sim.step_function.mapaccum(S)
        u = ca.vertcat(z_ok, z_prev, t0)
        times = t0 + c["h"] * ca.DM(np.arange(S)).T
        X, Y = steps(x, ca.repmat(u, 1, S), c["p"], times, c["h"])
        out = plant.output
        commanded = Y[[out.index(n) for n in TORQUE_COMMAND], :]
        applied = Y[[out.index(n) for n in APPLIED], :]

        # 3. the readings and the filter
        results = [X[:, -1], v, z_ok]
        if kf is not None:
            m = kf.measurement
            read = [out.index(n) for n in m.names if n in out.names]

            def readings(x_start, X_beat, Y_beat):  # as ClosedLoop.readings
                y_beat = ca.sum2(Y_beat[read, :]) / S
                if m.mocap is None:
                    return y_beat
                # the sample on the wingbeat's step boundaries, rows as position_before_end
                # reads them
                columns = ca.horzsplit(
                    ca.horzcat(x_start, X_beat)[plant.state.indices(POSITION), :])
                P = np.empty(S + 1, dtype=object)
                for j, column in enumerate(columns):
                    P[j] = column
                return ca.vertcat(y_beat, position_before_end(P, d.period, m.mocap.latency))

            y = readings(x, X, Y) + noise
            if loop.predictor is None:
                y_hat = c["y0"] + ca.mtimes(c["C"], prior) + ca.mtimes(c["D"], v)
                s_next = ca.mtimes(c["A"], prior) + ca.mtimes(c["B"], v)
            else:  # ClosedLoop.predict: the nominal vehicle's wingbeat from the prior
                x_hat = c["x_orbit"] + ca.vertcat(*[
                    prior[kf.states.index(n)] if n in kf.states else ca.MX(0)
                    for n in plant.state.names])
                predict = loop.predictor.step_function.mapaccum(S)
                X_hat, Y_hat = predict(x_hat, ca.repmat(u, 1, S), c["p_predictor"], times,
                                       c["h"])
                y_hat = readings(x_hat, X_hat, Y_hat)
                s_hat = ca.vertcat(X_hat[:, -1] - c["x_orbit"], v)
                s_next = s_hat[d.index(kf.states)]
            L = ca.reshape(gain, len(kf.states), self.n_read)
            results.append(s_next + ca.mtimes(c["A"], ca.mtimes(L, y - y_hat)))
        if ctl.integral:
            results.append(q_next)

        # 4. the logs
        tc = ca.fabs(commanded)
        log = ca.vertcat(ca.mmax(tc), ca.mmax(ca.fabs(applied)),  # in BEAT_LOG's order
                         ca.sum2(ca.sum1(tc > c["torque_limit"]) > 0) / S,
                         ca.sum2(Y[out.index("actuator_power"), :]) / S, clipped)
        results += [X, ca.vertcat(commanded, applied), log]
        names = [f"{n}_next" for n in carry_names] + ["X", "torques", "log"]
        inputs, in_names = carry + [t0], carry_names + ["beat_start"]
        if kf is not None:
            inputs += [noise, gain]
            in_names += ["noise", "gain"]
            results.append(y)
            names.append("readings")
        return ca.Function("lqr_loop_beat", inputs + [g], results, in_names + ["constants"],
                           names)

    def pack_constants(self) -> np.ndarray:
        """The loop's numbers as the Function's `constants` input, read from the loop now (a
        changed gain or noise level is picked up by the next fly())."""
        loop = self.loop
        d, kf, lay = loop.design, loop.filter, self.constants
        lo, hi = control_bounds(d.insect)  # as DesignModel.feasible_command
        f = loop.plant_p[loop.plant.param.index("frequency")]
        values = {"p": loop.plant_p, "h": 1.0 / (f * loop.simulator.steps_per_beat),
                  "x_orbit": d.x_orbit, "z_orbit": d.z_orbit, "mixer": d.mixer,
                  "mixer_pinv": np.linalg.pinv(d.mixer), "lower": lo, "upper": hi,
                  "stroke_max": d.insect.limits.stroke_max,
                  "torque_limit": loop.insect.actuator.torque_limit, "K": loop.controller.K}
        if kf is not None:
            m = kf.measurement
            values.update({"A": kf.A, "B": kf.B, "C": m.C, "D": m.D, "y0": m.y0})
            if loop.predictor is not None:
                values["p_predictor"] = loop.predictor_p
        g = np.zeros(lay.size)
        for name, value in values.items():
            lay.set(g, name, np.reshape(np.asarray(value, float), self.shapes[name]
                                        ).ravel(order="F"))
        return g

    # ------------------------------------------------------------------------------------------
    # a flight

    def fly(self, progress=None) -> FlightResult:
        loop = self.loop
        sc, d, plant, kf = loop.scenario, loop.design, loop.plant, loop.filter
        f = loop.insect.kinematics.frequency
        T, S, C = 1.0 / f, loop.simulator.steps_per_beat, self.chunk
        n = max(1, int(round(sc.duration * f)))
        n_chunks = math.ceil(n / C)
        N, nr = n_chunks * C, self.n_read
        t_wall = time.perf_counter()
        rng = np.random.default_rng(sc.seed)
        noise = np.zeros((N, nr))
        for k in range(n if kf is not None else 0):  # ClosedLoop.fly's draws, in its order
            noise[k] = sc.noise_scale * kf.measurement.std * rng.standard_normal(nr)
        beat_start = np.arange(N) * T
        # the filter's gain of each wingbeat (KalmanFilter.gain), column-major as CasADi reads
        gains = np.zeros((N, 0 if kf is None else kf.L.size))
        for k in range(N if kf is not None else 0):
            gains[k] = kf.gain(k).ravel(order="F")
        x0 = loop.start_state()
        start = [x0, np.zeros(len(AXES)), d.z_orbit.copy()]
        if kf is not None:
            start.append(np.zeros(len(kf.states)))  # the prior after KalmanFilter.reset()
        if loop.controller.integral:
            start.append(np.zeros(len(loop.controller.position)))  # after LQR.reset()
        # the whole run's results, each chunk writing its rows in place (rows: wingbeats, or
        # steps for X and the torques; X like SimResult.x, row k S the start of wingbeat k)
        carry = [np.zeros((N, a.size)) for a in start]
        X = np.zeros((N * S + 1, plant.nx))
        X[0] = x0
        torques = np.zeros((N * S, len(TORQUE_COMMAND) + len(APPLIED)))
        logs, readings = np.zeros((N, BEAT_LOG.size)), np.zeros((N, nr))
        mapped = [beat_start] + ([noise, gains] if kf is not None else [])
        per_beat = [(a, 1) for a in carry] + [(X[1:], S), (torques, S), (logs, 1)] + (
            [(readings, 1)] if kf is not None else [])

        def rows(a, j, steps=1):  # chunk j's rows of a run-long array
            return a[j * C * steps:(j + 1) * C * steps]

        buf, evaluate = bind_buffer(
            self.function, [*start, *(rows(a, 0) for a in mapped), self.pack_constants()],
            [rows(a, 0, s) for a, s in per_beat])
        diverged, flown = None, n
        for j in range(n_chunks):
            if j:  # bind chunk j: its start is the previous chunk's last wingbeat's end
                for i, a in enumerate(carry):
                    buf.set_arg(i, memoryview(a[j * C - 1]))
                for i, a in enumerate(mapped, start=len(start)):
                    buf.set_arg(i, memoryview(rows(a, j).reshape(-1)))
                for i, (a, s) in enumerate(per_beat):
                    buf.set_res(i, memoryview(rows(a, j, s).reshape(-1)))
            evaluate()
            bad = self._first_diverged_beat(X, j * C, min((j + 1) * C, n))
            if bad is not None:
                flown, diverged = bad
                break
            if progress is not None:
                progress(min((j + 1) * C, n), n)
        lg = self._log(flown, X, carry, torques, logs, readings)
        wall = time.perf_counter() - t_wall
        summary = summarize(loop, lg, wall, diverged)
        return FlightResult(insect=loop.insect.name, scenario=sc, design=d, log=lg,
                            summary=summary, diverged=diverged)

    def _first_diverged_beat(self, X, k0, k1):
        """(k, message) of the first of the wingbeats k0..k1-1 whose states in X leave the
        model's domain, with the message Simulator.step(check=True) gives there; or None."""
        plant, S = self.loop.plant, self.loop.simulator.steps_per_beat
        f = self.loop.plant_p[plant.param.index("frequency")]
        T, h = 1.0 / f, 1.0 / (f * S)

        def beats(a, b):  # wingbeats a..b-1 as the SimResult Simulator.step checks
            return SimResult(t=a * T + h * np.arange((b - a) * S + 1), x=X[a * S:b * S + 1],
                             y=np.zeros(((b - a) * S, 0)), state=plant.state,
                             output=plant.output, steps_per_beat=S, frequency=f)
        try:
            check_result(beats(k0, k1))
        except SimulationError as e:
            k = k0 + (e.result.meta["diverged_at_step"] - 1) // S
            try:
                check_result(beats(k, k + 1))
            except SimulationError as one:
                return k, str(one)
        return None

    def _log(self, n, X, carry, torques, logs, readings) -> FlightLog:
        """The FlightLog of the first n wingbeats, as ClosedLoop.fly writes it."""
        loop = self.loop
        d, plant, kf, S = loop.design, loop.plant, loop.filter, loop.simulator.steps_per_beat
        x = X[:n * S + 1:S]
        v = carry[1][:n]
        v_prev = np.vstack([np.zeros((1, len(AXES))), v[:-1]])[:n]
        truth = np.hstack([x[:n] - d.x_orbit, v_prev])
        if kf is None:
            estimate = truth.copy()
        else:
            prior = np.vstack([np.zeros((1, len(kf.states))), carry[3][:n - 1]])[:n]
            estimate = np.zeros_like(truth)
            estimate[:, d.index(kf.states)] = prior
        body = plant.state.indices(BODY.names)
        lg = BEAT_LOG
        return FlightLog(
            t=np.arange(n + 1) * d.period, x=x.copy(), estimate=estimate, truth=truth,
            v=v.copy(), z=carry[2][:n].copy(),
            torque_commanded=lg.get(logs[:n], "torque_commanded").copy(),
            torque_applied=lg.get(logs[:n], "torque_applied").copy(),
            saturated=lg.get(logs[:n], "saturated").copy(),
            power=lg.get(logs[:n], "power").copy(),
            clipped=lg.get(logs[:n], "clipped") > 0.5,
            readings=readings[:n].copy() if kf is not None else np.zeros((0, 0)),
            controller_time=np.full(n, np.nan),
            t_fine=np.arange(n * S + 1) * d.period / S, x_fine=X[:n * S + 1, body].copy(),
            torque_fine=torques[:n * S, :len(TORQUE_COMMAND)].copy(),
            applied_fine=torques[:n * S, len(TORQUE_COMMAND):].copy(),
            state_names=list(plant.state.names), body=body, estimate_names=list(d.states),
            reading_names=[] if kf is None else list(kf.measurement.names), solver=[])



def flight_runner(loop: ClosedLoop) -> ClosedLoop | CompiledLoop:
    """What flies a built loop as `vifs fly` and the studies fly it: the loop compiled end to
    end where its controller's registry entry says so (analysis.controllers), else the loop
    itself (the controller from Python between the compiled wingbeats). Both have
    fly(progress) and rerun(scenario)."""
    return CompiledLoop(loop) if compiles_end_to_end(loop.scenario) else loop
