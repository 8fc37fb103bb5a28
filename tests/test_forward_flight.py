"""Forward flight (issue 14): the free stream of `vifs forces --speed`, the forward-flight trim
and the bumblebee's power curve, against Galilean invariance and published bumblebee results."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import vifs_sym as vs
from analysis.cli import main
from analysis.forces import hover_forces
from ocp.trim import TrimError, forward_trim, power_curve
from vifs_sym.averaging import phase_samples
from vifs_sym.forward import forward_flight
from vifs_sym.frames import euler_to_rotation


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_a_headwind_is_forward_flight_in_still_air():
    """Galilean invariance: the body at rest in a headwind of U feels what the body flying
    forward at U through still air feels (its state's velocity R^T (U, 0, 0)): every output
    of the wingbeat, at every phase, to round-off."""
    ins = vs.Insect.preset("bumblebee")
    model = vs.FlightModel(ins)
    x = model.x0.copy()
    x[model.state.index("pitch")] = -ins.body.stroke_plane_angle
    speed = 2.5
    _, y_wind = phase_samples(model, x, model.u0, vs.model.model_params(
        forward_flight(ins, speed), model.environment), 64)
    R = np.array(euler_to_rotation(*model.state.get(x, "attitude")))
    x_moving = x.copy()
    model.state.set(x_moving, "velocity", R.T @ np.array([speed, 0.0, 0.0]))
    _, y_moving = phase_samples(model, x_moving, model.u0, model.p0, 64)
    scale = np.maximum(np.abs(y_wind).max(axis=0), 1e-30)
    assert np.max(np.abs(y_wind - y_moving) / scale) < 1e-12


def test_forces_in_a_free_stream_report_the_advance_ratio():
    """J = U / (2 Phi f R) with the preset's stroke (128 deg, 116 Hz, 13.2 mm)."""
    ins = vs.Insect.preset("bumblebee")
    r = hover_forces(ins, n_phases=64, speed=2.0)
    k = ins.kinematics
    expected = 2.0 / (2 * k.stroke_amplitude * k.frequency * ins.wing.length)
    assert r.advance_ratio == pytest.approx(expected, rel=1e-9)
    assert hover_forces(ins, n_phases=64).advance_ratio == 0


@pytest.fixture(scope="module")
def unbounded_curve():
    return power_curve(vs.Insect.preset("bumblebee"), [0.0, 1.5, 3.0, 4.5],
                       torque_limit=False)


def test_the_bumblebee_power_curve_is_flat_then_rises_as_published(unbounded_curve):
    """Dudley & Ellington (1990, J. Exp. Biol. 148:53-88) found the mechanical power of
    bumblebees 'independent of airspeed over a range from hovering flight to an airspeed of
    4.5 m/s' (quasi-steady analysis of their measured kinematics); Wu & Sun (2005, Acta Mech.
    Sinica 21:207-217, CFD on those kinematics) found it 'not very different from that of
    hovering' at low to medium speeds and 'relatively large at the highest speed' (4.5 m/s,
    advance ratio 0.66), a J-shaped curve. The model's aerodynamic power (what the wings give
    the air, the thorax aside) is within 10 % of hover's up to 3 m/s and clearly above it at
    4.5 m/s, where its advance ratio is Wu & Sun's within 0.05."""
    pts = {p.speed: p for p in unbounded_curve}
    assert all(p.trim is not None for p in pts.values())
    hover = pts[0.0].trim.aero_power
    for u in (1.5, 3.0):
        assert abs(pts[u].trim.aero_power / hover - 1) < 0.10
    assert pts[4.5].trim.aero_power > 1.2 * hover
    assert pts[4.5].advance_ratio == pytest.approx(0.66, abs=0.05)
    for p in pts.values():  # every point a trim: the force and torque balance to round-off
        assert p.trim.residual_relative < 1e-9


def test_the_power_curve_in_a_presets_headwind_is_the_curve_at_that_airspeed(unbounded_curve):
    """Hovering in a 1.5 m/s headwind (the preset's wind) is flying at 1.5 m/s in still air:
    the same trim and the same advance ratio (which once left the preset's wind out)."""
    ins = vs.Insect.preset("bumblebee").replace_many([("environment.wind_m_s", [-1.5, 0, 0])])
    (in_wind,) = power_curve(ins, [0.0], torque_limit=False)
    still = {p.speed: p for p in unbounded_curve}[1.5]
    # two solves of one least-power problem from other starts (measured: they agree to 1e-5);
    # without the preset's wind in it the advance ratio would be 0
    assert in_wind.advance_ratio == pytest.approx(still.advance_ratio, rel=1e-4)
    assert in_wind.trim.aero_power == pytest.approx(still.trim.aero_power, rel=1e-4)


def test_forward_flight_tilts_the_body_forward_and_uses_the_rotation_offset(unbounded_curve):
    """The body pitches nose down as the speed grows (tilting the stroke plane forward for
    thrust, as bumblebees do; Dudley & Ellington 1990, I), and the trim lowers the
    downstroke's angle of attack against the upstroke's (a positive rotation offset) where
    the downstroke meets the faster air."""
    pitch = [p.trim.x[vs.FlightModel(vs.Insect.preset("bumblebee")).state.index("pitch")]
             for p in unbounded_curve]
    assert pitch[0] < pitch[1] < pitch[2]
    offset = [p.trim.kinematics["rotation_offset_left"] for p in unbounded_curve]
    assert offset[0] == pytest.approx(0, abs=math.radians(0.5))
    assert offset[2] > math.radians(3) and offset[3] > offset[2]


def test_the_presets_thorax_limits_level_flight_and_says_so():
    """The bumblebee's thorax was sized for hover (92 % of its torque at the nominal stroke):
    inside the limit it trims at 1 m/s, and at 3 m/s it cannot, with the speed in the reason."""
    ins = vs.Insect.preset("bumblebee")
    t = forward_trim(ins, 1.0)
    assert t.peak_actuator_torque <= ins.actuator.torque_limit * (1 + 1e-6)
    with pytest.raises(TrimError, match="at 3 m/s"):
        forward_trim(ins, 3.0, u_nominal=t.u)


def test_power_curve_cli_writes_its_table_and_refuses_bad_speeds(tmp_path, capsys):
    code, out, err = run(capsys, "power-curve", "--species", "bumblebee", "--speeds", "0,1",
                         "--json", "--out", str(tmp_path))
    assert code == 0, err
    rec = json.loads(out)
    assert [p["speed_m_s"] for p in rec["points"]] == [0.0, 1.0]
    assert all(p["trimmed"] for p in rec["points"])
    assert (tmp_path / "power_curve.png").stat().st_size > 0
    assert json.loads((tmp_path / "power_curve.json").read_text()) == rec
    for bad in ("0:100:3", "1,x", "0:1:1"):
        code, _, err = run(capsys, "power-curve", "--speeds", bad)
        assert code == 2 and len(err.strip().splitlines()) == 1 and "--speeds" in err


def test_forces_and_trim_take_a_speed(capsys):
    code, out, err = run(capsys, "forces", "--species", "bumblebee", "--speed", "2", "--json",
                         "--phases", "64")
    assert code == 0, err
    rec = json.loads(out)
    assert rec["speed_m_s"] == 2.0 and 0.25 < rec["advance_ratio"] < 0.35
    code, _, err = run(capsys, "forces", "--speed", "nan")
    assert code == 2 and "--speed" in err
    code, out, err = run(capsys, "trim", "--species", "bumblebee", "--speed", "1", "--json")
    assert code == 0, err
    rec = json.loads(out)
    assert rec["speed_m_s"] == 1.0 and rec["periodic_orbit"]["periodicity_residual"] < 1e-9


def test_stability_in_forward_flight_keeps_the_averaged_models_longitudinal_accuracy():
    """About level flight at 1 m/s, as about hover, the averaged model's longitudinal
    eigenvalues are the full flapping model's Floquet multipliers, exp(lambda T), to 2 %
    (DESIGN.md: 1-2 % at hover); the orbit is periodic to round-off; the trim is the forward
    one."""
    from analysis.stability import hover_stability

    rep = hover_stability(vs.Insect.preset("bumblebee"), speed=1.0)
    assert rep.trim.speed == 1.0 and rep.orbit.residual < 1e-9
    assert rep.insect.environment.wind[0] == -1.0
    longitudinal = [c for c in rep.floquet.comparison if c["subsystem"] == "longitudinal"]
    assert len(longitudinal) == 4
    assert max(c["relative_difference_of_mu_minus_1"] for c in longitudinal) < 0.02


@pytest.mark.parametrize("command", ["fly", "terrain"])
def test_a_loop_in_a_headwind_without_a_trim_is_no_solution(command, capsys):
    """The closed loop is designed about the trim in the vehicle's air: in a 2 m/s headwind
    the blowfly has none, which is exit 4 with the trim's reason (it was an internal error)."""
    code, _, err = run(capsys, command, "--set", "environment.wind_m_s=[-2, 0, 0]", "--json")
    assert code == 4
    assert err.strip().splitlines()[-1].startswith("vifs: error: blowfly_mfi: no hover trim")
