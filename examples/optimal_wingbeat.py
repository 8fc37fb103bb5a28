"""The optimal hovering wingbeat: the actuator torques over one periodic wingbeat that hover
at the least mean positive actuator power, by direct collocation, verified by simulation.

    python examples/optimal_wingbeat.py [--species blowfly_mfi] [--intervals 40]
                                        [--objective positive_power]

ocp.wingbeat.WingbeatProblem states the problem (the thorax dynamics with the aerodynamic
load, the body held at hover, mean lift = weight and the other mean forces and torques zero,
|u| inside the torque limit); `solve()` returns a WingbeatSolution; ocp.wingbeat_verify.
verify_free re-simulates it in the compiled integrator, so the numbers printed are measured,
not the NLP's. `vifs wingbeat` is the whole study (with the kinematics family beside it).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

import vifs_sym as vs
from analysis.units import quantity
from ocp.wingbeat import WingbeatProblem
from ocp.wingbeat_verify import verify_free


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--species", default="blowfly_mfi")
    ap.add_argument("--intervals", type=int, default=40)
    ap.add_argument("--objective", default="positive_power",
                    choices=["positive_power", "aero_power", "input_energy"])
    args = ap.parse_args(argv)
    ins = vs.Insect.preset(args.species)

    prob = WingbeatProblem(ins, args.objective, n_intervals=args.intervals)
    sol = prob.solve()
    v = verify_free(sol)
    stroke = np.degrees(sol.x[:, prob.wings.index("stroke_l")])
    print(f"{ins.name}: optimal hovering wingbeat, {args.intervals} intervals, "
          f"{sol.stats['iterations']} IPOPT iterations")
    print(f"  mean positive actuator power {quantity(v.positive_power, 'W')}, aerodynamic "
          f"{quantity(v.aero_power, 'W')} (simulated)")
    print(f"  peak |u| {v.peak_torque / v.torque_limit:.3f} of the limit; left stroke "
          f"{stroke.min():.1f} .. {stroke.max():.1f} deg")
    print(f"  mean vertical force / weight - 1 = {v.lift_error:+.1e}; periodicity error "
          f"{math.degrees(v.periodicity_error or 0.0):.1e} deg after one wingbeat")
    return {"positive_power_W": v.positive_power, "lift_error": v.lift_error,
            "peak_torque_ratio": v.peak_torque / v.torque_limit}


if __name__ == "__main__":
    main()
