"""The wingbeat in a tilted free stream (`vifs forces --speed U --body-pitch DEG`): the forces in
the stream's axes and the advance ratio of any wind, checked against the still-air rotation of
the hover forces, against the same flow posed a second way (the stream turned into a level
body's frame, or given as a wind), and against the left/right symmetry of the kinematics."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import vifs_sym as vs
from analysis.cli import main
from analysis.forces import FORCE_OUTPUTS, hover_forces
from vifs_sym.forward import stream_axes

DEG = math.pi / 180
N = 64  # phases: the rectangle rule is exact to round-off for both ways of posing a flow


@pytest.fixture(scope="module")
def bee():
    ins = vs.Insect.preset("bumblebee")
    return ins, vs.FlightModel(ins, drive="prescribed")


def forces(bee, ins=None, **kw):
    preset, model = bee
    return hover_forces(preset if ins is None else ins, n_phases=N, model=model, **kw)


def with_wind(ins, wind):
    return ins.replace("environment.wind_m_s", [float(v) for v in wind])


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def body_force(r):
    return np.array([r.mean["force_x"], r.mean["force_y"], r.mean["force_z"]])


def test_the_stream_axes_are_right_handed_with_lift_up_in_the_streams_vertical_plane():
    rng = np.random.default_rng(3)
    for v in [*rng.normal(size=(20, 3)), (-2, 0, 0), (0, 0, -1), (0, 0, 0)]:
        a = stream_axes(v, heading=0.4)
        np.testing.assert_allclose(a @ a.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(a) == pytest.approx(1, abs=1e-14)
        thrust, side, lift = a
        if np.linalg.norm(np.cross(v, [0, 0, 1])) > 1e-9:  # a stream with a vertical plane
            np.testing.assert_allclose(thrust, -np.asarray(v) / np.linalg.norm(v), atol=1e-14)
            assert abs(side[2]) < 1e-14 and lift[2] > 0
    np.testing.assert_allclose(stream_axes((0, 0, 0), heading=0.0), np.eye(3), atol=1e-15)


@pytest.mark.parametrize("pitch_deg", [None, -30.0, 20.0])
def test_without_a_stream_the_stream_axes_are_the_inertial_ones(bee, pitch_deg):
    """(a) In still air lift is the vertical force and thrust the horizontal one. At the hover
    attitude the stroke plane is horizontal, so lift is the two wings' lift outputs (the force
    along the stroke-plane normal, computed in the wing model); a body pitched p turns that
    force rigidly by the stroke plane's tilt p + beta, in the vertical plane."""
    ins, _ = bee
    hover = forces(bee)
    lift0 = hover.mean["lift_l"] + hover.mean["lift_r"]
    assert hover.stream_force[2] == pytest.approx(lift0, rel=1e-12)
    assert hover.stroke_plane_tilt == pytest.approx(0, abs=1e-12)
    r = forces(bee, pitch=None if pitch_deg is None else pitch_deg * DEG)
    thrust, side, lift = r.stream_force
    assert r.airspeed == 0 and r.advance_ratio == 0
    assert lift == pytest.approx(r.vertical_force, rel=1e-12)
    assert thrust == pytest.approx(r.horizontal_force, abs=1e-12 * lift0)
    tilt = 0.0 if pitch_deg is None else pitch_deg * DEG + ins.body.stroke_plane_angle
    assert r.stroke_plane_tilt == pytest.approx(tilt, abs=1e-12)
    t0 = hover.stream_force[0]  # ~0: the stroke is fore-aft symmetric
    assert lift == pytest.approx(lift0 * math.cos(tilt) - t0 * math.sin(tilt), rel=1e-12)
    assert thrust == pytest.approx(lift0 * math.sin(tilt) + t0 * math.cos(tilt),
                                   abs=1e-12 * lift0)
    assert side == pytest.approx(0, abs=1e-12 * lift0)


