"""What the reports and figures show a reader: units with sensible digits, quantities that
compare, no placeholder values drawn, scales and references stated, legends off the data."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.cli import main


@pytest.fixture(scope="module")
def drosophila_study():
    import vifs_sym as vs
    from analysis.wingbeat_report import run_wingbeat_study

    return run_wingbeat_study(vs.Insect.preset("drosophila"), n_intervals=12, refine=False,
                              measure_warm=False)


def test_a_fruit_fly_s_powers_read_in_microwatts(capsys):
    assert main(["trim", "--species", "drosophila"]) == 0
    text = capsys.readouterr().out
    line = next(ln for ln in text.splitlines() if ln.startswith("power"))
    assert "uW" in line and "0.0" not in line  # 14.46 uW, not 0.014 mW
    assert "nN m" in next(ln for ln in text.splitlines() if ln.startswith("peak actuator"))


def test_wingbeat_text_compares_like_with_like(drosophila_study):
    from analysis.wingbeat_report import format_wingbeat

    text = format_wingbeat(drosophila_study)
    assert "mean positive actuator power (uW)" in text
    row = next(ln for ln in text.splitlines() if "rms |u| / limit" in ln)
    peak = next(ln for ln in text.splitlines() if "peak |u| / limit" in ln)
    rms, top = (np.array(r.split()[-3:], float) for r in (row, peak))
    assert np.all(rms <= top + 1e-12)  # per input: comparable with the peak


def test_wingbeat_figure_draws_no_placeholder_angle_of_attack(drosophila_study):
    from analysis.wingbeat_report import AOA_MIN_SPEED, wingbeat_figure

    fig = wingbeat_figure(drosophila_study)
    ax_a = fig.axes[2]
    tr = drosophila_study.free.verification.traces
    rate = np.abs(tr["stroke_rate_l"])
    aoa = ax_a.get_lines()[0].get_ydata()
    slow = rate < AOA_MIN_SPEED * rate.max()
    assert slow.any() and np.isnan(aoa[slow]).all() and np.isfinite(aoa[~slow]).all()


def test_bode_and_mode_figures_state_their_units(blowfly, trim):
    from analysis import plots
    from analysis.frequency import ACTUATOR_DB, ACTUATOR_NOTE, actuator_bode
    from analysis.stability import modes, state_scales
    from ocp.linearize import LATERAL, linearize

    fig = plots.bode_figure("thorax", actuator_bode(blowfly), unit=ACTUATOR_DB,
                            inputs_note=ACTUATOR_NOTE)
    ax_m, ax_p = fig.axes
    assert "deg of wing angle per uN m" in ax_m.get_title(loc="left")
    assert "coincide" in ax_p.get_title(loc="left")  # the four phases are one curve
    lin = linearize(blowfly, trim)
    idx = [lin.states.index(n) for n in LATERAL]
    A = lin.A[np.ix_(idx, idx)]
    ms = {"lateral": modes(A, LATERAL, blowfly)}
    fig = plots.mode_shapes_figure("blowfly", ms, {"lateral": LATERAL},
                                   {"lateral": state_scales(blowfly, LATERAL)}, {"lateral": A})
    ticks = [t.get_text() for t in fig.axes[0].get_xticklabels()]
    assert any("m/s" in t for t in ticks) and any("1/s" in t for t in ticks)


def test_simulation_figures_give_height_and_velocity_their_own_panels(tmp_path, capsys):
    assert main(["simulate", "--beats", "4", "--sensors", "ocelli,compass,halteres",
                 "--out", str(tmp_path)]) == 0
    for name in ("trajectory.png", "sensors.png"):
        assert (tmp_path / name).stat().st_size > 0
    from analysis import plots
    from vifs_sym import FlightModel, Insect
    from vifs_sym.integrators import Simulator

    model = FlightModel(Insect.preset("blowfly_mfi"))
    run = Simulator(model, steps_per_beat=20).run(3)
    fig = plots.trajectory_figure(run, "blowfly")
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert len(fig.axes) == 4 and any("height" in lb for lb in labels)
    assert any("velocity" in lb for lb in labels)


def test_stability_says_where_the_two_models_disagree(capsys):
    """The bumblebee at 1 m/s: a lateral mode the averaged model calls stable (lambda -2.3)
    has a Floquet multiplier over 1; the text and the JSON say so for that mode, and only
    there (each verdict as its own numbers read: Re lambda < 0, |mu| < 1)."""
    import json

    argv = ["stability", "--species", "bumblebee", "--speed", "1"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert main([*argv, "--json"]) == 0
    comp = json.loads(capsys.readouterr().out)["floquet"]["comparison"]
    for c in comp:
        averaged_stable = c["averaged_lambda_1_s"][0] < 0
        full_stable = np.hypot(*c["floquet_multiplier"]) < 1
        assert c["stability_agrees"] == (averaged_stable == full_stable)
    odd = [c for c in comp if not c["stability_agrees"]]
    assert len(odd) == 1 and odd[0]["subsystem"] == "lateral"
    assert odd[0]["averaged_lambda_1_s"][0] == pytest.approx(-2.32, abs=0.01)
    lines = [ln for ln in text.splitlines() if ln.lstrip().startswith(("lon ", "lat "))]
    assert len(lines) == len(comp)
    assert [("DISAGREE: averaged stable, full unstable" in ln) for ln in lines] == [
        not c["stability_agrees"] for c in comp]
    assert "disagree on the stability of 1 mode (lateral lambda -2.32" in " ".join(
        text.split())


def test_flight_text_says_what_recovered_means_and_never_says_never():
    """The report's wording (analysis.flight_report): a recovery with the position far off says
    on the same line that the position is not part of it, and why; times that never came or
    held from the start read as such; no "-0"; a mismatch reads as named percentages."""
    from types import SimpleNamespace

    from analysis.flight_report import _mismatch_text, _recovered_line, _signed, _when

    onboard = SimpleNamespace(feedback="onboard")
    s = {"recovery_time_s": 0.4533, "final_position_error_m": 0.0439}
    line = _recovered_line(s, onboard, 1 / 150)
    assert line.startswith("recovered: yes, after 453 ms (68 wingbeats): attitude < 2 deg and "
                           "velocity < 2 cm/s")
    assert line.endswith("the position is not part of it (43.9 mm off at the end: nothing "
                         "onboard measures it)")
    assert "position" not in _recovered_line({**s, "final_position_error_m": 1e-3}, onboard,
                                             1 / 150)
    assert _recovered_line({**s, "recovery_time_s": None}, onboard, 1 / 150).startswith(
        "recovered: no")
    tracked = _recovered_line({"recovery_time_s": 0.0, "final_position_error_m": 0.0,
                               "plan": {}}, onboard, 1 / 150)
    assert tracked.startswith("on the plan: yes, throughout: attitude < 2 deg and velocity "
                              "< 2 cm/s of the plan")
    assert _when(None, False) == "not by the end" and _when(0.0, False) == "from the start"
    assert _signed(-1e-4, "+.1f") == "+0.0" and _signed(-0.26, "+.1f") == "-0.3"
    assert _mismatch_text({"mass": 0.1, "quality_factor": -0.1}) == (
        "mass +10 %, thorax quality factor -10 %")


def test_simulate_with_sensors_summarises_every_sensor_s_outputs(capsys):
    assert main(["simulate", "--beats", "2", "--sensors", "all"]) == 0
    text = capsys.readouterr().out
    block = text[text.index("sensor outputs over the run"):].splitlines()
    for head in ("ocelli, in sky luminance", "compass, in V", "halteres, in rad/s",
                 "optic_flow, in luminance^2"):
        assert any(ln.strip().startswith(head) for ln in block), head
    rows = {ln.split()[0]: [float(v) for v in ln.split()[1:]] for ln in block[1:]
            if ln.startswith("    ")}
    assert {"ocelli_y1", "ocelli_y2", "compass", "haltere_wx", "haltere_wy", "haltere_wz",
            "optic_flow"} <= set(rows)
    for name, (first, last, lo, mean, hi) in rows.items():
        assert lo <= min(first, last, mean) and max(first, last, mean) <= hi, name


def test_study_figures_read_as_quantities_and_count_whole_runs():
    from matplotlib.ticker import MaxNLocator

    from analysis.study_plots import montecarlo_figure, readable, sweep_figure

    assert readable("wing.length_mm") == "wing length (mm)"
    assert readable("kinematics.frequency_hz") == "kinematics frequency (Hz)"
    assert readable("actuator_power_per_mass_W_kg") == "actuator power per mass (W/kg)"
    rows = [{"status": "ok" if (a, b) != (10.0, 150.0) else "failed", "wing.length_mm": a,
             "kinematics.frequency_hz": b, "actuator_power_per_mass_W_kg": a * b}
            for a in (9.0, 10.0) for b in (140.0, 150.0)]
    fig = sweep_figure(rows, ["wing.length_mm", "kinematics.frequency_hz"],
                       "actuator_power_per_mass_W_kg", grid=True)
    ax = fig.axes[0]
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("wing length (mm)",
                                                  "kinematics frequency (Hz)")
    assert "1 of 4 points failed" in ax.get_title()
    runs = [{"controller": c, "status": "ok", "success": k != 1, "recovery_time_s": 0.3 + k / 10,
             "peak_torque_to_limit": 0.9, "position_rms_m": 0.01} for c in ("lqr", "mpc")
            for k in range(3)]
    fig = montecarlo_figure(runs, {"species": "bumblebee", "sets": [], "feedback": "mocap"})
    assert "bumblebee, feedback mocap, 3 runs per controller" in fig._suptitle.get_text()
    for ax in fig.axes:
        loc = ax.yaxis.get_major_locator()
        assert isinstance(loc, MaxNLocator) and loc._integer  # counts of runs: whole ticks
        assert all(float(t).is_integer() for t in ax.get_yticks())


def test_power_curve_figure_draws_pitch_with_the_table_s_sign():
    from types import SimpleNamespace

    from analysis.plots import power_curve_figure
    from vifs_sym.body import BODY

    def point(speed, pitch_deg):
        x = np.zeros(BODY.size)
        BODY.set(x, "pitch", np.radians(pitch_deg))
        return SimpleNamespace(speed=speed, trim=SimpleNamespace(
            x=x, aero_power=1e-3, actuator_power=2e-3, mass=1e-4))

    fig = power_curve_figure("test", [point(0.0, -50.0), point(2.0, -12.0)], True)
    pitch = fig.axes[1].get_lines()[0].get_ydata()
    np.testing.assert_allclose(pitch, [-50.0, -12.0])  # as printed: + is nose down
    assert "nose down" in fig.axes[1].get_ylabel()


def test_terrain_figure_names_the_species_and_keeps_the_flow_s_transient():
    from analysis.terrain import TerrainResult, terrain_figure

    t = np.linspace(0.0, 1.0, 11)
    fine = np.linspace(0.0, 1.0, 101)
    flow = 0.01 + 0.002 * np.sin(20 * fine)
    flow[:5] = -0.05  # the filters' start-up transient, far below the band
    r = TerrainResult(t=t, x=0.5 * t, height=0.1 + 0 * t, ground=0 * t, clearance=0.1 + 0 * t,
                      flow=flow[::10], command=0 * t, t_fine=fine, flow_fine=flow,
                      flow_raw_fine=flow, upper=0.014, lower=0.008, speed=0.5, crashed=False,
                      meta={"species": "bumblebee"})
    fig = terrain_figure(r)
    assert fig.axes[0].get_title().startswith("bumblebee: ")
    lo, hi = fig.axes[1].get_ylim()
    assert lo < flow.min() and hi > flow.max()


def test_fly_figures_show_envelopes_legend_the_bands_and_keep_scales(blowfly):
    from analysis.closed_loop import ClosedLoop, Scenario
    from analysis.flight_report import commands_figure, flight_figure, path_figure

    r = ClosedLoop(blowfly, Scenario(controller="lqr", feedback="truth", duration=0.1,
                                     start={"roll": np.radians(5)})).fly()
    beats = len(r.log.v)
    ax_t = commands_figure(r).axes[1]
    lines = [ln for ln in ax_t.get_lines() if len(ln.get_xdata()) > 2]  # not the limit lines
    assert len(lines) == 4 * 4  # 4 channels: applied and commanded, largest and smallest
    assert all(len(ln.get_xdata()) == beats for ln in lines)  # one point a wingbeat
    labels = [t.get_text() for ax in flight_figure(r).axes if ax.get_legend()
              for t in ax.get_legend().get_texts()]
    assert any(lb.startswith("roll, pitch within 2 deg") for lb in labels)
    assert "within 2 mm" in labels
    ax = path_figure(r).axes[0]
    assert ax.get_aspect() == "equal" and "LQR, feedback truth" in ax.get_title()
