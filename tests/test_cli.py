"""The `vifs` command: output formats, the hover budget, exit codes, files on disk.

Most tests call analysis.cli.main(argv) in-process (fast); one runs the installed console script.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

import vifs_sym as vs
from analysis import io as vio
from analysis.cli import main

BLOWFLY = "blowfly_mfi"


def run(capsys, *argv):
    """(exit code, stdout, stderr) of `vifs argv`."""
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def run_json(capsys, *argv) -> dict:
    code, out, err = run(capsys, *argv, "--json")
    assert code == 0, err
    return json.loads(out)  # the whole of stdout must be one JSON document


# ----------------------------------------------------------------------------------------------
# species


def test_species_list_names_every_preset_with_its_description(capsys):
    """The list shows each preset of vifs_sym.list_presets() with the description in its file."""
    code, out, err = run(capsys, "species")
    assert code == 0 and err == ""
    for name in vs.list_presets():
        assert name in out
        assert vs.Insect.preset(name).description in out
    assert run_json(capsys, "species") == {
        "presets": {n: vs.Insect.preset(n).description for n in vs.list_presets()}}


def test_species_show_is_a_toml_file_that_loads_back_to_the_same_vehicle(capsys, tmp_path):
    """`vifs species NAME` prints every parameter in preset units as TOML: reading that text
    back gives the same vehicle as the preset file, and every schema key is there."""
    code, out, _ = run(capsys, "species", BLOWFLY)
    assert code == 0
    data = tomllib.loads(out)
    ins = vs.Insect.preset(BLOWFLY)
    assert vs.Insect.from_dict(data, source=ins.source) == ins
    for f in vs.params.schema():
        assert f.key in data[f.section]
    # and --species accepts it back as a file
    path = tmp_path / "copy.toml"
    path.write_text(out)
    assert run_json(capsys, "species", str(path))["wing"] == ins.to_dict()["wing"]


def test_species_json_is_to_dict_and_shows_set(capsys):
    """--json gives Insect.to_dict() in preset units; --set shows up in it."""
    assert run_json(capsys, "species", BLOWFLY) == vs.Insect.preset(BLOWFLY).to_dict()
    d = run_json(capsys, "species", "--set", "wing.length_mm=11.5")
    assert d["wing"]["length_mm"] == pytest.approx(11.5)


# ----------------------------------------------------------------------------------------------
# forces


def test_forces_json_keys_and_blowfly_hover_budget(capsys):
    """The blowfly preset's nominal wingbeat carries its weight (Fig. 1: 100 mg) within the
    10 uN m torque limit of Sec. VI, and the JSON has every documented key, in SI."""
    d = run_json(capsys, "forces")
    for name in ("force", "torque"):
        for axis in "xyz":
            unit = "N" if name == "force" else "N_m"
            assert f"{name}_{axis}_mean_{unit}" in d and f"{name}_{axis}_peak_{unit}" in d
    for key in ("lift_l_mean_N", "lift_r_peak_N", "drag_l_peak_N", "drag_r_mean_N",
                "aero_power_mean_W", "actuator_power_peak_W", "aero_stroke_torque_l_peak_N_m",
                "aero_rotation_torque_r_mean_N_m", "u_stroke_l_peak_N_m", "u_rotation_r_peak_N_m",
                "weight_N", "vertical_force_to_weight", "torque_limit_N_m",
                "peak_actuator_input_N_m", "peak_aero_stroke_torque_N_m",
                "actuator_input_within_limit", "aero_stroke_torque_within_limit"):
        assert key in d, key
    numbers = [v for v in d.values() if not isinstance(v, bool | str | dict)]
    assert all(isinstance(v, float | int) and math.isfinite(v) for v in numbers)
    # weight from the reference's 100 mg and g
    assert d["weight_N"] == pytest.approx(100e-6 * 9.81, rel=1e-12)
    assert d["vertical_force_mean_N"] >= d["weight_N"]
    assert d["vertical_force_to_weight"] == pytest.approx(d["vertical_force_mean_N"]
                                                          / d["weight_N"])
    assert d["torque_limit_N_m"] == pytest.approx(10e-6)
    assert d["peak_actuator_input_N_m"] <= 10e-6
    assert d["actuator_input_within_limit"] is True
    # the two wings mirror each other: equal lift, and no mean side force, roll or yaw
    assert d["lift_l_mean_N"] == pytest.approx(d["lift_r_mean_N"], rel=1e-12)
    assert d["lift_l_mean_N"] + d["lift_r_mean_N"] == pytest.approx(d["force_z_mean_N"],
                                                                    rel=1e-12)
    for key in ("force_y_mean_N", "torque_x_mean_N_m", "torque_z_mean_N_m"):
        assert abs(d[key]) < 1e-15


def test_forces_set_amplitude_scales_lift_as_amplitude_squared(capsys):
    """A larger stroke amplitude gives more lift, by exactly (110/98)^2: with a sinusoidal stroke
    the wing speed scales with the amplitude, the angle of attack does not (the rotation axis is
    at the quarter chord, so rotation adds no speed at the centre of pressure), translational
    forces go as speed^2, and the rotational force's mean lift vanishes for a rotation symmetric
    about stroke reversal (its lift is odd in time about tau = 0). The smoothing speed eps
    (1 cm/s) perturbs this by ~eps^2/U^2 ~ 1e-8."""
    base = run_json(capsys, "forces", "--phases", "128")
    big = run_json(capsys, "forces", "--phases", "128",
                   "--set", "kinematics.stroke_amplitude_deg=110")
    assert big["set"] == {"kinematics.stroke_amplitude_deg": 110.0}
    assert big["kinematics"]["stroke_amplitude_deg"] == pytest.approx(110.0)
    assert big["lift_l_mean_N"] > base["lift_l_mean_N"]
    assert big["lift_l_mean_N"] / base["lift_l_mean_N"] == pytest.approx((110 / 98) ** 2,
                                                                         rel=1e-6)


def test_forces_human_table_units(capsys):
    """The table is in mN, uN m and mW and ends with the weight ratio and the limit check."""
    code, out, err = run(capsys, "forces", "--phases", "64")
    assert code == 0 and err == ""
    for unit in ("mN", "uN m", "mW"):
        assert f"  {unit}" in out
    assert "mean vertical force / weight" in out
    assert "peak actuator input" in out and "inside" in out


def test_several_set_options_apply_together(capsys):
    """--set values are validated together: an amplitude beyond the old stroke limit is
    accepted when the same command raises the limit, in either order."""
    for argv in (("--set", "kinematics.stroke_amplitude_deg=190", "--set",
                  "limits.stroke_max_deg=100"),
                 ("--set", "limits.stroke_max_deg=100", "--set",
                  "kinematics.stroke_amplitude_deg=190")):
        d = run_json(capsys, "species", *argv)
        assert d["kinematics"]["stroke_amplitude_deg"] == pytest.approx(190.0)
    d = run_json(capsys, "species", "--set", "aero.coefficients=dickinson1999",
                 "--set", "body.hinge_offset_mm=[0, 0, 2]", "--set", "aero.body_rotation=false")
    assert d["aero"]["coefficients"] == "dickinson1999"
    assert d["body"]["hinge_offset_mm"] == pytest.approx([0.0, 0.0, 2.0])
    assert d["aero"]["body_rotation"] is False


# ----------------------------------------------------------------------------------------------
# simulate


def test_simulate_json_few_beats(capsys):
    """simulate --json: the run lasts beats/f (closed form: 3/150 s), the first and last beat
    means are there, the body starts level and the note says what the attitude did."""
    d = run_json(capsys, "simulate", "--beats", "3", "--steps-per-beat", "20", "--no-compile")
    assert d["beats"] == 3 and d["steps_per_beat"] == 20 and d["compiled"] is False
    assert d["duration_s"] == pytest.approx(3 / 150.0, rel=1e-12)
    for beat in ("first_beat", "last_beat"):
        assert {"force_z_mean_N", "torque_y_mean_N_m", "aero_power_mean_W",
                "actuator_power_mean_W"} <= set(d[beat])
        # in 20 ms from rest the body is still near hover: lift close to the hover value
        assert 0.9 < d[beat]["force_z_mean_to_weight"] < 1.2
    assert {"x_m", "z_m", "pitch_deg", "vx_m_s", "vz_body_m_s"} <= set(d["final"])
    assert d["attitude_drifted"] == (max(d["max_attitude_change_deg"].values()) > 1.0)
    assert isinstance(d["note"], str) and d["note"]


def test_simulate_out_writes_four_files_atomically(capsys, tmp_path):
    """--out DIR (created if missing) gets the two PNGs, the NPZ and summary.json, which is what
    --json printed; no temporary files are left behind."""
    out = tmp_path / "new" / "run"
    code, stdout, err = run(capsys, "simulate", "--beats", "3", "--out", str(out), "--json")
    assert code == 0, err
    printed = json.loads(stdout)
    names = sorted(p.name for p in out.iterdir())
    assert names == ["simulation.npz", "summary.json", "trajectory.png", "wingbeat.png"]
    assert json.loads((out / "summary.json").read_text()) == printed
    for png in ("wingbeat.png", "trajectory.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with np.load(out / "simulation.npz") as z:  # plain arrays: no pickle needed
        assert {"t", "x", "y", "state_names", "output_names"} <= set(z.files)
        assert z["x"].shape == (3 * 40 + 1, len(z["state_names"]))
        assert z["y"].shape == (3 * 40, len(z["output_names"]))
        assert z["t"][-1] == pytest.approx(printed["duration_s"])
        # the NPZ's final state is the one the summary reports
        i = list(z["state_names"]).index("pitch")
        assert math.degrees(z["x"][-1, i]) == pytest.approx(printed["final"]["pitch_deg"])


def test_simulate_human_output(capsys):
    """Without --json: first/last beat table, final state and the sentence on the attitude."""
    code, out, err = run(capsys, "simulate", "--beats", "4", "--no-compile")
    assert code == 0, err
    assert "first beat" in out and "last beat" in out and "final state" in out
    assert "open-loop hover is unstable" in out.lower()  # the blowfly pitches over from rest


def test_diverged_simulation_exits_3_with_one_line(capsys):
    """Open loop, the blowfly reaches pitch 90 deg within 60 wingbeats (0.4 s; the body
    pitches over in ~0.2-0.3 s): SimulationError -> exit 3, one stderr line, empty stdout."""
    code, out, err = run(capsys, "simulate", "--beats", "60", "--no-compile", "--json")
    assert code == 3
    assert out == ""
    assert len(err.splitlines()) == 1 and err.startswith("vifs: error: simulation diverged")


# ----------------------------------------------------------------------------------------------
# bad input, help


@pytest.mark.parametrize("argv", [
    ("forces", "--species", "no_such_insect"),
    ("species", "no_such_insect"),
    ("forces", "--species", "/nonexistent/insect.toml"),
    ("forces", "--set", "wing.no_such_key=3"),
    ("forces", "--set", "nosection.length_mm=3"),
    ("forces", "--set", "wing.length_mm=abc"),
    ("forces", "--set", "aero.coefficients=nonsense"),
    ("forces", "--set", "aero.body_velocity=3"),
    ("forces", "--set", "wing.length_mm=1000"),
    ("forces", "--set", "kinematics.stroke_amplitude_deg=200"),
    ("forces", "--set", "wing.length_mm"),
    ("simulate", "--set", "=3"),
    ("forces", "--phases", "1"),
    ("forces", "--phases", "many"),
    ("simulate", "--beats", "0"),
    ("forces", "--no-such-option"),
    ("no-such-command",),
    ("forces", "--species", ""),
    ("species", ""),  # an empty name is no default
    ("forces", "--species", "."),  # a directory
    ("forces", "--set", "environment.gravity_m_s2=0"),  # nothing weighs anything
    ("simulate", "--height", "nan"),
    ("simulate", "--height", "-0.1"),
    ("simulate", "--sensors", ""),
    ("simulate", "--noise-seed", "3"),  # no sensor to add noise to
    ("simulate", "--noise-seed", "-1", "--sensors", "ocelli"),
    ("terrain", "--speed", "0"),
    ("terrain", "--speed", "fast"),
    ("terrain", "--height", "inf"),
    ("maneuver", "--kind", "hop", "--size", "0"),
    ("maneuver", "--kind", "roll"),
    ("wingbeat", "--objective", "speed"),
    ("wingbeat", "--intervals", "2"),
    # numbers no float holds, lists nested past what the TOML parser recurses into
    ("forces", "--set", "wing.length_mm=" + "1" * 400),
    ("forces", "--set", "body.inertia_mg_mm2=[1, " + "9" * 400 + ", 1]"),
    ("forces", "--set", "wing.length_mm=" + "[" * 3000 + "]" * 3000),
    ("forces", "--phases", "1" * 400),
    ("forces", "--phases", "1" * 5000),  # past Python's 4300-digit int() limit
    # upper bounds: each refused with the reason, before any work
    ("forces", "--phases", "100000000"),
    ("simulate", "--steps-per-beat", "100000000"),
    ("simulate", "--beats", "1000000000"),  # 1.4 PB of states and outputs
    ("trim", "--phases", "1000000"),
    ("stability", "--steps-per-beat", "100000"),
    ("wingbeat", "--intervals", "100000"),
    ("maneuver", "--kind", "climb", "--beats", "1000000000"),
    ("fly", "--duration", "1e9"),
    ("terrain", "--speed", "0.001"),
    ("terrain", "--speed", "1e300"),
    ("simulate", "--out", ""),
    ("forces", "--species", "/dev/zero"),
    ("maneuver", "--kind", "climb", "--size", "1e300"),
    ("fly", "--start", "roll=1e300"),
    ("fly", "--start", "pitch=90"),
    ("fly", "--gust", "1e300"),
    ("fly", "--gust", "speed=51,direction=x"),
    ("fly", "--noise", "1e300"),
])
def test_bad_input_exit_2_one_line_nothing_on_stdout(capsys, argv):
    """Every bad input: exit 2, exactly one 'vifs: error:' line on stderr, nothing on stdout
    (also with --json)."""
    for extra in ((), ("--json",)) if argv[0] in ("forces", "species") else ((),):
        code, out, err = run(capsys, *argv, *extra)
        assert code == 2, (argv, err)
        assert out == ""
        lines = err.splitlines()
        assert len(lines) == 1 and lines[0].startswith("vifs: error: "), err


def test_bad_input_with_debug_is_still_bad_input(capsys):
    """--debug adds the traceback above the line, and the exit code stays 2."""
    code, out, err = run(capsys, "forces", "--set", "wing.length_mm=1000", "--debug")
    assert code == 2 and out == ""
    assert "Traceback (most recent call last)" in err and "ParameterError" in err
    assert err.splitlines()[-1].startswith("vifs: error: ") and "wing.length_mm" in err


# A bug (an exception that no input explains) is not bad input: exit 70 with one line that
# names the exception and points to --debug. Each case makes a command's worker fail the way a
# bug would: a ValueError (which used to be reported as bad input), a ZeroDivisionError, a
# KeyError, inside a worker imported at start-up and inside one the command imports lazily, and
# a CasADi-like RuntimeError whose message runs over many lines (cut to one short line).
BUGS = [
    ("analysis.cli.fz.hover_forces", ValueError("shapes (3,) and (4,) not aligned"),
     ("forces", "--phases", "16")),
    ("ocp.trim.hover_trim", ZeroDivisionError("float division by zero"), ("trim",)),
    ("analysis.cli.Simulator", KeyError("x0"), ("simulate", "--beats", "1")),
    ("analysis.cli.fz.hover_forces",
     RuntimeError("Error in Function::call for 'F' [SXFunction] at casadi/core/function.cpp:1432:"
                  + "\n  .../casadi/core/x_function.hpp:521: dimension mismatch" * 40),
     ("forces",)),
]
BUG_IDS = [type(e).__name__ for _, e, _ in BUGS]


def _inject(monkeypatch, target: str, error: Exception) -> None:
    def broken(*args, **kwargs):
        raise error

    monkeypatch.setattr(target, broken)


@pytest.mark.parametrize(("target", "error", "argv"), BUGS, ids=BUG_IDS)
def test_a_bug_exits_70_with_one_line_naming_it(capsys, monkeypatch, target, error, argv):
    _inject(monkeypatch, target, error)
    for extra in ((), ("--json",)):
        code, out, err = run(capsys, *argv, *extra)
        assert code == 70, err
        assert out == ""
        lines = err.splitlines()
        assert len(lines) == 1, err
        assert lines[0].startswith("vifs: internal error: ")
        assert type(error).__name__ in lines[0] and "--debug" in lines[0]
        assert "bad input" in lines[0]  # says that it is not
        assert len(lines[0]) < 450


@pytest.mark.parametrize(("target", "error", "argv"), BUGS, ids=BUG_IDS)
def test_debug_prints_the_traceback_of_a_bug(capsys, monkeypatch, target, error, argv):
    _inject(monkeypatch, target, error)
    code, out, err = run(capsys, *argv, "--debug")
    assert code == 70 and out == ""
    assert err.startswith("Traceback (most recent call last)")
    assert "in broken" in err and "raise error" in err  # the frame that raised
    assert f"{type(error).__name__}: " in err
    assert err.splitlines()[-1].startswith("vifs: internal error: ")


def test_help_documents_the_exit_codes_and_debug(capsys):
    code, out, _ = run(capsys, "--help")
    assert code == 0
    text = " ".join(out.split())
    for item in ("0 success", "1 a file could not be written", "2 bad input",
                 "3 simulation diverged", "4 no solution", "70 internal error", "--debug"):
        assert item in text, item
    code, out, _ = run(capsys, "forces", "--help")
    assert "--debug" in out


def test_bad_toml_file_is_bad_input(capsys, tmp_path):
    """A TOML file that does not parse is refused like any bad input."""
    bad = tmp_path / "bad.toml"
    bad.write_text("[wing\nlength_mm = ")
    code, out, err = run(capsys, "forces", "--species", str(bad))
    assert code == 2 and out == "" and len(err.splitlines()) == 1


def test_no_subcommand_is_one_line_listing_the_commands_and_exits_2(capsys):
    """Bare `vifs` is bad input like any other: one line (the commands, and where the help
    is), not the whole help."""
    code, out, err = run(capsys)
    assert code == 2 and out == ""
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("vifs: error: no command given")
    assert "simulate" in err and "forces" in err and "montecarlo" in err and "vifs --help" in err


def _commands() -> list[str]:
    """The subcommands build_parser defines."""
    import argparse

    from analysis.cli import build_parser

    sub = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    assert len(sub) == 1
    return list(sub[0].choices)


def test_every_command_is_in_the_module_docstring_and_the_readme():
    """A new command is listed where a reader looks for the commands: the CLI's module
    docstring (one line `    vifs COMMAND ...` each) and the README (`vifs COMMAND` at the
    start of a line of its command list)."""
    import re

    import analysis.cli

    commands = _commands()
    assert {"species", "fly", "montecarlo"} <= set(commands)
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    for where, text, pattern in (
            ("analysis/cli.py's docstring", analysis.cli.__doc__, r"^    vifs {}( |$)"),
            ("README.md", readme, r"^vifs {}( |$)")):
        missing = [c for c in commands
                   if not re.search(pattern.format(re.escape(c)), text, re.MULTILINE)]
        assert not missing, f"{where} does not list: {', '.join(missing)}"


@pytest.mark.parametrize("argv", [(), ("species",), ("forces",), ("simulate",)])
def test_help(capsys, argv):
    """--help exits 0 and describes the common options and the command."""
    code, out, _ = run(capsys, *argv, "--help")
    assert code == 0 and out.startswith("usage: vifs")
    if argv:
        assert "--species" in out and "--set" in out and "--json" in out


# ----------------------------------------------------------------------------------------------
# atomic files


def test_atomic_write_leaves_old_file_when_interrupted(tmp_path):
    """A write that fails half way leaves the previous file intact and no temporary file."""
    target = tmp_path / "data.json"
    vio.write_json(target, {"a": 1.0})
    with pytest.raises(KeyboardInterrupt), vio.atomic_open(target, "w") as f:
        f.write('{"half": ')
        raise KeyboardInterrupt
    assert json.loads(target.read_text()) == {"a": 1.0}
    assert [p.name for p in tmp_path.iterdir()] == ["data.json"]


# ----------------------------------------------------------------------------------------------
# the console script


def _vifs_executable() -> str | None:
    here = Path(sys.executable).parent / "vifs"
    return str(here) if here.exists() else shutil.which("vifs")


def test_installed_console_script():
    """The `vifs` entry point of pyproject.toml is installed and runs: JSON on stdout only."""
    exe = _vifs_executable()
    if exe is None:
        pytest.skip("the vifs console script is not installed (pip install -e .)")
    proc = subprocess.run([exe, "forces", "--json", "--phases", "32"], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    d = json.loads(proc.stdout)
    assert d["species"] == BLOWFLY and d["vertical_force_to_weight"] > 1.0
    bad = subprocess.run([exe, "forces", "--set", "wing.length_mm=-1"], capture_output=True,
                         text=True, timeout=120)
    assert bad.returncode == 2 and bad.stdout == "" and len(bad.stderr.splitlines()) == 1


def test_the_console_script_loads_the_cli_behind_its_interrupt_handling():
    """pyproject.toml's `vifs` is analysis.entry:main, which imports no more than the standard
    library before it catches Ctrl-C, and says what analysis.cli says of one."""
    from analysis import cli, entry

    scripts = tomllib.loads(Path(__file__).parents[1].joinpath("pyproject.toml").read_text())
    assert scripts["project"]["scripts"]["vifs"] == "analysis.entry:main"
    line, code = cli._stopped(signal.SIGINT)
    assert entry.INTERRUPTED == (f"{cli.PROG}: {line}", code)


# Python that blocks in the import of NumPy (the first heavy module analysis.cli imports) until
# a signal comes, after saying so on stdout; then runs the given entry
_IMPORT_BLOCKED = """
import sys, time
class Blocked:
    def find_spec(self, name, path=None, target=None):
        if name == "numpy":
            print("importing", flush=True)
            time.sleep(120)
        return None
