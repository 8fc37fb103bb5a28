"""The scripts in examples/ and the snippets of docs/api.md run, with small sizes, and say
what they promise; the progress callbacks, display units and plot helpers they rely on."""

from __future__ import annotations

import importlib.util
import math
import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


def example(name: str):
    """examples/NAME.py as a module (the scripts are not a package)."""
    spec = importlib.util.spec_from_file_location(f"example_{name}",
                                                  ROOT / "examples" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_lqr_hover_example_stabilises_the_exact_map(capsys):
    out = example("lqr_hover").main([])
    assert out["wingbeat-map design"] < 1.0
    text = capsys.readouterr().out
    assert "roll" in text and "amplitude_left" in text  # the named StateSpace


def test_optimal_wingbeat_example_hovers_inside_the_limit(capsys):
    out = example("optimal_wingbeat").main(["--intervals", "12"])
    assert abs(out["lift_error"]) < 1e-2
    assert out["peak_torque_ratio"] <= 1.0 + 1e-6
    assert "uW" in capsys.readouterr().out or out["positive_power_W"] >= 1e-3


def test_sensor_study_example_matches_the_truth(tmp_path, capsys):
    out = example("sensor_study").main(["--beats", "4", "--out", str(tmp_path)])
    assert out["ocelli_pitch_error_deg"] < 1.0
    assert -12 < out["haltere_bias_rad_s"] < -7  # the beat-frequency bias (design notes)
    assert out["haltere_rate_error_rad_s"] < 1.0  # after calibration, against the beat mean
    assert (tmp_path / "sensors.png").stat().st_size > 0


def test_closed_loop_example_flies(capsys):
    s = example("closed_loop").main(["--duration", "0.05"])
    assert s["peak_torque_commanded_Nm"] > 0
    assert "LQR" in capsys.readouterr().out


def test_own_vehicle_example_trims_each_change_with_its_companions(capsys):
    """docs/your-own-work.md: each changed preset hovers, and the trimmed wingbeat (averaged
    model) carries the weight on the full flapping model too; the amplitude moves the way the
    quasi-steady lift (~ amplitude^2 f^2 L^4) says: up for a heavier body, down for longer
    wings or a faster wingbeat."""
    out = example("own_vehicle").main([])
    for name, row in out.items():
        assert row["lift_to_weight"] == pytest.approx(1.0, abs=2e-3), name
        assert row["peak_torque_to_limit"] <= 1.0 + 1e-6, name
    base = out["preset"]["amplitude_deg"]
    assert out["20 % heavier"]["amplitude_deg"] > base
    assert out["10 % longer wings"]["amplitude_deg"] < base
    assert out["160 Hz thorax"]["amplitude_deg"] < base
    assert "lift/weight" in capsys.readouterr().out


def test_own_controller_example_flies_a_controller_of_ones_own(capsys):
    s = example("own_controller").main(["--duration", "0.2"])
    assert s["spectral_radius"] < 1.0  # stable on the design model
    assert s["attitude_recovery_time_s"] is not None  # and on the flapping plant
    assert s["peak_torque_commanded_Nm"] <= s["torque_limit_Nm"]
    assert "attitude-lqr" in capsys.readouterr().out


def test_own_maneuver_example_plans_a_move_no_preset_has(capsys, tmp_path):
    from ocp.tracking import load_plan

    out = example("own_maneuver").main(["--plan-out", str(tmp_path / "own.json")])
    assert out["n_beats"] == 25 and out["end_error_m"] < 1e-6
    plan = load_plan(tmp_path / "own.json")  # what vifs fly --plan reads
    assert plan["kind"] == "own" and plan["x"].shape == (26, 12) and plan["z"].shape == (25, 8)
    assert out["max_peak_torque_ratio"] <= 1.0 + 1e-6
    # the plan re-simulated on the 512-phase averaged model ends near where it was planned
    assert out["resim_final_position_error_m"] < 5e-4
    assert "own (x +3 mm, z +2 mm)" in capsys.readouterr().out


def test_a_changed_mass_without_its_inertia_gets_a_note(capsys):
    from analysis.cli import main

    assert main(["species", "--set", "body.mass_mg=120"]) == 0
    err = capsys.readouterr().err
    assert err.count("note: --set body.mass_mg leaves the inertia at the preset's") == 1
    assert main(["species", "--set", "body.mass_mg=120",
                 "--set", "body.inertia_mg_mm2=[147, 673.56, 673.56]"]) == 0
    assert "note" not in capsys.readouterr().err


def api_blocks() -> list[str]:
    text = (ROOT / "docs" / "api.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    return [b for b in blocks if "not run by the tests" not in b.splitlines()[0]]


def test_the_api_snippets_run_in_order(capsys):
    blocks = api_blocks()
    assert len(blocks) >= 6
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, "docs/api.md", "exec"), namespace)