@pytest.mark.parametrize("speed, pitch_deg", [(2.0, -30.0), (1.0, 10.0), (3.5, -70.0)])
def test_a_pitched_body_in_a_stream_is_a_level_body_in_the_turned_stream(bee, speed, pitch_deg):
    """(b) Two ways of posing one flow: the body pitched p in the stream U from ahead, and the
    level body (pitch 0) in the wind that stream is in its own frame, Ry(p)^T (-U, 0, 0),
    given through environment.wind_m_s. Every wingbeat mean agrees, and so do the stream-axis
    forces (the level body's, projected by hand on the stream: thrust against the wind, lift
    perpendicular to it in the body's x-z plane) and the advance ratio. The stream-axis force
    has the body-frame force's norm."""
    ins, _ = bee
    p = pitch_deg * DEG
    tilted = forces(bee, speed=speed, pitch=p)
    wind = ry(p).T @ np.array([-speed, 0.0, 0.0])
    level = forces(bee, with_wind(ins, wind), pitch=0.0)
    for name, _ in FORCE_OUTPUTS:
        scale = max(abs(tilted.peak[name]), 1e-30)
        assert abs(tilted.mean[name] - level.mean[name]) < 1e-12 * scale, name
    f = body_force(level)  # the level body's frame is the inertial one
    along = -wind / speed
    up = np.array([-along[2], 0.0, along[0]])  # along rotated +90 deg in the x-z plane
    by_hand = (f @ along, f[1], f @ up)
    scale = np.linalg.norm(f)
    np.testing.assert_allclose(tilted.stream_force, by_hand, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(level.stream_force, by_hand, rtol=0, atol=1e-12 * scale)
    assert np.linalg.norm(tilted.stream_force) == pytest.approx(
        np.linalg.norm(body_force(tilted)), rel=1e-12)
    assert tilted.advance_ratio == pytest.approx(level.advance_ratio, rel=1e-12)
    tilt = p + ins.body.stroke_plane_angle
    assert tilted.stroke_plane_tilt == pytest.approx(tilt, abs=1e-12)
    assert level.stroke_plane_tilt == pytest.approx(tilt, abs=1e-12)


def test_the_stroke_plane_angle_acts_through_the_stroke_planes_tilt(bee):
    """body.stroke_plane_angle_deg sets the stroke plane against the body: with --body-pitch
    the stroke plane is tilted pitch + angle to the stream. Trading pitch for angle keeps the
    stream-axis forces (the body is at rest, so the hinge's place does not move the air past
    the wings) and changes the body-frame ones. At the hover attitude the body is pitched by
    -angle, so the angle changes nothing in the stream's axes there."""
    ins, _ = bee
    beta, delta = ins.body.stroke_plane_angle, 15 * DEG
    other = ins.replace("body.stroke_plane_angle_deg", math.degrees(beta - delta))
    a = forces(bee, speed=2.0, pitch=-20 * DEG)
    b = forces(bee, other, speed=2.0, pitch=-20 * DEG + delta)
    scale = np.linalg.norm(a.stream_force)
    np.testing.assert_allclose(a.stream_force, b.stream_force, rtol=0, atol=1e-12 * scale)
    assert a.stroke_plane_tilt == pytest.approx(b.stroke_plane_tilt, abs=1e-12)
    assert abs(a.mean["force_x"] - b.mean["force_x"]) > 0.01 * scale
    hover_a, hover_b = forces(bee, speed=2.0), forces(bee, other, speed=2.0)
    np.testing.assert_allclose(hover_a.stream_force, hover_b.stream_force, rtol=0,
                               atol=1e-12 * scale)


def test_the_advance_ratio_is_the_airspeeds_whatever_poses_it(bee):
    """(c) J = U / (2 Phi f R) with the preset's stroke (128 deg, 116 Hz, 13.2 mm) for a wind
    given through environment.wind_m_s, as for --speed (it read 0 for a wind), in any
    direction; a headwind and --speed are one flow, so the stream-axis forces agree too."""
    ins, _ = bee
    k, U = ins.kinematics, 2.0
    expected = U / (2 * k.stroke_amplitude * k.frequency * ins.wing.length)
    by_speed = forces(bee, speed=U)
    by_wind = forces(bee, with_wind(ins, (-U, 0, 0)))
    oblique = forces(bee, with_wind(ins, (-0.36 * U, 0.48 * U, -0.8 * U)))
    for r in (by_speed, by_wind, oblique):
        assert r.airspeed == pytest.approx(U, rel=1e-15)
        assert r.advance_ratio == pytest.approx(expected, rel=1e-9)
    np.testing.assert_allclose(by_wind.stream_force, by_speed.stream_force, rtol=1e-12)
    # a preset's wind and --speed add up: a 1 m/s tailwind at --speed 3 is a 2 m/s stream
    both = forces(bee, with_wind(ins, (1.0, 0, 0)), speed=3.0)
    assert both.advance_ratio == pytest.approx(expected, rel=1e-9)
    np.testing.assert_allclose(both.stream_force, by_speed.stream_force, rtol=1e-12)


def test_a_wing_that_does_not_move_has_no_finite_advance_ratio(capsys):
    """A stroke of 0 deg has no tip speed: J = U / 0 is infinite in a stream (null in the JSON)
    and 0 in still air; it was a ZeroDivisionError (exit 70)."""
    assert main(["forces", "--set", "kinematics.stroke_amplitude_deg=0", "--speed", "1",
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["advance_ratio"] is None
    assert main(["forces", "--set", "kinematics.stroke_amplitude_deg=0", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["advance_ratio"] == 0


@pytest.mark.parametrize("wind", [(0.0, 0.0, 0.0), (-1.5, 0.0, -1.0), (0.5, 0.0, 1.0)])
def test_a_pitched_body_in_a_stream_in_its_symmetry_plane_has_no_side_force(bee, wind):
    """(d) Mirror-symmetric kinematics (the preset's, no deviation) and a stream in the body's
    symmetry plane: at every phase no side force and no roll or yaw torque, both wings lift
    alike; the stream-axis side force is zero."""
    ins, _ = bee
    r = forces(bee, with_wind(ins, wind), speed=2.0, pitch=-20 * DEG)
    fz, tz = r.peak["force_z"], r.peak["torque_y"]
    assert fz > 1e-4 and tz > 1e-6  # the check sees real forces
    for name in ("force_y", "torque_x", "torque_z"):
        assert r.peak[name] < 1e-12 * (fz if name.startswith("force") else tz), name
    assert r.stream_force[1] == pytest.approx(0, abs=1e-12 * fz)
    assert r.mean["lift_l"] == pytest.approx(r.mean["lift_r"], rel=1e-12)


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_forces_cli_gives_the_stream_axes_in_text_and_json(capsys):
    argv = ("forces", "--species", "bumblebee", "--speed", "2", "--body-pitch", "-30",
            "--phases", str(N))
    code, text, err = run(capsys, *argv)
    assert code == 0, err
    code, out, err = run(capsys, *argv, "--json")
    assert code == 0, err
    rec = json.loads(out)
    assert rec["pitch_deg"] == pytest.approx(-30) and rec["airspeed_m_s"] == 2.0
    assert rec["stroke_plane_tilt_deg"] == pytest.approx(20, abs=1e-9)  # -30 + 50
    assert "stroke plane at 20 deg to the stream" in text
    rows = {line.split(",")[0].strip(): line.split() for line in text.splitlines()
            if line.startswith(("  thrust,", "  side,", "  lift,"))}
    for axis in ("thrust", "side", "lift"):
        si = rec[f"stream_{axis}_mean_N"]
        assert float(rows[axis][-2]) == pytest.approx(si * 1e3, rel=1e-3, abs=1e-9)
        assert float(rows[axis][-1]) == pytest.approx(si / rec["weight_N"], rel=1e-3, abs=1e-9)
    assert rec["stream_lift_mean_N"] == pytest.approx(rec["vertical_force_mean_N"], rel=1e-12)
    # with measured kinematics the option poses the same flow
    code, out, err = run(capsys, "forces", "--species", "drosophila", "--kinematics",
                         "drosophila_fry2005", "--speed", "1", "--body-pitch", "0", "--json",
                         "--phases", str(N))
    assert code == 0, err
    assert json.loads(out)["stroke_plane_tilt_deg"] == pytest.approx(45, abs=1e-9)


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "90.5", "-91", "x", ""])
def test_a_bad_body_pitch_is_one_line_naming_the_option(capsys, value):
    code, out, err = run(capsys, "forces", f"--body-pitch={value}")
    lines = err.strip().splitlines()
    assert code == 2 and out == "" and len(lines) == 1
    assert lines[0].startswith("vifs: error: ") and "--body-pitch" in lines[0]
    assert "from -90 to 90" in lines[0]


def test_fit_kinematics_json_carries_the_preset_keys_it_prints(capsys):
    argv = ("fit-kinematics", "drosophila_fry2005", "--species", "drosophila", "--phases", "32")
    code, text, err = run(capsys, *argv)
    assert code == 0, err
    code, out, err = run(capsys, *argv, "--json")
    assert code == 0, err
    keys = json.loads(out)["preset_keys"]
    printed = text.split("as a preset's [kinematics] keys (both wings):\n")[1].splitlines()
    pairs = dict(line.split(" = ") for line in printed)
    assert {f"kinematics.{k}" for k in pairs} == set(keys)
    for k, v in pairs.items():
        want = keys[f"kinematics.{k}"]
        if isinstance(want, str):
            assert v == f'"{want}"'
        else:
            assert float(v) == pytest.approx(want, rel=1e-5, abs=1e-12)
    # the keys are the preset's: --set takes them back
    ins = vs.Insect.preset("drosophila").replace_many(list(keys.items()))
    assert ins.kinematics.deviation_path == keys["kinematics.deviation_path"]
