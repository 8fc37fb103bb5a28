"""Frequency responses of the hovering vehicle and the python-control models of linearize."""

from __future__ import annotations

import numpy as np
import pytest

import vifs_sym as vs
from analysis.frequency import actuator_bode, vehicle_bode
from ocp.linearize import COUPLED_STATES, INPUTS, linearize
from ocp.trim import hover_trim
from vifs_sym.controls import CONTROL_AXES, mixer


@pytest.fixture(scope="module")
def setup():
    ins = vs.Insect.preset("blowfly_mfi")
    return ins, linearize(ins, hover_trim(ins))


def test_vehicle_response_is_the_resolvent(setup):
    """G(jw) = C (jw I - A)^-1 B M at a few frequencies, by a direct linear solve."""
    ins, lin = setup
    f = np.array([0.3, 3.0, 30.0])
    b = vehicle_bode(ins, lin, f)
    C = np.zeros((3, 12))
    for i, n in enumerate(("roll", "pitch", "yaw")):
        C[i, lin.states.index(n)] = 1
    for k, fk in enumerate(f):
        G = C @ np.linalg.solve(2j * np.pi * fk * np.eye(12) - lin.A, lin.B @ mixer())
        assert np.allclose(b.response[k], G, rtol=1e-9, atol=1e-12)


def test_mixer_combines_the_wings(setup):
    M = mixer()
    assert M.shape == (len(INPUTS), len(CONTROL_AXES))
    j = list(CONTROL_AXES).index("differential_amplitude")
    assert M[INPUTS.index("amplitude_left"), j] == 0.5
    assert M[INPUTS.index("amplitude_right"), j] == -0.5


def test_named_state_space_models(setup):
    """python-control StateSpace of the body subsystem with names, and its poles = eig(A)."""
    _, lin = setup
    sys = lin.ss(COUPLED_STATES)
    assert list(sys.state_labels) == COUPLED_STATES and list(sys.input_labels) == INPUTS
    idx = [lin.states.index(n) for n in COUPLED_STATES]
    assert np.allclose(np.sort_complex(sys.poles()),
                       np.sort_complex(np.linalg.eigvals(lin.A[np.ix_(idx, idx)])))


def test_differential_amplitude_rolls_and_collective_offset_pitches(setup):
    """Signs a control engineer relies on, from the lever arms: more amplitude on the left wing
    (at +y) lifts the left side, torque_x = y f_z > 0, so the roll rate grows positive (right
    wing down); a forward stroke offset puts the lift ahead of the centre of mass, torque_y =
    -x f_z < 0, so the pitch rate grows negative (nose up)."""
    _, lin = setup
    Bm = lin.B @ mixer()
    axes = list(CONTROL_AXES)
    assert Bm[lin.states.index("wx"), axes.index("differential_amplitude")] > 0
    assert Bm[lin.states.index("wy"), axes.index("collective_offset")] < 0
    assert Bm[lin.states.index("vz"), axes.index("collective_amplitude")] > 0


def test_actuator_bode_peaks_at_resonance(setup):
    ins, _ = setup
    b = actuator_bode(ins, np.linspace(100, 200, 1001))
    assert b.freqs_hz[np.argmax(np.abs(b.response[:, 0, 0]))] == pytest.approx(150, abs=0.1)
