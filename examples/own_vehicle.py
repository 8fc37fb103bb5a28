"""Your own vehicle: a preset changed with the fields that go together, trimmed at hover.

    python examples/own_vehicle.py

Three changes of the blowfly MFI, each keeping the preset consistent (docs/your-own-work.md):
- 20 % heavier, same shape and size: the inertia grows with the mass (I ~ m at a fixed size);
- 10 % longer wings, same planform: the area grows with the length squared, the chord with it,
  and the thorax reaches less stroke (the air damps the longer wing more);
- a thorax tuned to 160 Hz, flapped at its resonance: the frequency and the resonance together.
Each is trimmed at hover (ocp.trim.hover_trim: the wingbeat-averaged model), and the trimmed
wingbeat's mean lift is checked on the full flapping model (analysis.forces.hover_forces, a
quadrature of the instantaneous forces, not the averaged model the trim solved).
"""

from __future__ import annotations

import argparse
import math

import vifs_sym as vs
from analysis.forces import hover_forces
from ocp.trim import hover_trim


def variants(base: vs.Insect) -> dict[str, vs.Insect]:
    """name -> vehicle: each change with the fields it drags along (replace_many validates
    them together)."""
    body, wing = base.raw["body"], base.raw["wing"]
    heavier, longer = 1.2, 1.1
    return {
        "preset": base,
        "20 % heavier": base.replace_many([
            ("body.mass_mg", body["mass_mg"] * heavier),
            ("body.inertia_mg_mm2", [i * heavier for i in body["inertia_mg_mm2"]])]),
        "10 % longer wings": base.replace_many([
            ("wing.length_mm", wing["length_mm"] * longer),
            ("wing.area_mm2", wing["area_mm2"] * longer ** 2),
            ("wing.chord_max_mm", wing["chord_max_mm"] * longer),
            # the air damps a longer wing more (~ length^5): the thorax's Q of 3 then
            # allows less stroke reach (the preset's check says how much: below 107.5 deg)
            ("actuator.stroke_reach_deg", 105.0)]),
        "160 Hz thorax": base.replace_many([
            ("kinematics.frequency_hz", 160.0), ("actuator.resonance_hz", 160.0)]),
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--species", default="blowfly_mfi")
    args = ap.parse_args(argv)
    out = {}
    print(f"{'vehicle':20s}{'mass':>9s}{'amplitude':>11s}{'peak/limit':>12s}"
          f"{'power':>10s}{'lift/weight':>13s}")
    print(f"{'':20s}{'mg':>9s}{'deg':>11s}{'':>12s}{'W/kg':>10s}{'full model':>13s}")
    for name, ins in variants(vs.Insect.preset(args.species)).items():
        trim = hover_trim(ins)
        amplitude = math.degrees(trim.kinematics["amplitude_left"])
        # the trimmed wingbeat on the full model: its mean vertical force against the weight
        checked = hover_forces(ins, u=trim.u)
        row = {"mass_kg": ins.body.mass, "amplitude_deg": amplitude,
               "peak_torque_to_limit": trim.peak_actuator_torque / trim.torque_limit,
               "actuator_power_W_kg": trim.power_per_mass,
               "lift_to_weight": checked.vertical_force_ratio}
        out[name] = row
        print(f"{name:20s}{ins.body.mass * 1e6:9.1f}{amplitude:11.1f}"
              f"{row['peak_torque_to_limit']:12.3f}{row['actuator_power_W_kg']:10.1f}"
              f"{row['lift_to_weight']:13.4f}")
    return out


if __name__ == "__main__":
    main()
