"""Stroke deviation (the third wing angle) and the rotation offset (issue 14), against closed
forms: a flat wing heaving up and down, the angles of attack an offset gives, and the two-angle
wing frame that zero deviation must leave exactly as it was."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

import vifs_sym as vs
from vifs_sym import kinematics as km
from vifs_sym.aero import wing_frame

DEVIATION = math.radians(30.0)  # heave amplitude


def _heaving_model(ins):
    """The body held still, the stroke plane level, each wing flat (rotation 90 deg, chord along
    the stroke direction) at zero stroke, the span heaving as deviation = A cos 2 pi tau."""
    fk = km.FourierKinematics(1, deviation=True)
    model = vs.FlightModel(ins, kinematics=fk, body_fixed=True)
    c = np.zeros(fk.layout().size)
    for w in ("left", "right"):
        fk.layout().set(c, f"rotation_a0_{w}", math.pi / 2)
        fk.layout().set(c, f"deviation_a1_{w}", DEVIATION)
    return model, c


@pytest.fixture(scope="module")
def heave():
    ins = vs.Insect.preset("blowfly_mfi").replace_many([
        ("body.stroke_plane_angle_deg", 0.0), ("aero.smoothing_speed_m_s", 1e-6)])
    model, c = _heaving_model(ins)
    tau = (np.arange(400) + 0.5) / 400
    f = ins.kinematics.frequency
    F = model.function.map(tau.size)
    res = F.call({"x": np.zeros((model.nx, 1)), "u": c, "p": model.p0,
                  "t": (tau / f)[None, :]})
    return ins, model, tau, {k: np.array(v) for k, v in res.items()}


def test_a_flat_heaving_wing_feels_the_drag_of_a_plate_against_its_motion(heave):
    """Closed form: the centre of pressure (span r2 L; x0 = 1/4 puts it on the rotation axis)
    moves at r2 L theta_dot along e_up = (0, -+sin theta, cos theta), normal to the flat wing:
    angle of attack 90 deg, C_N = 3.4, no tangential or rotational force. The force on both
    wings is 2 x 1/2 rho A 3.4 (r2 L theta_dot)^2 against the motion: vertical
    -cos theta sgn(theta_dot) of it, the sideways parts cancelling between the wings."""
    ins, _, tau, res = heave
    w, f = ins.wing, ins.kinematics.frequency
    theta = DEVIATION * np.cos(2 * np.pi * tau)
    theta_dot = -2 * np.pi * f * DEVIATION * np.sin(2 * np.pi * tau)
    plate = 0.5 * ins.environment.air_density * w.area * 3.4 * (w.r2 * w.length * theta_dot) ** 2
    expected_z = -2 * plate * np.cos(theta) * np.sign(theta_dot)
    force = res["wrench"][:3]
    scale = np.max(np.abs(expected_z))
    assert np.max(np.abs(force[2] - expected_z)) < 1e-6 * scale
    assert np.max(np.abs(force[:2])) < 1e-9 * scale
    assert abs(force[2].mean()) < 1e-6 * scale  # up and down strokes cancel
    # 90 deg, but for the smoothing of |u_c| = sqrt(u_c^2 + eps^2) at u_c = 0 (aero.py)
    eps, u = ins.aero.smoothing_speed, w.r2 * w.length * theta_dot
    for aoa in res["aoa"]:
        np.testing.assert_allclose(aoa, np.arctan2(np.sqrt(u**2 + eps**2), eps), atol=1e-9)


def test_the_heaving_wing_spends_the_plate_drag_power_closed_form(heave):
    """Power the wings give the air: 2 x 1/2 rho A 3.4 (r2 L)^3 |theta_dot|^3; its wingbeat
    mean with theta_dot = omega A sin: the mean of |sin|^3 is 4 / (3 pi)."""
    ins, _, _, res = heave
    w, f = ins.wing, ins.kinematics.frequency
    peak = 2 * np.pi * f * DEVIATION * w.r2 * w.length
    mean = 2 * 0.5 * ins.environment.air_density * w.area * 3.4 * peak**3 * 4 / (3 * np.pi)
    assert res["aero_power"].mean() == pytest.approx(mean, rel=1e-4)  # 400-point mean


def test_zero_deviation_is_the_two_angle_wing_frame_exactly():
    """With theta = 0 the frame is the two-angle model's (e_span = (sin phi, +-cos phi, 0),
    chord = cos psi e_z + sin psi e_t), bit for bit: the presets keep every result."""
    for side in (1, -1):
        for phi, psi in [(0.3, -0.7), (-1.2, 0.4), (2.0, 1.1)]:
            e_span, e_t, a, chord, n = (np.array(ca.DM(v)).ravel()
                                        for v in wing_frame(ca.DM([phi, psi, 0.0]), side))
            span2 = np.array([math.sin(phi), side * math.cos(phi), 0.0])
            et2 = np.array([math.cos(phi), -side * math.sin(phi), 0.0])
            chord2 = math.cos(psi) * np.array([0, 0, 1.0]) + math.sin(psi) * et2
            assert np.array_equal(e_span, span2) and np.array_equal(e_t, et2)
            assert np.array_equal(chord, chord2)
            np.testing.assert_array_equal(a, side * span2)


def test_raised_span_frame_is_orthonormal_and_its_axis_is_the_span():
    """a = e_up x e_t is +-e_span for any deviation, and (e_span, e_t, e_up) stay orthonormal;
    e_up is d e_span / d theta (a finite difference)."""
    q = ca.SX.sym("q", 3)
    for side in (1, -1):
        frame = ca.Function("f", [q], list(wing_frame(q, side)))
        rng = np.random.default_rng(side + 2)
        for _ in range(5):
            qv = rng.uniform(-1.2, 1.2, 3)
            e_span, e_t, a, chord, n = (v.full().ravel() for v in frame(qv))
            np.testing.assert_allclose(a, side * e_span, atol=1e-15)
            M = np.array([e_span, e_t, np.cross(a, e_t) * side])
            np.testing.assert_allclose(M @ M.T, np.eye(3), atol=1e-14)
            h = 1e-6
            dq = np.array([0, 0, h])
            up = frame(qv * [1, 0, 1])[3].full().ravel()  # the chord at psi = 0 is e_up
            fd = (frame(qv + dq)[0].full().ravel() - frame(qv - dq)[0].full().ravel()) / (2 * h)
            np.testing.assert_allclose(fd, up, atol=1e-9)
            assert abs(np.dot(n, chord)) < 1e-15


@pytest.mark.parametrize("offset_deg", [-12.0, 15.0])
def test_a_rotation_offset_lowers_the_downstroke_angle_of_attack_and_raises_the_upstrokes(
        offset_deg):
    """In still-air hover at mid-stroke the wing moves along e_t, so the angle of attack is
    90 deg - |rotation|: aoa_mid - offset on the downstroke (rotation = offset + 90 - aoa_mid)
    and aoa_mid + offset on the upstroke."""
    ins = vs.Insect.preset("blowfly_mfi").replace_many([
        ("kinematics.rotation_offset_deg", offset_deg), ("kinematics.rotation_phase_deg", 0.0),
        ("aero.smoothing_speed_m_s", 1e-6)])
    model = vs.FlightModel(ins)
    f, aoa = ins.kinematics.frequency, math.degrees(ins.kinematics.aoa_mid)
    down = model.evaluate(t=0.25 / f)["aoa"]
    up = model.evaluate(t=0.75 / f)["aoa"]
    np.testing.assert_allclose(np.degrees(down), aoa - offset_deg, atol=1e-6)
    np.testing.assert_allclose(np.degrees(up), aoa + offset_deg, atol=1e-6)


def test_family_deviation_paths_are_the_berman_wang_oval_and_figure_eight():
    """deviation = offset + A cos(2 pi N tau + phase): N = 1 one up-down cycle per wingbeat
    (an oval path of the tip), N = 2 two (a figure eight): the tip is highest at both
    reversals."""
    k = km.nominal_parameters(vs.Insect.preset("blowfly_mfi"))[:len(km.WING_PARAMS)]
    k[km.WING_PARAMS.index("deviation_amplitude")] = 0.2
    k[km.WING_PARAMS.index("deviation_offset")] = 0.05
    tau = np.array([0.0, 0.25, 0.5, 0.75])
    for n, expected in [(1, [0.25, 0.05, -0.15, 0.05]), (2, [0.25, -0.15, 0.25, -0.15])]:
        q = np.array(km.WING_MOTIONS[n].map(4)(tau[None, :], np.tile(np.array(k)[:, None],
                                                                     (1, 4)))[0])
        np.testing.assert_allclose(q[2], expected, atol=1e-15)


def test_a_preset_without_the_new_keys_has_no_deviation_and_no_offset():
    ins = vs.Insect.preset("blowfly_mfi")
    k = ins.kinematics
    assert (k.rotation_offset, k.deviation_amplitude, k.deviation_path) == (0.0, 0.0,
                                                                           "figure-eight")


def test_a_rotation_offset_past_the_rotation_limit_is_refused():
    with pytest.raises(vs.ParameterError, match="rotation_offset_deg") as e:
        vs.Insect.preset("blowfly_mfi").replace("kinematics.rotation_offset_deg", 40.0)
    assert e.value.field == "kinematics.rotation_offset_deg"


def test_the_shipped_fry2005_drosophila_kinematics_hover_the_preset_fly():
    """Fry, Sayaman & Dickinson (2005) found quasi-steady mechanisms 'could account for nearly
    all of the mean measured force required to hover' with these kinematics. On the
    drosophila preset (its wing and frequency, the stroke plane horizontal) the quasi-steady
    model carries 1.23 x the weight with them; the conventions are pinned by the sign of the
    lift: with the stroke's or the rotation's sign flipped it points down."""
    from analysis.forces import hover_forces
    from vifs_sym.measured import list_kinematics, load_kinematics

    assert "drosophila_fry2005" in list_kinematics()
    m = load_kinematics("drosophila_fry2005")
    assert m.deviation and m.n_harmonics == 10 and "Fry" in m.source
    ins = vs.Insect.preset("drosophila")
    fk = m.kinematics
    model = vs.FlightModel(ins, kinematics=fk)
    ratio = hover_forces(ins, n_phases=128, model=model, u=m.coefficients).vertical_force_ratio
    assert 0.9 < ratio < 1.4
    for angle in ("stroke", "rotation"):
        c = m.coefficients * [(-1 if n.startswith(angle) else 1) for n in fk.layout().names]
        assert hover_forces(ins, n_phases=128, model=model, u=c).vertical_force_ratio < 0


def test_the_commanded_model_refuses_a_wingbeat_with_deviation():
    """The thorax drives the stroke and the rotation only: a closed loop cannot make a
    deviation, so its base wingbeat may not have one."""
    from vifs_sym.generator import CommandedModel

    ins = vs.Insect.preset("blowfly_mfi")
    u = vs.FlightModel(ins).u0.copy()
    u[km.kinematics_layout().index("deviation_amplitude_right")] = 0.1
    with pytest.raises(ValueError, match="deviation_amplitude"):
        CommandedModel(ins, u)


def test_the_family_fit_recovers_a_family_member_from_its_series():
    """A member of the family with a rotation offset and an oval deviation, written as its
    Fourier series (32 harmonics) and fitted back: the parameters to 1e-6, the path found."""
    from vifs_sym.measured import MeasuredKinematics, fit_family

    k = np.array([math.radians(v) for v in (110, 6, 0, 35, 0, 8, 7, 12, 40, -5)])
    k[km.WING_PARAMS.index("stroke_shape")] = 0.4
    k[km.WING_PARAMS.index("rotation_shape")] = 1.5
    fk = km.FourierKinematics(32, deviation=True)
    c = fk.of_family(k, deviation_harmonic=1)
    m = MeasuredKinematics(name="member", source="made up", path="-", n_harmonics=32,
                           coefficients=np.concatenate([c, c]), fitted=False, deviation=True)
    fit = fit_family(m)
    assert fit.deviation_path == "oval"
    np.testing.assert_allclose(fit.kinematics[:len(k)], k, atol=1e-6)
    assert max(fit.rms_deg.values()) < 1e-5


def test_the_ten_parameter_family_holds_the_fry_kinematics_closer_than_the_six():
    """Fitted to Fry et al.'s measured wingbeat, the family with the deviation (offset,
    amplitude, phase) and the rotation offset leaves 3.6 deg RMS of deviation where the
    six-parameter family of before leaves 11.5, and its lift is within 15 % of the series'
    (13 % short; the six: 25 %). What stays: the stroke's and the rotation's shapes (4.9 and
    9.6 deg RMS), which the family's two shape parameters do not follow."""
    from analysis.forces import hover_forces
    from vifs_sym.measured import fit_family, load_kinematics

    m = load_kinematics("drosophila_fry2005")
    ins = vs.Insect.preset("drosophila")
    series = hover_forces(ins, n_phases=128, model=vs.FlightModel(ins, kinematics=m.kinematics),
                          u=m.coefficients).vertical_force_ratio
    ten = fit_family(m)
    six = fit_family(m, fixed={"rotation_offset": 0.0, "deviation_amplitude": 0.0,
                               "deviation_offset": 0.0})
    assert ten.rms_deg["left.deviation"] < 4.0 < 10.0 < six.rms_deg["left.deviation"]
    assert ten.rms_deg["left.rotation"] < 10.0 and ten.rms_deg["left.stroke"] < 5.0

    def lift(fit):
        wing = ins.replace("kinematics.deviation_path", fit.deviation_path)
        return hover_forces(wing, n_phases=128, u=fit.kinematics).vertical_force_ratio

    assert abs(lift(ten) / series - 1) < 0.15 < abs(lift(six) / series - 1)
    # the fit is a preset's kinematics: it loads as one, and flies as the fit
    lay = km.kinematics_layout()
    keys = {"amplitude": "stroke_amplitude", "offset": "stroke_offset"}
    changes = [(f"kinematics.{keys.get(n, n)}" + ("" if n.endswith("_shape") else "_deg"),
                v if n.endswith("_shape") else math.degrees(v))
               for n, v in zip(km.WING_PARAMS, lay.get(ten.kinematics, "left"), strict=True)]
    preset = ins.replace_many(changes + [("kinematics.deviation_path", ten.deviation_path)])
    assert hover_forces(preset, n_phases=128).vertical_force_ratio == pytest.approx(lift(ten),
                                                                                   rel=1e-9)


