"""A sensor study: what the ocelli and the halteres tell about attitude and rates.

    python examples/sensor_study.py [--species blowfly_mfi] [--beats 10] [--out DIR]

1. The ocelli's small-angle gain k_o (reading per rad of roll or pitch at upright,
   vifs_sym.sensors.ocelli.ocelli_gain) for receptors at several latitudes and acceptance
   cones, under the outdoor sky.
2. An open-loop flight from rest with the ocelli and the force-level halteres inside the
   compiled model (vifs_sym.FlightModel(..., sensors=[...]) and Simulator): the ocelli's
   y / k_o against the true roll and pitch, and the haltere pitch rate against the true rate
   averaged over one wingbeat (what the demodulation can report), after subtracting the
   beat-frequency bias calibrated over wingbeat 2, as docs/design-notes.md recommends.
   --out DIR writes the sensors figure (analysis.plots.sensors_figure).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

import vifs_sym as vs
from analysis.plots import beat_mean
from vifs_sym.integrators import Simulator
from vifs_sym.sensors.halteres import HalteresSensor
from vifs_sym.sensors.ocelli import Ocelli, ocelli_gain


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--species", default="blowfly_mfi")
    ap.add_argument("--beats", type=int, default=10)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    ins = vs.Insect.preset(args.species)

    print("ocelli gain k_o (per rad), outdoor sky")
    print("  latitude (deg)   point receptors   30 deg cones")
    for lat in (35, 55, 75):
        ks = [ocelli_gain(Ocelli(latitude=math.radians(lat), half_angle=math.radians(h)))
              for h in (0, 30)]
        print(f"  {lat:14d}   {ks[0]:15.3f}   {ks[1]:12.3f}")

    ocelli, halteres = Ocelli(), HalteresSensor()
    model = vs.FlightModel(ins, drive="prescribed", sensors=[ocelli, halteres])
    run = Simulator(model, steps_per_beat=40).run(args.beats)
    k = ocelli_gain(ocelli, model.environment.sky)
    pitch_est = run.o(f"{ocelli.name}_y2") / k
    pitch_err = np.degrees(np.max(np.abs(pitch_est - run.s("pitch")[:-1])))
    S, T = run.steps_per_beat, 1.0 / run.frequency
    truth = beat_mean(run.t, run.s("wy"), T)[:-1]
    reading = run.o("haltere_wy")
    bias = float(np.mean(reading[S:2 * S] - truth[S:2 * S]))
    late = slice(S, None)  # after the filters' first wingbeat
    rate_err = float(np.max(np.abs(reading[late] - bias - truth[late])))
    print(f"open loop, {args.beats} wingbeats: pitch reaches "
          f"{math.degrees(run.s('pitch')[-1]):.1f} deg")
    print(f"  ocelli y2 / k_o against the true pitch: largest error {pitch_err:.2f} deg")
    print(f"  haltere pitch rate: bias {bias:.2f} rad/s (calibrated over wingbeat 2); then "
          f"within {rate_err:.2f} rad/s of the beat-averaged true rate")
    if args.out:
        from pathlib import Path

        from analysis import plots
        from analysis.io import save_figure

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        path = save_figure(out / "sensors.png", plots.sensors_figure(
            run, ins.name, [ocelli, halteres], model.environment), dpi=120)
        print(f"wrote {path}")
    return {"ocelli_pitch_error_deg": pitch_err, "haltere_bias_rad_s": bias,
            "haltere_rate_error_rad_s": rate_err}


if __name__ == "__main__":
    main()
