"""The nonlinear MPC's QP path (ocp.nmpc): HPIPM through a FunctionBuffer bound once, and the
real-time iteration's preparation and feedback phases timed apart."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ocp.design import design_model
from ocp.nmpc import NonlinearMPC


def test_the_bound_qp_is_the_ordinary_conic_call_at_every_wingbeat(blowfly):
    """At every wingbeat the buffer's solution is the ordinary call's on the same data: the
    conic does not keep the result pointers it is given (bound once, only the first call wrote
    its solution), and an unbound input would be read as zeros."""
    design = design_model(blowfly)
    nmpc = NonlinearMPC(design, horizon=5, jacobian_nodes=1)
    s = np.zeros(len(design.states))
    s[design.states.index("roll")] = s[design.states.index("pitch")] = math.radians(5)
    solutions = []
    for _ in range(3):
        nmpc.step(s)
        q = nmpc._qp_in
        ref = nmpc.solver(h=nmpc._H, g=q["g"], a=ca.DM(nmpc.A_sp, q["a"]), lba=q["lba"],
                          uba=q["uba"], lbx=q["lbx"], ubx=q["ubx"])["x"].full().ravel()
        assert np.allclose(nmpc._qp_out["x"], ref, rtol=0, atol=1e-12 * np.abs(ref).max())
        solutions.append(ref)
        st = nmpc.stats[-1]
        assert st["qp_failures"] == 0
        assert 0 < st["feedback_s"] and st["preparation_s"] + st["feedback_s"] <= st["wall_s"]
        s = 0.5 * s
    assert np.abs(solutions[1] - solutions[0]).max() > 1e-3  # each wingbeat's own QP
