"""Your own maneuver: any hover-to-hover move, planned at least effort and checked.

    python examples/own_maneuver.py [--dx-mm 3] [--dz-mm 2] [--yaw-deg 0] [--beats 25]

ocp.maneuver.Maneuver is the end of a maneuver: the start moved by (dx, dy, dz) (inertial,
m; z up) and turned by dyaw (rad, to the left), at rest in hover. `vifs maneuver` knows four
(Maneuver.standard: yaw, hop, climb, saccade); any other is one line:

    Maneuver("diagonal", dx=0.003, dz=0.002)

ManeuverProblem(insect, trim.u, trim.x).solve(maneuver, n) plans it in n wingbeats at least
effort on the wingbeat-averaged model, inside the torque limit, the stroke range, the control
parameters' ranges and the tilt limit (ocp.maneuver_search.minimum_time: in the fewest
wingbeats); ocp.maneuver_verify.verify re-simulates the plan on a finer averaged model. Too
few wingbeats for the move: ManeuverError, naming the constraint that cannot be met.
--plan-out FILE writes the plan as `vifs maneuver --out` does, for `vifs fly --plan FILE`.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

import vifs_sym as vs
from ocp.maneuver import Maneuver, ManeuverProblem
from ocp.maneuver_verify import verify
from ocp.trim import hover_trim
from vifs_sym.body import BODY


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--species", default="blowfly_mfi")
    ap.add_argument("--dx-mm", type=float, default=3.0, help="forward (mm)")
    ap.add_argument("--dy-mm", type=float, default=0.0, help="to the left (mm)")
    ap.add_argument("--dz-mm", type=float, default=2.0, help="up (mm)")
    ap.add_argument("--yaw-deg", type=float, default=0.0, help="turn to the left (deg)")
    ap.add_argument("--beats", type=int, default=25, help="wingbeats to do it in")
    ap.add_argument("--plan-out", metavar="FILE", default=None,
                    help="write the plan here, for vifs fly --plan FILE (the closed loop)")
    args = ap.parse_args(argv)
    ins = vs.Insect.preset(args.species)
    trim = hover_trim(ins)
    man = Maneuver("own", dx=args.dx_mm * 1e-3, dy=args.dy_mm * 1e-3, dz=args.dz_mm * 1e-3,
                   dyaw=math.radians(args.yaw_deg))
    problem = ManeuverProblem(ins, trim.u, trim.x)
    res = problem.solve(man, args.beats)
    check = verify(problem, res)
    end = res.x[-1] - man.end_state(trim.x)
    print(f"{ins.name}: {man.describe()} in {res.n_beats} wingbeats "
          f"({res.n_beats / ins.kinematics.frequency * 1e3:.0f} ms), least effort")
    print(f"  planned end off the target by {np.linalg.norm(BODY.get(end, 'position')) * 1e3:.3g}"
          f" mm; peak input {check['max_peak_torque_ratio']:.3f} of the torque limit")
    print(f"  re-simulated ({check['resimulation']}): ends "
          f"{check['resim_final_position_error_m'] * 1e3:.3g} mm from the plan")
    if args.plan_out is not None:  # the record vifs maneuver --out writes: x, z_rad, kind
        Path(args.plan_out).write_text(json.dumps(res.to_dict()))
        print(f"  wrote {args.plan_out}: vifs fly --controller lqr --plan {args.plan_out} "
              "flies it in the closed loop")
    return {"n_beats": res.n_beats, "end_error_m": float(np.linalg.norm(
        BODY.get(end, "position"))), **check}


if __name__ == "__main__":
    main()
