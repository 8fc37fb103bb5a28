"""The insect and robot presets (drosophila, bumblebee, hawkmoth, robobee): published morphology,
hover at the nominal kinematics within the actuator limit, hover trim, and Reynolds numbers.

Published values: Berman & Wang 2007, J. Fluid Mech. 582, Table 1 (mass, wing length, mean chord,
frequency of the three insects); Ma et al. 2013, Science 340 (the RoboBee: 80 mg, ~15 mm wings,
~120 Hz). Reynolds numbers of the taxa as usually quoted with the mean wing-tip speed
(Drosophila ~100-150, Bombus ~1000-2000, Manduca ~5000-8000).
"""

from __future__ import annotations

import contextlib
import functools
import io
import json
import math
import re

import casadi as ca
import numpy as np
import pytest

import vifs_sym as vs
from analysis.cli import main
from ocp.trim import hover_trim
from vifs_sym.averaging import phase_samples
from vifs_sym.frames import euler_to_rotation
from vifs_sym.params import ParameterError

PRESETS = ("drosophila", "bumblebee", "hawkmoth", "robobee")
NU_AIR = 1.5e-5  # m^2/s, kinematic viscosity of air

# (mass mg, wing length mm, mean chord mm, frequency Hz): Berman & Wang 2007, Table 1
BERMAN_WANG = {
    "drosophila": (0.72, 2.02, 0.67, 254.0),
    "bumblebee": (175.0, 13.2, 4.02, 116.0),
    "hawkmoth": (1648.0, 51.9, 18.26, 26.3),
}
# Published Reynolds numbers (mean wing-tip speed, mean chord)
RE_PUBLISHED = {"drosophila": (100, 150), "bumblebee": (1000, 2000), "hawkmoth": (5000, 8000)}


# Built once per preset and shared by the tests (a model build and a trim each).
@functools.cache
def insect(name: str) -> vs.Insect:
    return vs.Insect.preset(name)


