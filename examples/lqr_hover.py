"""Linearise hover and design an LQR with python-control on the named state-space models.

    python examples/lqr_hover.py [--species blowfly_mfi]

1. Hover trim of the wingbeat-averaged model (ocp.trim.hover_trim) and its linearisation
   x' = A x + B z (ocp.linearize.linearize): `lin.ss(states)` is a python-control StateSpace
   whose states and inputs carry their names (roll, pitch, vx, ...; amplitude_left, ...).
2. The full flapping model's one-wingbeat map at its periodic hover orbit,
   x_{k+1} = Phi x_k + Gamma z_k (ocp.linearize.linearize_beat_map), the exact model of a
   controller that acts once per wingbeat: a discrete StateSpace with dt = one wingbeat.
3. An LQR on each (Bryson's rule: 5 deg, 5 cm/s, 5 rad/s, 5 deg of input): continuous on the
   averaged model; per wingbeat on the averaged model sampled with the input held over a
   wingbeat, and on the exact map. Each per-wingbeat gain is then applied to the exact map:
   a gain from the averaged model is only as good as that model is (docs/stability.md).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

import vifs_sym as vs
from ocp.linearize import COUPLED_STATES, linearize, linearize_beat_map
from ocp.trim import hover_trim, periodic_orbit


def bryson(names: list[str]) -> np.ndarray:
    """Diagonal Q: 1 / (acceptable deviation)^2, per state by its name."""
    dev = {"roll": math.radians(5), "pitch": math.radians(5), "vx": 0.05, "vy": 0.05,
           "vz": 0.05, "wx": 5.0, "wy": 5.0, "wz": 5.0}
    return np.diag([1 / dev[n] ** 2 for n in names])


def main(argv=None) -> dict:
    import control

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--species", default="blowfly_mfi")
    args = ap.parse_args(argv)
    ins = vs.Insect.preset(args.species)

    trim = hover_trim(ins)
    lin = linearize(ins, trim)
    avg = lin.ss(COUPLED_STATES)  # position and yaw are pure integrators: left out
    print(f"{ins.name}: averaged model, states {avg.state_labels}")
    print(f"  inputs {avg.input_labels}")
    print("  open-loop eigenvalues (1/s):",
          np.array2string(np.sort_complex(np.linalg.eigvals(avg.A)), precision=1))

    orbit = periodic_orbit(ins, trim)
    beat = linearize_beat_map(ins, orbit).ss(COUPLED_STATES)
    print(f"one-wingbeat map, dt = {beat.dt * 1e3:.2f} ms; Floquet multipliers:",
          np.array2string(np.sort_complex(np.linalg.eigvals(beat.A)), precision=3))

    Q = bryson(list(avg.state_labels))
    R = np.eye(avg.ninputs) / math.radians(5) ** 2
    K_cont, _, _ = control.lqr(avg, Q, R)  # continuous time, for the averaged model itself
    print("  continuous LQR on the averaged model: closed-loop eigenvalues (1/s)",
          np.array2string(np.sort_complex(np.linalg.eigvals(avg.A - avg.B @ K_cont)),
                          precision=1))
    # a controller that acts once per wingbeat: the averaged model sampled with the input
    # held over a wingbeat (zero-order hold), against the exact map; the same weights, the
    # continuous cost over one period
    avg_d = control.c2d(avg, beat.dt)
    K_avg, _, _ = control.dlqr(avg_d, Q * beat.dt, R * beat.dt)
    K_beat, _, _ = control.dlqr(beat, Q * beat.dt, R * beat.dt)
    out = {}
    for name, K in (("averaged design", K_avg), ("wingbeat-map design", K_beat)):
        rho = float(np.max(np.abs(np.linalg.eigvals(beat.A - beat.B @ K))))
        out[name] = rho
        print(f"  {name:20s} on the exact map: spectral radius {rho:.4f} per wingbeat "
              f"({'stable' if rho < 1 else 'UNSTABLE'})")
    return out


if __name__ == "__main__":
    main()
