"""Your own controller in the loop of `vifs fly`: any object with reset() and step(estimate).

    python examples/own_controller.py [--feedback truth|onboard] [--duration 0.3]

analysis.closed_loop.loop_design gives the plant's linear model at the wingbeat rate that the
loop designs on (the exact one-wingbeat map of the full flapping model with its actuators,
ocp.design); build your controller on it and pass it to the loop,
`ClosedLoop(insect, scenario, design=design, controller=yours)`, which adds the Kalman filter on
the onboard sensors and the plant. `fly()` calls, once per wingbeat,

    v = controller.step(estimate)

where estimate is the deviation from the hover orbit over `design.states` (the body's 12
states, the wings' 8, the previous command's 6: with --feedback truth the true deviation, else
the filter's estimate) and v the next wingbeat's 6 control axes (rad, from the hover orbit:
`design.axes`). ocp.control_interface.Controller is the interface; the wing-trajectory
generator, the thorax's saturation, the sensors, the noise and the summary are those of
`vifs fly`. (To fly it from `vifs fly --controller`, give it an entry in
analysis.controllers.CONTROLLERS.)

The controller here: a discrete LQR of your own weights on the body's attitude, velocity and
rates alone (no position: nothing onboard measures it), with each command clipped to a rate
limit per wingbeat.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import scipy.linalg

import vifs_sym as vs
from analysis.closed_loop import ClosedLoop, Scenario, loop_design
from ocp.control_interface import Controller


class AttitudeLQR(Controller):
    """v = -K s on the attitude, velocity and rates, K from the design's (Phi, Gamma) and your
    weights; each axis moves at most `max_step_deg` from one wingbeat to the next."""

    name = "attitude-lqr"
    STATES = ["roll", "pitch", "yaw", "vx", "vy", "vz", "wx", "wy", "wz"]

    def __init__(self, design, attitude_deg=1.0, velocity_m_s=0.02, axis_deg=5.0,
                 input_weight=100.0, max_step_deg=3.0):
        # the wings and the previous command are part of the map's state: keep them in the
        # model (unweighted), or the gain would be designed for a different plant
        states = self.STATES + [n for n in design.states
                                if n.startswith(("stroke", "rotation")) or
                                n.endswith("_previous")]
        self.idx = design.index(states)
        A, B = design.Phi[np.ix_(self.idx, self.idx)], design.Gamma[self.idx, :]
        scale = {"roll": math.radians(attitude_deg), "pitch": math.radians(attitude_deg),
                 "yaw": math.radians(10 * attitude_deg), "wx": 0.1, "wy": 0.1, "wz": 0.1,
                 **dict.fromkeys(("vx", "vy", "vz"), velocity_m_s)}
        Q = np.diag([1 / scale[n] ** 2 if n in scale else 0.0 for n in states])
        R = input_weight * np.eye(B.shape[1]) / math.radians(axis_deg) ** 2
        P = scipy.linalg.solve_discrete_are(A, B, Q, R)
        self.K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        self.spectral_radius = float(max(abs(np.linalg.eigvals(A - B @ self.K))))
        self.max_step = math.radians(max_step_deg)
        self.v = np.zeros(B.shape[1])

    def reset(self) -> None:
        self.v = np.zeros_like(self.v)

    def step(self, estimate, reference=None):
        wanted = -self.K @ np.asarray(estimate)[self.idx]
        self.v = self.v + np.clip(wanted - self.v, -self.max_step, self.max_step)
        return self.v.copy()


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--species", default="blowfly_mfi")
    ap.add_argument("--feedback", default="truth", choices=["truth", "onboard"])
    ap.add_argument("--duration", type=float, default=0.3, help="s of flight")
    args = ap.parse_args(argv)
    ins = vs.Insect.preset(args.species)
    sc = Scenario(controller="lqr", feedback=args.feedback, duration=args.duration,
                  start={"roll": math.radians(5), "pitch": math.radians(5)})
    design = loop_design(ins, sc)  # the model the loop designs on
    loop = ClosedLoop(ins, sc, design=design, controller=AttitudeLQR(design))
    r = loop.fly()
    s = r.summary
    rec = s["attitude_recovery_time_s"]
    print(f"{ins.name}: {loop.controller.name}, {args.feedback} feedback, from 5 deg of roll "
          f"and pitch, {args.duration:g} s (closed-loop spectral radius on the design "
          f"{loop.controller.spectral_radius:.4f})")
    print("  attitude within 2 deg: " + ("not by the end" if rec is None else
                                         f"after {rec * 1e3:.0f} ms")
          + f"; final attitude error {s['final_attitude_error_deg']:.2f} deg")
    print(f"  peak commanded torque {s['peak_torque_commanded_Nm'] * 1e6:.2f} of "
          f"{s['torque_limit_Nm'] * 1e6:g} uN m" + ("" if r.diverged is None else
                                                   f"; DIVERGED: {r.diverged}"))
    return {**s, "spectral_radius": loop.controller.spectral_radius}


if __name__ == "__main__":
    main()
