"""The closed loop: hover recovery of the full flapping model under an LQR designed on the
exact one-wingbeat map, with the true state or the onboard sensors through a Kalman filter.

    python examples/closed_loop.py [--feedback truth|onboard|mocap] [--duration 0.3]
                                   [--controller lqr|mpc]

analysis.closed_loop.Scenario says what to fly (controller, design model, feedback, start,
gust, mismatch, duration); ClosedLoop(insect, scenario) designs the loop (ocp.design: the
one-wingbeat map linearised at the periodic orbit, sensors included; ocp.lqr / ocp.mpc;
ocp.kalman) and `fly()` runs it on the full model with its actuators, returning a
FlightResult whose `summary` holds the recovery times, errors and peak torque. `vifs fly` is
this with plots and data.
"""

from __future__ import annotations

import argparse
import math

import vifs_sym as vs
from analysis.closed_loop import ClosedLoop, Scenario


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--species", default="blowfly_mfi")
    ap.add_argument("--controller", default="lqr", choices=["lqr", "mpc"])
    ap.add_argument("--feedback", default="truth", choices=["truth", "onboard", "mocap"])
    ap.add_argument("--duration", type=float, default=0.3, help="s of flight")
    args = ap.parse_args(argv)
    ins = vs.Insect.preset(args.species)

    sc = Scenario(controller=args.controller, feedback=args.feedback, duration=args.duration,
                  start={"roll": math.radians(5), "pitch": math.radians(5)})
    loop = ClosedLoop(ins, sc)
    r = loop.fly()
    s = r.summary
    print(f"{ins.name}: {args.controller.upper()} on the one-wingbeat map, {args.feedback} "
          f"feedback, from 5 deg of roll and pitch, {args.duration:g} s")
    rec = s["attitude_recovery_time_s"]
    print("  attitude within tolerance after "
          + ("never" if rec is None else f"{rec * 1e3:.0f} ms")
          + f"; final attitude error {s['final_attitude_error_deg']:.2f} deg")
    print(f"  peak commanded torque {s['peak_torque_commanded_Nm'] * 1e6:.2f} of "
          f"{s['torque_limit_Nm'] * 1e6:g} uN m" + ("" if r.diverged is None else
                                                   f"; DIVERGED: {r.diverged}"))
    return s


if __name__ == "__main__":
    main()
