"""Wing-thorax actuator of one wing (reference Sec. VI, Eq. 20):

    M0 q'' + B0 q' + K0 q = T0 u + Q_aero(q, q', body),      q = (stroke, rotation), |u_i| <= u_max

The matrices of the reference's source [33] are not published, so we derive them from the design
quantities of the preset (f0, Q, u_max, the strokes that u_max reaches, the coupling ratio):

1. Each axis i is a second-order system G_ii(s) = 1 / (J_i s^2 + b_i s + k_i). We read the text's
   "quality factor Q at f0" as: |G_ii| peaks at f0 and the peak is Q times the static gain.
   A damping ratio zeta gives a peak of 1 / (2 zeta sqrt(1 - zeta^2)) at w_n sqrt(1 - 2 zeta^2),
   so zeta^2 = (1 - sqrt(1 - 1/Q^2)) / 2 and w_n = 2 pi f0 / sqrt(1 - 2 zeta^2).
   (With the textbook zeta = 1/(2Q) the peak would sit 3 % below f0: 145.8 Hz for Q = 3.)
2. The torque limit must drive axis i through its reach R_i (peak to peak) at resonance:
   Q u_max / k_i = R_i / 2, so k_i = 2 Q u_max / R_i, J_i = k_i / w_n^2, b_i = 2 zeta w_n J_i.
3. Q is the quality factor of the wing flapping in air (the text: the actuator module "consists of
   the model of the electromechanical wings-thorax architecture and the aerodynamic damping on the
   wings"). When the model feeds the quasi-steady load Q_aero back, the structural damping is b_i
   less the aerodynamic damping that load represents: the describing-function equivalent of a drag
   moment k_a phi'|phi'| at amplitude R_1/2 and frequency w0, b_aero = 8/(3 pi) k_a w0 R_1/2, with
   k_a = 1/2 rho A C_D(aoa_mid) (r2 L)^3. The rotation axis carries no aerodynamic moment when the
   rotation axis lies at the quarter chord (x0 = 1/4), so b_2 stays whole there.
   Without the load (aero_load=False) B0 holds the whole b_i: the decoupled model of the text.
4. Coupling enters through the transmission: T0 = [[1, c], [c, 1]], so G = diag(G_11, G_22) T0 and
   |G_12| / |G_11| = |G_21| / |G_22| = c at every frequency, while G_11 and G_22 keep their peak
   at f0 and their ratio Q exactly.

The nonlinear term f(beta) of Eq. 19 is not modelled (the text drops it for Eq. 20 too).

Steps 1-3 give numbers per axis that vifs_sym.params computes (`thorax_design`), so that loading
a vehicle already refuses a thorax that cannot exist; this module turns them into the matrices
and the model.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .params import Insect, require_realisable_thorax, thorax_design
from .params import damping_for_peak as damping_for_peak  # kept importable from here


@dataclass(frozen=True)
class ThoraxMatrices:
    M0: np.ndarray
    B0: np.ndarray
    K0: np.ndarray
    T0: np.ndarray
    B_total: np.ndarray  # damping with the aerodynamic part included (the linear loaded model)
    zeta: float
    natural_frequency: float  # rad/s
    aero_damping: float  # equivalent aerodynamic damping of the stroke axis (N m s)
    aero_load: bool


def thorax_matrices(ins: Insect, aero_load: bool = True) -> ThoraxMatrices:
    """M0, B0, K0, T0 of Eq. 20. With aero_load the stroke axis's structural damping is what Q
    leaves after the drag; a thorax where nothing is left raises ParameterError."""
    d = thorax_design(ins)
    b = np.array(d.damping)
    b_struct = b.copy()
    if aero_load:
        require_realisable_thorax(ins, d)
        b_struct[0] = b[0] - d.aero_damping
    c = ins.actuator.coupling
    return ThoraxMatrices(
        M0=np.diag(d.inertia), B0=np.diag(b_struct), K0=np.diag(d.stiffness),
        T0=np.array([[1.0, c], [c, 1.0]]), B_total=np.diag(b), zeta=d.zeta,
        natural_frequency=d.natural_frequency, aero_damping=d.aero_damping, aero_load=aero_load,
    )


def wing_acceleration(mats: ThoraxMatrices, q, dq, u, gen_force):
    """q'' = M0^-1 (T0 u + Q_aero - B0 q' - K0 q) (works on CasADi expressions)."""
    rhs = ca.DM(mats.T0) @ u + gen_force - ca.DM(mats.B0) @ dq - ca.DM(mats.K0) @ q
    return ca.DM(np.linalg.inv(mats.M0)) @ rhs


def required_torque(mats: ThoraxMatrices, q, dq, ddq, gen_force):
    """The input u that makes the wing follow (q, q', q''): inverse dynamics of Eq. 20."""
    rhs = ca.DM(mats.M0) @ ddq + ca.DM(mats.B0) @ dq + ca.DM(mats.K0) @ q - gen_force
    return ca.DM(np.linalg.inv(mats.T0)) @ rhs


def frequency_response(mats: ThoraxMatrices, freqs_hz) -> np.ndarray:
    """G(j w) of the linear loaded model (B_total), shape (n, 2, 2): u -> (stroke, rotation)."""
    w = 2 * np.pi * np.asarray(freqs_hz, dtype=float)
    out = np.empty((w.size, 2, 2), dtype=complex)
    for i, wi in enumerate(w):
        s = 1j * wi
        out[i] = np.linalg.solve(mats.M0 * s**2 + mats.B_total * s + mats.K0, mats.T0)
    return out


def transfer_function(mats: ThoraxMatrices):
    """The same G(s) as a 2x2 python-control TransferFunction (inputs u1, u2; outputs stroke,
    rotation)."""
    import control

    num, den = [], []
    for i in range(2):
        row_den = [mats.M0[i, i], mats.B_total[i, i], mats.K0[i, i]]
        num.append([[mats.T0[i, j]] for j in range(2)])
        den.append([row_den, row_den])
    return control.tf(num, den, inputs=["u_stroke", "u_rotation"],
                      outputs=["stroke", "rotation"])