def test_fit_kinematics_cli(capsys):
    import json

    from analysis.cli import main

    assert main(["fit-kinematics", "drosophila_fry2005", "--species", "drosophila",
                 "--json", "--phases", "64"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["family_fit"]["deviation_path"] == "figure-eight"
    assert rec["vertical_force_to_weight"]["series"] > 1
    assert main(["fit-kinematics", "no_such_file.toml"]) == 2
    assert "no_such_file.toml" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["fly", "montecarlo", "wingbeat", "terrain"])
def test_commands_that_fly_the_thorax_refuse_a_preset_deviation(command, capsys):
    """The thorax drives the stroke and the rotation: a command that flies the wings through
    it would drop a preset's deviation without a word, so it refuses it, in one line naming the
    key (exit 2), before any work."""
    from analysis.cli import main

    assert main([command, "--set", "kinematics.deviation_offset_deg=4"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "kinematics.deviation_offset_deg = 4" in err[0]


def test_the_actuator_drive_refuses_a_preset_deviation():
    """Its wings are the thorax's two axes: a preset's deviation would be dropped, so the
    model is not built (and a sweep row that asks for it fails with this reason)."""
    ins = vs.Insect.preset("blowfly_mfi").replace("kinematics.deviation_amplitude_deg", 5.0)
    with pytest.raises(ValueError, match="deviation_amplitude_deg = 5"):
        vs.FlightModel(ins, drive="actuator")
    vs.FlightModel(ins)  # the prescribed drive flies it