# --- the helpers behind the progress bars, units and plots -----------------------------------


def test_collocation_reports_iterations_and_reraises_what_the_hook_raises():
    import vifs_sym as vs
    from ocp.wingbeat import WingbeatProblem

    prob = WingbeatProblem(vs.Insect.preset("blowfly_mfi"), n_intervals=8)
    calls = []
    res = prob.col.solve(prob.guess_from_kinematics(), on_iteration=lambda: calls.append(1))
    assert len(calls) >= res.stats["iterations"] > 0

    def stop():
        if len(calls) > 2:
            raise KeyboardInterrupt
        calls.append(1)

    calls.clear()
    with pytest.raises(KeyboardInterrupt):  # not swallowed by IPOPT as a user stop
        prob.col.solve(prob.guess_from_kinematics(), on_iteration=stop)
    # the solver without the callback is unchanged: no report, same answer
    again = prob.col.solve(prob.guess_from_kinematics())
    assert again.cost == pytest.approx(res.cost, rel=1e-9)


def test_stability_reports_each_step(blowfly):
    from analysis.stability import hover_stability

    seen = []
    hover_stability(blowfly, progress=lambda done, total, note: seen.append((done, total)))
    assert seen[0] == (0, 4) and seen[-1] == (4, 4)


def test_progress_bar_only_where_asked(monkeypatch):
    import argparse
    import io

    from analysis.cli import _progress

    monkeypatch.setattr("sys.stderr", io.StringIO())  # not a terminal
    assert _progress(argparse.Namespace(json=False, progress=False), "x") is None
    bar = _progress(argparse.Namespace(json=True, progress=True), "x")
    bar(3, None, "stage")  # unknown total
    bar(5, 5)  # closes itself at the end
    assert bar.bar is None


def test_units_choose_a_prefix_that_keeps_the_digits():
    from analysis.units import prefixed, quantity

    assert quantity(1.435e-5, "W") == "14.35 uW"
    assert quantity(9.929e-3, "W") == "9.929 mW"
    assert quantity(1.1e-8, "N m") == "11 nN m"
    assert prefixed([2.8e-5, 1.4e-5], "W") == ("uW", 1e6)
    assert prefixed([0.0], "W") == ("W", 1.0)


def test_inertial_velocity_uses_the_body_rotation():
    from types import SimpleNamespace

    from analysis.plots import inertial_velocity
    from vifs_sym.frames import euler_to_rotation

    rng = np.random.default_rng(0)
    states = {n: rng.normal(size=5) for n in ("roll", "pitch", "yaw", "vx", "vy", "vz")}
    run = SimpleNamespace(s=lambda n: states[n])
    v = inertial_velocity(run)
    for k in range(5):
        R = np.array(euler_to_rotation(states["roll"][k], states["pitch"][k],
                                       states["yaw"][k]).full())
        vb = [states[n][k] for n in ("vx", "vy", "vz")]
        np.testing.assert_allclose(v[k], R @ vb, atol=1e-12)


def test_beat_mean_is_the_mean_over_the_wingbeat_before():
    from analysis.plots import beat_mean

    f = 150.0
    t = np.linspace(0, 4 / f, 4 * 64 + 1)
    x = 2.0 + np.sin(2 * math.pi * f * t) + 30 * t
    m = beat_mean(t, x, 1 / f)
    assert np.isnan(m[:64]).all()
    expected = 2.0 + 30 * (t[64:] - 0.5 / f)  # the ripple averages out; the ramp lags T/2
    np.testing.assert_allclose(m[64:], expected, atol=1e-3)