sys.meta_path.insert(0, Blocked())
sys.argv = ["vifs", "forces", "--json"]
from {module} import main
sys.exit(main())
"""


def test_ctrl_c_while_the_program_loads_is_the_interrupt_line_not_a_traceback():
    """SIGINT in the first second (analysis.cli importing NumPy and CasADi) was a Python
    traceback; through the console script's entry it is 'vifs: interrupted', exit 130."""
    for module, expected in (("analysis.entry", 130), ("analysis.cli", None)):
        proc = subprocess.Popen([sys.executable, "-c", _IMPORT_BLOCKED.format(module=module)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert proc.stdout.readline() == "importing\n"
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=60)
        finally:
            proc.kill()
        if expected is None:  # the cli module alone cannot catch it: what the entry is for
            assert "Traceback" in err and "KeyboardInterrupt" in err
        else:
            assert (proc.returncode, out, err) == (expected, "", "vifs: interrupted\n")


def test_a_closed_stdout_is_exit_1_with_one_line():
    """`vifs forces --json >&-` (fd 1 closed from the start) was exit 70, an AttributeError."""
    proc = subprocess.run([sys.executable, "-m", "analysis.entry", "forces", "--json"],
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                          timeout=120, preexec_fn=lambda: os.close(1))
    lines = proc.stderr.splitlines()
    assert proc.returncode == 1 and len(lines) == 1, proc.stderr
    assert lines[0].startswith("vifs: error: cannot write to stdout")


# ----------------------------------------------------------------------------------------------
# trim, stability, terrain, simulate --sensors


def test_trim_json_balances_and_orbit_closes(capsys):
    d = run_json(capsys, "trim")
    assert d["residual_relative"] < 1e-12
    assert d["mean_lift_N"] == pytest.approx(d["weight_N"], rel=1e-10)
    assert d["periodic_orbit"]["periodicity_residual"] < 1e-12
    assert d["peak_actuator_torque_Nm"] <= d["torque_limit_Nm"] * (1 + 1e-9)


def test_trim_of_an_overweight_vehicle_exits_4(capsys):
    code = main(["trim", "--set", "body.mass_mg=300", "--json"])
    out, err = capsys.readouterr()
    assert code == 4 and out == ""
    # beside the note that the inertia stayed the preset's, one line says why there is no trim
    said = [line for line in err.strip().splitlines() if not line.startswith("vifs: note:")]
    assert len(said) == 1 and "no hover trim" in said[0]


def test_stability_json_and_plots(capsys, tmp_path):
    d = run_json(capsys, "stability", "--out", str(tmp_path))
    lin = d["linear_model"]
    assert len(lin["states"]) == 12 and len(lin["inputs"]) == 8
    assert np.asarray(lin["A"]).shape == (12, 12) and np.asarray(lin["B"]).shape == (12, 8)
    lon = d["subsystems"]["longitudinal"]["eigenvalues_1_s"]
    assert sum(re > 0 for re, _ in lon) == 1  # the unstable oscillatory mode of hover
    assert len(d["floquet"]["multipliers"]) == 8
    for name in ("eigenvalues.png", "modes.png", "bode_actuator.png", "bode_vehicle.png",
                 "stability.json"):
        assert (tmp_path / name).stat().st_size > 0


def test_terrain_keeps_clear_and_writes_files(capsys, tmp_path):
    d = run_json(capsys, "terrain", "--guided", "--out", str(tmp_path))
    assert d["guided_body"] and not d["crashed"] and d["min_clearance_m"] > 0.05
    assert (tmp_path / "terrain.png").stat().st_size > 0


@pytest.mark.slow
def test_terrain_flown_by_the_flapping_model_clears_the_whole_profile(capsys, tmp_path):
    """The reference's Fig. 17 course on the full flapping model under the LQR: it reaches the
    end of the course over the 4 cm bump, never nearer the ground than 5 cm (measured 7.9 cm),
    and the commanded actuator input stays inside the torque limit (measured 9.83 of 10)."""
    d = run_json(capsys, "terrain", "--out", str(tmp_path))
    m = d["meta"]
    assert not d["guided_body"] and not d["crashed"] and m["reached_end"]
    assert d["min_clearance_m"] > 0.05
    assert m["peak_torque_commanded_Nm"] <= m["torque_limit_Nm"]
    assert max(d["ground_m"]) > 0.039  # it did fly over the bump
    assert (tmp_path / "terrain.png").stat().st_size > 0


def test_simulate_with_sensors_names_their_outputs(capsys, tmp_path):
    d = run_json(capsys, "simulate", "--beats", "2", "--sensors", "ocelli,compass",
                 "--out", str(tmp_path))
    assert d["beats"] == 2
    z = np.load(tmp_path / "simulation.npz")
    names = list(z["output_names"])
    assert "ocelli_y1" in names and "compass" in names
    assert (tmp_path / "sensors.png").stat().st_size > 0


def test_unknown_sensor_is_bad_input(capsys):
    code = main(["simulate", "--sensors", "ocelli,sonar"])
    out, err = capsys.readouterr()
    assert code == 2 and out == "" and "sonar" in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_wingbeat_json_verifies_and_saves(capsys, tmp_path):
    """The optimal wingbeat through the CLI: hover verified by simulation, and no more power
    than the best kinematics-family wingbeat."""
    d = run_json(capsys, "wingbeat", "--out", str(tmp_path))
    assert d["positive_power_savings_fraction"] >= 0
    assert (tmp_path / "wingbeat_optimal.png").stat().st_size > 0


def test_wingbeat_of_an_overweight_vehicle_exits_4(capsys):
    code = main(["wingbeat", "--set", "body.mass_mg=300"])
    out, err = capsys.readouterr()
    said = [line for line in err.strip().splitlines() if not line.startswith("vifs: note:")]
    assert code == 4 and out == "" and len(said) == 1


@pytest.mark.slow
def test_maneuver_json_reaches_the_target_and_saves(capsys, tmp_path):
    """A 10 mm hop in 20 wingbeats through the CLI: the averaged optimum ends at the target,
    inside the torque limit by the 256-phase check, and the playback on the full model is
    reported; the plot and the JSON are written."""
    d = run_json(capsys, "maneuver", "--kind", "hop", "--size", "10", "--beats", "20",
                 "--out", str(tmp_path))
    m = d["maneuver"]
    assert m["n_beats"] == 20 and abs(m["x"][-1][1] - 0.010) < 1e-9
    assert m["verification"]["inside_torque_limit"]
    assert set(d["playback"]["final_deviation"]) == {"position_m", "attitude_rad",
                                                     "velocity_m_per_s", "rate_rad_per_s"}
    assert (tmp_path / "maneuver_hop.png").stat().st_size > 0
    assert json.loads((tmp_path / "maneuver_hop.json").read_text())["kind"] == "hop"
    from ocp.tracking import load_plan  # what vifs fly --plan reads of the file

    plan = load_plan(tmp_path / "maneuver_hop.json")
    assert plan["kind"] == "hop"
    assert np.array_equal(plan["x"], m["x"]) and np.array_equal(plan["z"], m["z_rad"])


def test_maneuver_that_cannot_be_flown_exits_4_and_bad_size_2(capsys):
    code, out, err = run(capsys, "maneuver", "--kind", "yaw", "--beats", "1")
    assert code == 4 and out == "" and len(err.strip().splitlines()) == 1
    assert "body rates" in err
    code, out, err = run(capsys, "maneuver", "--kind", "climb", "--size", "inf")
    assert code == 2 and "--size" in err and len(err.strip().splitlines()) == 1


# ----------------------------------------------------------------------------------------------
# inputs and resources (issue 11)


def test_upper_bounds_say_why(capsys):
    """A size option past its bound names the bound and what it protects."""
    for argv, needles in ((("forces", "--phases", "100000000"), ("65536", "round-off")),
                          (("trim", "--phases", "1000000"), ("1024", "time and memory")),
                          (("maneuver", "--kind", "yaw", "--beats", "401"),
                           ("400", "minimum-time search")),
                          (("wingbeat", "--intervals", "201"), ("200", "refines"))):
        code, out, err = run(capsys, *argv)
        assert code == 2 and out == "" and len(err.splitlines()) == 1
        for n in needles:
            assert n in err, (n, err)


def test_maneuver_bound_is_the_minimum_time_search_horizon():
    import inspect

    from analysis import cli
    from ocp.maneuver_search import minimum_time

    assert cli.MAX_MANEUVER_BEATS == inspect.signature(minimum_time).parameters["n_max"].default


def test_a_run_that_would_not_fit_in_memory_is_refused_up_front(capsys, monkeypatch):
    """With 1 GB available, 100000 wingbeats (1.4 GB of states and outputs) are refused before
    the compile, saying what they need and how many fit; Simulator.run from Python raises
    RunTooLarge the same way, before allocating."""
    from vifs_sym import integrators

    monkeypatch.setattr(integrators, "memory_available", lambda: 10**9)
    code, out, err = run(capsys, "simulate", "--beats", "100000")
    assert code == 2 and out == "" and len(err.splitlines()) == 1
    assert "--beats 100000" in err and "1.38 GB" in err and "1 GB of memory available" in err
    fit = int(err.split("expected --beats <= ")[1].split()[0])
    assert 30000 < fit < 40000  # half of 1 GB at 40 steps x 43 numbers x 8 bytes per step
    sim = integrators.Simulator(vs.FlightModel(vs.Insect.preset(BLOWFLY)), 40, compiled=False)
    with pytest.raises(integrators.RunTooLarge) as e:
        sim.run(100000)
    assert e.value.fit == fit and isinstance(e.value, MemoryError)
    assert sim.run(2).x.shape[0] == 81  # small runs do not even look


def test_diverged_simulate_out_writes_the_run_up_to_the_divergence(capsys, tmp_path):
    """A run that tumbles still writes its data, summary and plots up to the divergence (to see
    the tumble), and exits 3 with one line naming the files and the last state with units."""
    code, out, err = run(capsys, "simulate", "--beats", "60", "--no-compile", "--out",
                         str(tmp_path))
    assert code == 3 and out == ""
    assert len(err.splitlines()) == 1 and err.startswith("vifs: error: simulation diverged")
    for unit in (" mm,", " deg,", " m/s (body frame)", " rad/s (body frame)"):
        assert unit in err, err
    for name in ("simulation.npz", "summary.json", "trajectory.png", "wingbeat.png"):
        assert (tmp_path / name).is_file() and str(tmp_path / name) in err
    data = np.load(tmp_path / "simulation.npz")
    step = int(err.split("(step ")[1].split()[0])
    assert data["x"].shape[0] == step + 1 and data["y"].shape[0] == step
    assert np.cos(data["x"][-1, 4]) < 1e-3  # it ends where pitch reached 90 deg
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["diverged"] in err and summary["diverged_at_s"] == pytest.approx(
        data["t"][-1])
    assert summary["beats"] == step // 40


def test_json_stdout_holds_only_json_when_a_c_library_prints(tmp_path):
    """Under --json, what a C library writes to file descriptor 1 (printf, or LAPACK's DLASCL
    lines) goes to stderr: stdout is the JSON document alone, also through a pipe (where C's
    stdout is block-buffered until the guard flushes it)."""
    script = (
        "import ctypes, os, sys\n"
        "from analysis import cli\n"
        "def noisy(args):\n"
        "    ctypes.CDLL(None).printf(b'** On entry to DLASCL parameter number 4\\n')\n"
        "    os.write(1, b'raw fd 1\\n')\n"
        "    cli._emit(args, {'ok': 1}, 'text')\n"
        "    return 0\n"
        "cli.cmd_species = noisy\n"
        "sys.exit(cli.main(['species', '--json']))\n")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout) == {"ok": 1}
    assert "DLASCL" in proc.stderr and "raw fd 1" in proc.stderr