@functools.cache
def cli_forces(name: str) -> dict:
    """The JSON record of `vifs forces --species NAME` (built once per preset)."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["forces", "--species", name, "--json"])
    assert code == 0
    return json.loads(out.getvalue())


@functools.cache
def trim(name: str):
    return hover_trim(insect(name))


def reynolds_tip(ins: vs.Insect) -> float:
    """Re of the mean wing-tip speed 2 Phi f L (Phi the peak-to-peak stroke) and the mean chord."""
    k, w = ins.kinematics, ins.wing
    return 2 * k.stroke_amplitude * k.frequency * w.length * w.chord_mean / NU_AIR


def _rotation(pitch: float) -> np.ndarray:
    """Body -> inertial rotation at zero roll and yaw (the model's convention)."""
    return np.array(ca.DM(euler_to_rotation(0.0, pitch, 0.0)).full())


def test_presets_are_listed():
    assert set(PRESETS) <= set(vs.list_presets())


@pytest.mark.parametrize("name", sorted(BERMAN_WANG))
def test_insect_morphology_is_berman_wang_table_1(name):
    """Mass, wing length, frequency and area = length x mean chord are those of the table; the
    maximum chord is that of an elliptic planform, (4/pi) x mean chord, to the file's rounding."""
    mass, length, chord, freq = BERMAN_WANG[name]
    ins = insect(name)
    assert ins.body.mass == pytest.approx(mass * 1e-6, rel=1e-12)
    assert ins.wing.length == pytest.approx(length * 1e-3, rel=1e-12)
    assert ins.kinematics.frequency == pytest.approx(freq, rel=1e-12)
    assert ins.actuator.resonance_freq == pytest.approx(freq, rel=1e-12)
    assert ins.wing.area == pytest.approx(length * chord * 1e-6, rel=1e-3)
    assert ins.wing.chord_max == pytest.approx(4 / math.pi * chord * 1e-3, rel=1e-3)


def test_robobee_is_the_ma_2013_robot():
    """80 mg, ~15 mm wings, ~120 Hz (Ma et al. 2013), upright body with a horizontal stroke plane
    parallel to the body x-y plane, hinges straight above the centre of mass."""
    ins = insect("robobee")
    assert ins.body.mass == pytest.approx(80e-6)
    assert ins.wing.length == pytest.approx(15e-3)
    assert ins.kinematics.frequency == pytest.approx(120.0)
    assert ins.body.stroke_plane_angle == 0.0
    assert ins.body.hinge_offset[0] == 0.0 and ins.body.hinge_offset[2] > 0
    # the long axis is body z: the smallest principal moment
    assert ins.body.inertia[2] < min(ins.body.inertia[:2])


@pytest.mark.parametrize("name", PRESETS)
def test_hinge_is_above_the_centre_of_mass_at_the_hover_attitude(name):
    """Pitched nose-up by the stroke-plane angle (stroke plane horizontal), the hinge offset
    points straight up: geometry of the file's hinge_offset_mm against its stroke_plane_angle."""
    ins = insect(name)
    up = _rotation(-ins.body.stroke_plane_angle) @ np.asarray(ins.body.hinge_offset)
    assert np.hypot(up[0], up[1]) < 1e-4 * up[2]


@pytest.mark.parametrize("name", PRESETS)
def test_cli_forces_carry_the_weight_inside_the_torque_limit(name):
    """`vifs forces` (body level): rotated to the hover attitude (pitch = -stroke-plane angle),
    the mean force is 1.03-1.1 x the weight, and the peak actuator input is 80-95 % of the limit.
    Rotating is legitimate because at rest in still air the body-frame aerodynamic force does
    not depend on attitude; the direct evaluation at the hover attitude must agree."""
    ins, rec = insect(name), cli_forces(name)
    beta = ins.body.stroke_plane_angle
    fx, fz = rec["force_x_mean_N"], rec["force_z_mean_N"]
    vertical = fx * math.sin(beta) + fz * math.cos(beta)
    assert 1.03 <= vertical / rec["weight_N"] <= 1.1
    assert rec["actuator_input_within_limit"]
    assert 0.80 <= rec["peak_actuator_input_N_m"] / rec["torque_limit_N_m"] <= 0.95
    # the same model, evaluated with the body at its hover attitude
    model = vs.FlightModel(ins, drive="prescribed")
    x = model.x0.copy()
    x[model.state.index("pitch")] = -beta
    _, y = phase_samples(model, x, model.u0, model.p0, rec["n_phases"])
    f_b = np.stack([y[:, model.output.index(n)].mean() for n in ("force_x", "force_y", "force_z")])
    R = _rotation(-beta)
    assert (R @ f_b)[2] == pytest.approx(vertical, rel=1e-9)
    assert abs((R @ f_b)[0]) < 1e-9 * vertical  # no net horizontal force


@pytest.mark.parametrize("name", PRESETS)
def test_hover_trim(name):
    """Trim: balance at round-off, peak torque inside the limit, the stroke plane horizontal
    (pitch = -stroke-plane angle, the symmetric solution for a hinge above the centre of mass),
    lift = weight, and the amplitude that the quasi-steady scaling lift ~ amplitude^2 predicts
    from the nominal force ratio (to 1 %: rotational lift scales with the amplitude only)."""
    ins, t, rec = insect(name), trim(name), cli_forces(name)
    assert t.residual_relative < 1e-10
    assert t.peak_actuator_torque <= t.torque_limit
    assert math.degrees(t.x[4]) == pytest.approx(-math.degrees(ins.body.stroke_plane_angle),
                                                 abs=0.01)
    assert abs(t.x[3]) < 1e-8
    assert t.mean_lift == pytest.approx(ins.weight, rel=1e-8)
    beta = ins.body.stroke_plane_angle
    ratio = (rec["force_x_mean_N"] * math.sin(beta)
             + rec["force_z_mean_N"] * math.cos(beta)) / ins.weight
    expected = ins.kinematics.stroke_amplitude / math.sqrt(ratio)
    for w in ("left", "right"):
        assert t.kinematics[f"amplitude_{w}"] == pytest.approx(expected, rel=0.01)
        assert math.degrees(t.kinematics[f"aoa_mid_{w}"]) == pytest.approx(40.0, abs=1.0)


@pytest.mark.parametrize("name", sorted(RE_PUBLISHED))
def test_reynolds_number_is_the_published_one(name):
    """Re of the nominal stroke's mean wing-tip speed falls in the range published for the taxon."""
    lo, hi = RE_PUBLISHED[name]
    assert lo <= reynolds_tip(insect(name)) <= hi


def test_reynolds_numbers_against_the_reference_range():
    """The reference's quasi-steady model is meant for Re 30-1000: the fruit fly is inside it;
    the hawkmoth is above it even at the speed of the radius r2 L, and its file says so."""
    assert 30 <= reynolds_tip(insect("drosophila")) <= 1000
    moth = insect("hawkmoth")
    assert reynolds_tip(moth) * moth.wing.r2 > 1000
    text = (vs.params.SPECIES_DIR / "hawkmoth.toml").read_text()
    assert "stretch" in text and "30-1000" in text


@pytest.mark.parametrize("name", PRESETS)
def test_thorax_reach_is_near_the_largest_that_q_allows(name):
    """As in the blowfly preset, the stroke reach leaves ~10-25 % of the damping structural: the
    largest feasible reach that the loader reports is 1.05-1.15 x the preset's reach."""
    ins = insect(name)
    reach = math.degrees(ins.actuator.stroke_reach)
    with pytest.raises(ParameterError) as e:
        ins.replace("actuator.stroke_reach_deg", 1.2 * reach)
    largest = float(re.search(r"stroke_reach_deg below ([0-9.]+)", str(e.value)).group(1))
    assert 1.05 <= largest / reach <= 1.15