def test_trim_far_from_hover_exits_4_and_hands_lapack_no_nan():
    """A 0.02 mg body on blowfly wings: the periodic orbit's Newton iterate leaves the model's
    domain; that is "no solution" (exit 4, one line), and stdout stays empty (it used to get
    LAPACK's DLASCL lines and an internal error). (0.01 mg was the case until the trim's
    stroke and rotation reaches were scaled alike, issue 14: its trim then lands elsewhere,
    at a 90 deg angle of attack, whose orbit converges.)"""
    proc = subprocess.run([sys.executable, "-m", "analysis.cli", "trim", "--json", "--set",
                           "body.mass_mg=0.02"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 4, proc.stderr
    assert proc.stdout == "" and "DLASCL" not in proc.stderr
    said = [line for line in proc.stderr.splitlines() if not line.startswith("vifs: note:")]
    assert len(said) == 1 and "left the model's domain" in said[0]


@pytest.mark.parametrize("kind", ["fifo", "symlink loop", "directory", "binary"])
def test_species_that_is_no_toml_file_exits_2_at_once(tmp_path, kind):
    """--species naming a FIFO (which would wait for a writer forever), a symlink loop, a
    directory or a binary file: exit 2 at once, one line naming the file. In a subprocess, so a
    regression hangs only until the timeout."""
    path = tmp_path / "insect.toml"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "symlink loop":
        os.symlink(tmp_path / "other.toml", path)
        os.symlink(path, tmp_path / "other.toml")
    elif kind == "directory":
        path.mkdir()
    else:
        path.write_bytes(b"\x00\xff" * 100)
    proc = subprocess.run([sys.executable, "-m", "analysis.cli", "species", "--species",
                           str(path)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and proc.stdout == ""
    assert len(proc.stderr.splitlines()) == 1 and str(path) in proc.stderr, proc.stderr


@pytest.mark.parametrize("signum, code, line", [
    (signal.SIGTERM, 143, "vifs: terminated (SIGTERM)"),
    (signal.SIGINT, 130, "vifs: interrupted"),
])
def test_a_solve_failed_by_a_swallowed_signal_reports_only_the_signal(capsys, monkeypatch,
                                                                      signum, code, line):
    """CasADi turns a signal during an IPOPT solve into a failed solve; the command must then
    say it was stopped (one line, 128 + the signal), not "no hover trim found" as well."""
    import ocp.trim
    from analysis import cli

    def swallowed(*args, **kwargs):  # what IPOPT through CasADi does with the signal
        cli._signalled.append(signum)
        raise ocp.trim.TrimError("no hover trim found (NonIpopt_Exception_Thrown)")
    monkeypatch.setattr(ocp.trim, "hover_trim", swallowed)
    got, out, err = run(capsys, "trim")
    assert got == code
    assert err.strip().splitlines() == [line]
