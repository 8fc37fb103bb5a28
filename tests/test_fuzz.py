"""Property-based fuzzing (hypothesis) of what a user hands the tool: vehicle dictionaries and
preset files, preset names, --set, and the CLI's number options; and, case by case, the hostile
inputs and files (replay and plan files that are not one, names too long for the OS, integers
too long for Python, digits of other scripts, a key given twice).

The property is the CLI's promise: every input gives a result or one clean refusal. From Python
that is an Insect or a ParameterError with a one-line message (and its field, where one field is
to blame); from the command line exit 0, or exit 2 with exactly one "vifs: error:" line on stderr
and nothing on stdout. Any other exception, exit code or output fails the test.

The examples are derandomised (the same ones every run, so CI does not flake) and kept cheap:
loading and validating a vehicle takes ~0.3 ms, and the commands whose work is a simulation or
a solve are replaced by the checks they run before that work (the parsing, the vehicle, the
size of the run), so no example integrates or optimises anything. The number of examples of each
test is EXAMPLES[...] below; together they run in ~15 s.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import tempfile
from pathlib import Path
from unittest import mock

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vifs_sym as vs
from analysis import cli
from vifs_sym.params import SPECIES_DIR, ParameterError, schema

EXAMPLES = {"dict": 300, "toml": 200, "name": 100, "set": 300, "numbers": 400}

BLOWFLY = vs.Insect.preset("blowfly_mfi")
BLOWFLY_TEXT = (SPECIES_DIR / "blowfly_mfi.toml").read_text()
FIELDS = [f for f in schema()]
KEYS = [f"{f.section}.{f.key}" for f in FIELDS]
PLAN = Path(__file__).parent / "data" / "maneuver_climb_5mm_10.json"


def fuzz_settings(name: str):
    return settings(max_examples=EXAMPLES[name], deadline=None, derandomize=True,
                    database=None, suppress_health_check=[HealthCheck.too_slow])


# ----------------------------------------------------------------------------------------------
# values


def _nested(depth: int):
    v = 1.0
    for _ in range(depth):
        v = [v]
    return v


# what a TOML file (or a Python caller) can put where a number, a flag or a name belongs
scalars = st.one_of(
    st.booleans(),
    st.integers(),
    st.integers(min_value=-(10 ** 500), max_value=10 ** 500),  # no float holds these
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-1e3, max_value=1e3),
    st.text(max_size=12),
    st.sampled_from(["deng2003", "dickinson1999", "", "nan", "inf"]),
    st.dates(),
    st.sampled_from([np.int64(12), np.float32(0.5), np.bool_(True), np.float64("nan")]),
)
values = st.one_of(
    st.recursive(scalars, lambda c: st.lists(c, max_size=4)
                 | st.dictionaries(st.text(max_size=6), c, max_size=3), max_leaves=8),
    st.integers(min_value=100, max_value=3000).map(_nested),  # past what repr recurses into
)


def in_range(f):
    """A value the field takes (so that some examples load)."""
    if f.kind == "bool":
        return st.booleans()
    if f.kind == "choice":
        return st.sampled_from(f.choices)
    x = st.floats(min_value=f.lo, max_value=f.hi)
    return st.lists(x, min_size=3, max_size=3) if f.size == 3 else x


edits = st.lists(st.one_of(
    st.sampled_from(FIELDS).flatmap(lambda f: st.tuples(st.just(f.section), st.just(f.key),
                                                        st.one_of(in_range(f), values))),
    st.tuples(st.sampled_from(FIELDS).map(lambda f: f.section), st.text(max_size=8), values),
    st.tuples(st.sampled_from(["meta", "wing", "limits", "nosuch", ""]), st.none(), values),
    st.tuples(st.sampled_from(FIELDS).map(lambda f: f.section),
              st.sampled_from(FIELDS).map(lambda f: f.key), st.just(KeyError)),  # delete
), min_size=1, max_size=4)


def _edited(edit_list) -> dict:
    data = {s: dict(t) for s, t in BLOWFLY.raw.items()}
    for section, key, value in edit_list:
        if key is None:
            data[section] = value
        elif value is KeyError:
            if isinstance(data.get(section), dict):
                data[section].pop(key, None)
        else:
            if not isinstance(data.get(section), dict):
                data[section] = {}
            data[section][key] = value
    return data


def _clean_refusal(e: ParameterError) -> None:
    text = str(e)
    assert text and "\n" not in text and len(text) < 2000, text
    assert e.field is None or isinstance(e.field, str)


@fuzz_settings("dict")
@given(edits)
def test_any_vehicle_dictionary_loads_or_is_one_parameter_error(edit_list):
    data = _edited(edit_list)
    try:
        ins = vs.Insect.from_dict(data, where="fuzz")
    except ParameterError as e:
        _clean_refusal(e)
        return
    # what loads is a vehicle the model can take: every number finite, every field in range
    for f in FIELDS:
        v = getattr(getattr(ins, f.section), f.attr)
        if f.kind == "float":
            for x in (v if f.size > 1 else [v]):
                shown = x / f.scale  # back in the file's unit, up to the conversion's round-off
                assert math.isfinite(x)
                assert f.lo - 1e-12 * abs(f.lo) <= shown <= f.hi + 1e-12 * abs(f.hi)


@fuzz_settings("dict")
@given(st.sampled_from(KEYS + ["wing.span_mm", "meta.name", "", "wing", ".", "a.b.c"]), values)
def test_replace_gives_a_vehicle_or_one_parameter_error_without_set(dotted, value):
    try:
        BLOWFLY.replace(dotted, value)
    except ParameterError as e:
        _clean_refusal(e)
        assert "--set" not in str(e)


# ----------------------------------------------------------------------------------------------
# files and names

_LINES = BLOWFLY_TEXT.splitlines()
_VALUE_LINES = [i for i, line in enumerate(_LINES) if "=" in line and not line.startswith("#")]


@st.composite
def mutated_files(draw) -> bytes:
    """The blowfly file with a few lines' values replaced by arbitrary text, lines inserted or
    deleted, or bytes spliced in."""
    lines = list(_LINES)
    for _ in range(draw(st.integers(1, 3))):
        how = draw(st.sampled_from(["value", "insert", "delete"]))
        i = draw(st.sampled_from(_VALUE_LINES))
        if how == "value":
            key = lines[i].split("=")[0]
            lines[i] = key + "= " + draw(st.one_of(
                st.text(max_size=30),
                st.integers(min_value=-(10 ** 400), max_value=10 ** 400).map(str),
                st.floats().map(repr),
                st.integers(1, 2000).map(lambda n: "[" * n + "1" + "]" * n)))
        elif how == "insert":
            lines.insert(i, draw(st.text(max_size=30)))
        else:
            lines[i] = ""
    text = "\n".join(lines).encode("utf-8", "surrogatepass")
    if draw(st.booleans()):
        at = draw(st.integers(0, len(text)))
        text = text[:at] + draw(st.binary(max_size=16)) + text[at:]
    return text


@fuzz_settings("toml")
@given(mutated_files())
def test_any_species_file_loads_or_is_one_parameter_error(content):
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "fuzz.toml")
        with open(path, "wb") as f:
            f.write(content)
        try:
            vs.Insect.from_toml(path)
        except ParameterError as e:
            _clean_refusal(e)


@fuzz_settings("name")
@given(st.one_of(st.text(max_size=40), st.sampled_from(
    ["..", "../../x", "/", "/dev/zero", "/proc/self/mem", ".", "~", "blowfly_mfi.toml",
     "species/blowfly_mfi", "\x00", "a" * 5000])))
def test_any_preset_name_is_a_preset_or_one_parameter_error(name):
    for loader in (vs.Insect.preset, vs.Insect.load):
        try:
            ins = loader(name)
        except ParameterError as e:
            _clean_refusal(e)
            assert e.field == "species"
        else:
            assert loader is vs.Insect.load or name in vs.list_presets()
            assert isinstance(ins, vs.Insect)


# ----------------------------------------------------------------------------------------------
# the command line


def _vifs(argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(list(argv))
    return code, out.getvalue(), err.getvalue()


def _assert_result_or_refusal(argv, code, out, err):
    if code == 0:
        assert out, argv
        return
    assert code == 2, (argv, code, err)
    lines = err.splitlines()
    assert out == "" and len(lines) == 1 and lines[0].startswith("vifs: error: "), (argv, err)
    assert len(lines[0]) < 2000


set_texts = st.one_of(
    st.text(max_size=40),
    st.tuples(st.sampled_from(KEYS), st.one_of(
        st.text(max_size=20),
        st.floats().map(repr),
        st.integers(min_value=-(10 ** 400), max_value=10 ** 400).map(str),
        st.integers(1, 2000).map(lambda n: "[" * n + "]" * n),
        st.lists(st.floats().map(repr), max_size=4).map(lambda v: "[" + ", ".join(v) + "]"),
        st.sampled_from(["true", "false", '"12"', "dickinson1999", "1e400", "-0.0", "0x10",
                         "1_000", "12 # comment", "{a = 1}", "1979-05-27"]),
    )).map(lambda kv: f"{kv[0]}={kv[1]}"),
)


@fuzz_settings("set")
@given(st.lists(set_texts, min_size=1, max_size=3), st.booleans())
def test_any_set_is_applied_or_one_clean_refusal(sets, as_json):
    argv = ["species"] + [a for s in sets for a in ("--set", s)] + (["--json"] if as_json else [])
    _assert_result_or_refusal(argv, *_vifs(argv))


# The commands' own work (a simulation, a solve) replaced by the checks each runs before it:
# what is left is the parsing of every option and the validation of its value.
_MODEL = vs.FlightModel(BLOWFLY, drive="prescribed")


def _checks_of(command):
    def simulate(args):
        if args.sensors is not None:
            cli._sensors(args.sensors)
        cli.load_insect(args.species, args.set)
        cli._check_run_size(_MODEL, args.beats, args.steps_per_beat)
        print("ok")
        return 0

    def fly(args):
        ins = cli.load_insect(args.species, args.set)
        cli._check_flight_size(ins, args.duration, 40)
        cli._start(args.start)
        if args.gust is not None:
            cli._gust(args.gust)
        if args.mismatch is not None:
            cli._mismatch(args.mismatch)
        print("ok")
        return 0

    def maneuver(args):
        cli.load_insect(args.species, args.set)
        cli._maneuver_size(args.kind, args.size)
        print("ok")
        return 0

    def other(args):
        cli.load_insect(args.species, args.set)
        print("ok")
        return 0

    return {"simulate": simulate, "fly": fly, "maneuver": maneuver}.get(command, other)


NUMBER_OPTIONS = [
    ("forces", "--phases"), ("simulate", "--beats"), ("simulate", "--steps-per-beat"),
    ("simulate", "--height"), ("simulate", "--noise-seed"), ("trim", "--phases"),
    ("trim", "--steps-per-beat"), ("stability", "--phases"), ("stability", "--steps-per-beat"),
    ("terrain", "--speed"), ("terrain", "--height"), ("wingbeat", "--intervals"),
    ("maneuver", "--size"), ("maneuver", "--beats"), ("fly", "--duration"), ("fly", "--noise"),
    ("fly", "--seed"), ("fly", "--start"), ("fly", "--gust"), ("fly", "--mismatch"),
    ("sweep", "--vary"), ("sweep", "--sample"), ("sweep", "--seed"), ("sweep", "--workers"),
    ("montecarlo", "--runs"), ("montecarlo", "--duration"), ("montecarlo", "--gust-spread"),
    ("montecarlo", "--noise"), ("montecarlo", "--seed"), ("montecarlo", "--worst"),
    ("montecarlo", "--start-spread"), ("montecarlo", "--mismatch-spread"),
    ("forces", "--speed"), ("trim", "--speed"), ("power-curve", "--speeds"),
    ("power-curve", "--phases"), ("fit-kinematics", "--phases"), ("stability", "--speed"),
    ("forces", "--body-pitch"),
]
_KEYED = {"--start": ["roll", "pitch", "x", "vz", "wx", "nope"],
          "--gust": ["speed", "start", "duration", "direction"],
          "--mismatch": ["mass", "inertia", "quality_factor", "resonance", "nope"],
          "--vary": ["wing.length_mm", "kinematics.frequency_hz", "body.inertia_mg_mm2", "no.pe"],
          "--start-spread": ["roll", "x", "vz", "nope"],
          "--mismatch-spread": ["mass", "inertia", "quality_factor"]}

numbers = st.one_of(
    st.integers().map(str),
    st.integers(min_value=-(10 ** 400), max_value=10 ** 400).map(str),
    st.floats().map(repr),
    st.floats(min_value=-1e4, max_value=1e4).map(repr),
    st.sampled_from(["nan", "-inf", "1e400", "1e-400", "0", "-0", "1e8", "0x10", "1_0", " 3 ",
                     "", "٣", "1" * 5000]),
    st.text(max_size=12),
)


@st.composite
def option_values(draw):
    command, option = draw(st.sampled_from(NUMBER_OPTIONS))
    if option in _KEYED and draw(st.booleans()):
        pairs = draw(st.lists(st.tuples(st.sampled_from(_KEYED[option]), numbers),
                              min_size=1, max_size=3))
        value = ",".join(f"{k}={v}" for k, v in pairs)
    else:
        value = draw(numbers)
    extra = ["--kind", draw(st.sampled_from(["yaw", "hop", "climb"]))] \
        if command == "maneuver" else []
    if command == "simulate" and option == "--noise-seed":
        extra = ["--sensors", "ocelli"]
    if command == "sweep" and option != "--vary":
        extra = ["--vary", "wing.length_mm=9,10"]
    if command == "fit-kinematics":
        extra = ["drosophila_fry2005"]
    return [command, *extra, f"{option}={value}"]


def _checks_only() -> dict:
    """Every command body replaced by its option checks alone (mock.patch.multiple of cli)."""
    targets = {f"cmd_{c}": _checks_of(c) for c in
               ("forces", "simulate", "trim", "stability", "terrain", "wingbeat", "maneuver",
                "fly", "power_curve", "fit_kinematics")}
    targets.update({"cmd_sweep": _study_checks(cli.sweep_arguments),
                    "cmd_montecarlo": _study_checks(cli.montecarlo_arguments)})
    return targets


@fuzz_settings("numbers")
@given(option_values())
def test_any_number_option_is_taken_or_one_clean_refusal(argv):
    with mock.patch.multiple(cli, **_checks_only()):
        _assert_result_or_refusal(argv, *_vifs(argv))


def _study_checks(arguments):
    """A study command that checks its options as the real one does, and runs nothing."""
    def run(args):
        arguments(args)
        print("ok")
        return 0
    return run


def test_the_fuzzed_checks_are_the_commands_own():
    """The stand-ins above call the functions the real commands call before their work (so the
    number test fuzzes what a user meets, not a copy)."""
    import inspect

    simulate, fly = inspect.getsource(cli.cmd_simulate), inspect.getsource(cli.cmd_fly)
    assert "_maneuver_size(args.kind, args.size)" in inspect.getsource(cli.cmd_maneuver)
    assert "_check_run_size(model, args.beats, args.steps_per_beat)" in simulate
    assert "_check_flight_size(ins, sc.duration" in fly
    for name in ("_start(args.start)", "_gust(args.gust)", "_mismatch(args.mismatch)"):
        assert name in fly
    assert "sweep_arguments(args)" in inspect.getsource(cli.cmd_sweep)
    assert "montecarlo_arguments(args)" in inspect.getsource(cli.cmd_montecarlo)



# ----------------------------------------------------------------------------------------------
# hostile inputs and files: each case refused as the README's exit codes say, with one line
# that names the option or the key, before any work


def _refused(argv, *words, code=2):
    """`vifs argv` exits `code` with one 'vifs: error:' line holding `words`, stdout empty."""
    got, out, err = _vifs(argv)
    lines = err.splitlines()
    assert got == code and out == "" and len(lines) == 1, (argv, got, err)
    assert lines[0].startswith("vifs: error: ") and len(lines[0]) < 2000, lines
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


@pytest.mark.parametrize("argv, words", [
    (["simulate", "--sensors", "ocelli,ocelli"], ("--sensors", "ocelli named twice")),
    (["fly", "--start", "roll=1,pitch=2,roll=3"], ("--start", "roll given twice")),
    (["fly", "--mismatch", "mass=0.1,mass=0.2"], ("--mismatch", "mass given twice")),
    (["fly", "--gust", "speed=1,speed=2"], ("--gust", "speed given twice")),
    (["montecarlo", "--start-spread", "x=1,x=2"], ("--start-spread", "x given twice")),
    (["forces", "--set", "wing.length_mm=10\nwing.area_mm2=20"], ("--set", "line break")),
    (["forces", "--set", "wing.length_mm=10\rwing.area_mm2=20"], ("--set", "line break")),
    (["forces", "--set", "wing.length_mm=" + "1" * 5000], ("--set", "wing.length_mm",
                                                           "integer of more than 4300")),
    (["terrain", "--compile"], ("--compile", "only with --guided")),
    (["terrain", "--guided", "--height", "1e308"], ("--height", "at most 10")),
    (["simulate", "--height", "1e308"], ("--height", "at most 10")),
    (["sweep", "--vary", "wing.length_mm=9,10", "--eval", "forces", "--outputs",
      "peak_torque_to_limit,vertical_force_to_weight,peak_torque_to_limit"],
     ("--outputs", "peak_torque_to_limit named twice")),
    (["sweep", "--vary", "wing.length_mm=٩,١٠"], ("--vary", "not ASCII")),
    ([], ("no command given", "species, forces", "montecarlo", "vifs --help")),
])
def test_a_hostile_option_is_one_line_naming_it(argv, words, tmp_path):
    _refused(argv + (["--out", str(tmp_path / "o")] if argv[:1] == ["sweep"] else []), *words)
    assert not (tmp_path / "o").exists()  # refused before anything is written


@pytest.mark.parametrize("command, option", NUMBER_OPTIONS)
@pytest.mark.parametrize("digits", ["١٢", "５", "1٢"])
def test_digits_of_other_scripts_are_no_number(command, option, digits):
    """Python's float() and int() read '١٢' as 12 and the full-width '５' as 5; no option
    does."""
    value = f"{_KEYED[option][0]}={digits}" if option in _KEYED else digits
    if option == "--vary":
        value = f"wing.length_mm={digits},10"
    extra = {"maneuver": ["--kind", "climb"], "fit-kinematics": ["drosophila_fry2005"],
             "sweep": ["--vary", "wing.length_mm=9,10"] if option != "--vary" else [],
             "simulate": ["--sensors", "ocelli"] if option == "--noise-seed" else []}
    with mock.patch.multiple(cli, **_checks_only()):
        _refused([command, *extra.get(command, []), f"{option}={value}"], option)


_LONG_NAME = "a" * 300 + ".json"  # past NAME_MAX (255): the OS refuses to look it up


@pytest.mark.parametrize("argv", [
    ["fly", "--plan", _LONG_NAME], ["fly", "--controller", "lqr", "--plan", _LONG_NAME],
    ["fly", "--replay", _LONG_NAME], ["forces", "--species", _LONG_NAME[:-5] + ".toml"],
    ["forces", "--kinematics", _LONG_NAME], ["fit-kinematics", _LONG_NAME],
])
def test_a_file_name_too_long_is_bad_input_naming_the_option(argv):
    option = next((a for a in argv if a in ("--plan", "--replay", "--species", "--kinematics")),
                  "kinematics")
    _refused(argv, option.lstrip("-"), "is not a file" if option in ("--plan", "--replay")
             else "File name too long")


def _kinematics(left_stroke: str, right_stroke: str | None = None, harmonics: str = "") -> str:
    """A kinematics file (docs/kinematics.md) with these stroke keys, the rotation fixed."""
    rotation = "a0_deg = 0.0\na_deg = [40.0]\nb_deg = [0.0]\n"
    text = (f'[meta]\nsource = "made up"\n{harmonics}\n[left.stroke]\n{left_stroke}\n'
            f"[left.rotation]\n{rotation}")
    if right_stroke is not None:
        text += f"[right.stroke]\n{right_stroke}\n[right.rotation]\n{rotation}"
    return text


_STILL = "a0_deg = 10.0\na_deg = [0.0, 0.0]\nb_deg = [0.0, 0.0]"
_FLAT_SERIES = "phase = [0.0, 0.25, 0.5, 0.75]\nangle_deg = [3.0, 3.0, 3.0, 3.0]"
_MOVING = "a0_deg = 10.0\na_deg = [60.0, 0.0]\nb_deg = [0.0, 0.0]"


@pytest.mark.parametrize("text, field, moving", [
    (_kinematics(_STILL), "left.stroke", _kinematics(_STILL.replace("[0.0, 0.0]", "[0.5, 0.0]",
                                                                    1))),
    (_kinematics(_FLAT_SERIES, harmonics="harmonics = 1"), "left.stroke",
     _kinematics(_FLAT_SERIES.replace("3.0, 3.0, 3.0, 3.0", "3.0, 3.5, 3.0, 2.5"),
                 harmonics="harmonics = 1")),
    (_kinematics(_MOVING, _STILL), "right.stroke", _kinematics(_MOVING, _MOVING)),
])
@pytest.mark.parametrize("command", [["forces"], ["forces", "--speed", "1"], ["fit-kinematics"]])
def test_a_kinematics_file_whose_stroke_does_not_move_is_refused(tmp_path, text, field, moving,
                                                                 command):
    """A stroke of no amplitude is the advance ratio's zero denominator (it was exit 70, a
    ZeroDivisionError); one that moves a degree peak to peak loads."""
    from vifs_sym.measured import load_kinematics

    path = tmp_path / "still.toml"
    path.write_text(text)
    argv = command + ([str(path)] if command == ["fit-kinematics"] else ["--kinematics",
                                                                          str(path)])
    _refused(argv, field, "peak to peak", "at least 1 deg")
    path.write_text(moving)
    assert load_kinematics(path).n_harmonics >= 1


_DIGITS = "7" * 5000  # past Python's 4300-digit limit of int(str)


def _blowfly_with(key: str, text: str) -> str:
    section, _, name = key.partition(".")
    lines, inside = [], False
    for line in BLOWFLY_TEXT.splitlines():
        if line.startswith("["):
            inside = line.strip() == f"[{section}]"
        if inside and line.split("=")[0].strip() == name:
            line = f"{name} = {text}"
        lines.append(line)
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("where", ["species", "kinematics", "replay", "plan"])
def test_an_integer_of_5000_digits_is_refused_naming_its_field(tmp_path, where):
    """tomllib and json raise a bare ValueError for it (exit 70 before)."""
    if where == "species":
        path = tmp_path / "fly.toml"
        path.write_text(_blowfly_with("wing.length_mm", _DIGITS))
        _refused(["forces", "--species", str(path)], "wing.length_mm", "5000 digits")
    elif where == "kinematics":
        path = tmp_path / "k.toml"
        path.write_text(_kinematics(_STILL.replace("a0_deg = 10.0", f"a0_deg = {_DIGITS}")))
        _refused(["forces", "--kinematics", str(path)], "left.stroke.a0_deg", "5000 digits")
    elif where == "replay":
        rec = _replay_record()
        path = tmp_path / "r.json"
        path.write_text(json.dumps(rec).replace(str(rec["task"]["seed"]), _DIGITS))
        _refused(["fly", "--replay", str(path)], "task.seed", "integer of 5000 digits")
    else:
        rec = json.loads(PLAN.read_text())
        rec["result"]["x"][2][0] = 0
        path = tmp_path / "p.json"
        path.write_text(json.dumps(rec).replace("[0, ", f"[{_DIGITS}, "))
        _refused(["fly", "--controller", "lqr", "--plan", str(path)], "result.x", "row 2",
                 "integer of 5000 digits")


# --- vifs fly --replay FILE: what analysis.montecarlo.replay_record writes, and nothing else


def _replay_record() -> dict:
    """A replay file's record as cmd_montecarlo writes it (replay_record of a drawn task, and
    the table's row beside it), on a vehicle with a --set, without flying anything."""
    from analysis.montecarlo import make_montecarlo, replay_record

    study = make_montecarlo("blowfly_mfi", [("wing.length_mm", 10.0)], 1, ["lqr"],
                            mismatch_spread={"mass": 0.1, "inertia": 0.1})
    return {**replay_record(study.tasks[0], study.setup), "row": {"run": 0}}


def _edited_replay(edit):
    rec = _replay_record()
    edit(rec)
    return rec


def _set(where: str, key: str, value):
    def edit(rec):
        (rec if where == "" else rec[where])[key] = value
    return edit


def _drop(where: str, key: str):
    def edit(rec):
        (rec if where == "" else rec[where]).pop(key)
    return edit


_BAD_REPLAYS = [  # (what, the file's text or an edit of a good record, words of the refusal)
    ("nested 1e5 deep", "[" * 100_000 + "]" * 100_000, ["nested too deeply"]),
    ("a list", "[1, 2]", ["holds a list", "JSON object"]),
    ("not JSON", "{format: 1}", ["cannot be read as JSON"]),
    ("not UTF-8", b"\xff\xfe{}", ["not UTF-8"]),
    ("no species", _drop("", "species"), ["species is missing"]),
    ("no set", _drop("", "set"), ["set is missing"]),
    ("no setup", _drop("", "setup"), ["setup is missing"]),
    ("no task", _drop("", "task"), ["task is missing"]),
    ("set an int", _set("", "set", 3), ["set = 3", "a list"]),
    ("set item short", _set("", "set", [["wing.length_mm"]]), ["set[0]", "SECTION.KEY"]),
    ("set value bad", _set("", "set", [["wing.length_mm", -1]]), ["wing.length_mm = -1"]),
    ("set key unknown", _set("", "set", [["wing.lenght_mm", 9]]), ["did you mean"]),
    ("task a list", _set("", "task", [1]), ["task = [1]", "an object"]),
    ("task a string", _set("", "task", "run 0"), ["task = 'run 0'", "an object"]),
    ("task key unknown", _set("task", "worker", 1), ["task.worker", "not a key"]),
    ("start a string", _set("task", "start_roll", "5"), ["task.start_roll = '5'", "finite"]),
    ("start unknown", _set("task", "start_rol", 5.0), ["task.start_*", "rol=5.0"]),
    ("start 1e308", _set("task", "start_roll", 1e308), ["task.start_*", "--start: roll",
                                                        "at most 180"]),
    ("start NaN", _set("task", "start_x", math.nan), ["task.start_x = nan", "finite"]),
    ("seed a float", _set("task", "seed", 3.5), ["task.seed = 3.5", "integer"]),
    ("seed a string", _set("task", "seed", "3"), ["task.seed = '3'", "integer"]),
    ("seed a bool", _set("task", "seed", True), ["task.seed = True", "integer"]),
    ("seed negative", _set("task", "seed", -1), ["task.seed = -1", "integer >= 0"]),
    ("controller", _set("task", "controller", "pid"), ["controller = 'pid'"]),
    ("noise NaN", _set("setup", "noise_scale", math.nan), ["setup.noise_scale = nan"]),
    ("noise negative", _set("setup", "noise_scale", -1.0), ["setup.noise_scale",
                                                            "from 0 to 1000"]),
    ("noise a string", _set("setup", "noise_scale", "1"), ["setup.noise_scale = '1'"]),
    ("gust NaN", _set("task", "gust_speed_m_s", math.nan), ["task.gust_speed_m_s = nan"]),
    ("gust 1e308", _set("task", "gust_speed_m_s", 1e308), ["task.gust_*", "--gust: speed",
                                                           "from -50 to 50"]),
    ("gust negative", _set("task", "gust_speed_m_s", -0.2), ["task.gust_speed_m_s", ">= 0"]),
    ("gust heading inf", _set("task", "gust_heading_deg", math.inf),
     ["task.gust_heading_deg = inf"]),
    ("gust half given", _drop("task", "gust_start_s"), ["task.gust_start_s is missing"]),
    ("mismatch 0.7", _set("task", "mismatch_mass", 0.7), ["task.mismatch_*",
                                                          "between -0.5 and 0.5"]),
    ("duration 0", _set("setup", "duration_s", 0), ["setup.duration_s", "> 0"]),
    ("duration 1e308", _set("setup", "duration_s", 1e308), ["--duration 1e+308", "memory"]),
    ("feedback", _set("setup", "feedback", "radar"), ["feedback = 'radar'"]),
    ("species null", _set("", "species", None), ["species = None", "a string"]),
    ("species unknown", _set("", "species", "dragon"), ["no preset named 'dragon'"]),
    ("format", _set("", "format", "vifs-replay-0"), ["format = 'vifs-replay-0'"]),
]


@pytest.mark.parametrize("what, content, words", _BAD_REPLAYS, ids=[c[0] for c in _BAD_REPLAYS])
def test_a_file_that_is_no_replay_is_refused_naming_the_key(tmp_path, what, content, words):
    """Each of these was flown (NaN noise tumbled the body to 542 deg, species null flew the
    default preset) or exit 70 (KeyError, TypeError, AttributeError, RecursionError)."""
    path = tmp_path / "worst.json"
    if callable(content):
        content = json.dumps(_edited_replay(content))
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    flown = mock.Mock(side_effect=AssertionError("a bad replay was flown"))
    with mock.patch.object(cli, "_fly_loop", flown):
        _refused(["fly", "--replay", str(path)], "--replay", *words)


def test_a_replay_larger_than_any_is_refused_unread(tmp_path):
    path = tmp_path / "worst.json"
    with open(path, "wb") as f:  # 100 MB, sparse: the size is refused before a byte is read
        f.truncate(100 << 20)
    _refused(["fly", "--replay", str(path)], "--replay", "larger than an input file can be")


def test_a_good_replay_is_the_run_montecarlo_flew():
    """What load_replay gives is analysis.montecarlo.scenario_of's Scenario of the task, on the
    record's vehicle."""
    from analysis.montecarlo import scenario_of

    rec = _replay_record()
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "worst.json")
        with open(path, "w") as f:
            json.dump(rec, f)
        ins, sc = cli.load_replay(path)
    assert ins == vs.Insect.preset("blowfly_mfi").replace("wing.length_mm", 10.0)
    assert sc.to_dict() == scenario_of(rec["task"], rec["setup"]).to_dict()
    assert sc.gust is not None and set(sc.mismatch) == {"mass", "inertia"}


# a replayed value -> (the option whose check it must pass, that option's text for it)
_REPLAYED_AS = {
    "start_roll": lambda v: (cli._start, f"roll={v!r}"),
    "start_z": lambda v: (cli._start, f"z={v!r}"),
    "gust_speed_m_s": lambda v: (cli._gust, f"speed={v!r},start=0.1,duration=0.05"),
    "mismatch_inertia": lambda v: (cli._mismatch, f"inertia={v!r}"),
    "noise_scale": lambda v: (cli._noise_scale, repr(v)),
    "duration_s": lambda v: (_flight_duration, repr(v)),
}


def _flight_duration(text: str) -> None:
    """What vifs fly checks of --duration: the number, then the memory the flight keeps."""
    cli._check_flight_size(BLOWFLY, cli._positive(text), 40)


@fuzz_settings("numbers")
@given(st.sampled_from(sorted(_REPLAYED_AS)), st.one_of(
    st.floats(allow_nan=False), st.floats(-2e3, 2e3), st.sampled_from([0.0, -0.0, 1e308]),
    st.integers(-10 ** 30, 10 ** 30)))
def test_a_replay_passes_exactly_the_checks_of_the_options_it_replays(key, value):
    """A replayed number is refused where the option it replays refuses it, and only there
    (a negative gust aside: a Monte Carlo gust's speed is its peak, its heading its way)."""
    where = "setup" if key in ("noise_scale", "duration_s") else "task"
    rec = _edited_replay(_set(where, key, value))
    check, text = _REPLAYED_AS[key](value)
    try:
        check(text)
        option_takes = not (key == "gust_speed_m_s" and value < 0)
    except (cli.UsageError, argparse.ArgumentTypeError):
        option_takes = False
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "worst.json")
        with open(path, "w") as f:
            json.dump(rec, f)
        try:
            cli.load_replay(path)
            replay_takes = True
        except cli.UsageError:
            replay_takes = False
    assert replay_takes == option_takes, (key, value)


# --- vifs fly --plan FILE: a maneuver record, and nothing else


def _plan_edit(edit):
    rec = json.loads(PLAN.read_text())
    edit(rec["result"])
    return rec


def _row(key: str, k: int, j: int, value):
    def edit(res):
        res[key][k][j] = value
    return edit


_BAD_PLANS = [
    ("a list", "[1]", ["holds a list"]),
    ("nested 1e5 deep", "[" * 100_000 + "]" * 100_000, ["nested too deeply"]),
    ("not JSON", "x = 1", ["cannot be read as JSON"]),
    ("result a string", '{"result": "x"}', ["x is missing"]),
    ("maneuver a string", _plan_edit(lambda r: r.update(maneuver="climb")),
     ["result.maneuver is not an object"]),
    ("kind a list", _plan_edit(lambda r: r["maneuver"].update(kind=["climb"])),
     ["result.maneuver.kind = ['climb']"]),
    ("no x", _plan_edit(lambda r: r.pop("x")), ["result.x is missing"]),
    ("no z", _plan_edit(lambda r: r.pop("z_rad")), ["result.z_rad is missing"]),
    ("x empty", _plan_edit(lambda r: r.update(x=[], z_rad=[])), ["result.x is not a list"]),
    ("x a row short", _plan_edit(lambda r: r["x"][3].pop()), ["result.x is not a list of rows"]),
    ("x a string", _plan_edit(_row("x", 3, 0, "0.1")), ["result.x", "row 3", "not a number"]),
    ("x a bool", _plan_edit(_row("x", 3, 0, True)), ["result.x", "row 3", "not a number"]),
    ("z a beat short", _plan_edit(lambda r: r["z_rad"].pop()), ["one state more"]),
    ("x NaN", _plan_edit(_row("x", 5, 2, math.nan)), ["result.x", "row 5", "z = nan"]),
    ("x huge", _plan_edit(_row("x", 5, 2, 1e300)), ["result.x", "row 5", "z = 1e+300"]),
    ("x integer past floats", _plan_edit(_row("x", 5, 2, 10 ** 400)), ["past any float"]),
    ("pitch past 90 deg", _plan_edit(_row("x", 4, 4, 1.6)), ["pitch = 1.6"]),
    ("z huge", _plan_edit(_row("z_rad", 5, 0, 1e300)), ["result.z_rad", "amplitude_left"]),
    ("z aoa negative", _plan_edit(_row("z_rad", 1, 2, -0.1)), ["aoa_mid_left = -0.1"]),
]


@pytest.mark.parametrize("what, content, words", _BAD_PLANS, ids=[c[0] for c in _BAD_PLANS])
def test_a_file_that_is_no_plan_is_refused_naming_the_key_before_the_work(tmp_path, what,
                                                                          content, words):
    """Each was exit 70 after the loop's design (AttributeError, RecursionError, ...) or flew
    to 'position RMS inf mm'."""
    path = tmp_path / "plan.json"
    path.write_text(content if isinstance(content, str) else json.dumps(content))
    designed = mock.Mock(side_effect=AssertionError("the loop was designed for a bad plan"))
    with mock.patch.object(cli, "_fly_loop", designed):
        _refused(["fly", "--controller", "lqr", "--plan", str(path)], "--plan", *words)


@pytest.mark.parametrize("layout", ["study record", "vifs maneuver --out", "result itself"])
def test_a_plan_is_read_where_each_writer_puts_it(tmp_path, layout):
    """A maneuver study's record holds the plan under "result", the file of vifs maneuver
    --out under "maneuver" (the ManeuverReport's to_dict, beside the trim), and a
    ManeuverResult.to_dict() at the top."""
    from ocp.tracking import load_plan

    result = json.loads(PLAN.read_text())["result"]
    rec = {"study record": {"result": result, "note": "..."},
           "vifs maneuver --out": {"insect": "blowfly_mfi", "kind": "climb", "trim": {},
                                   "maneuver": result, "playback": {}},
           "result itself": result}[layout]
    path = tmp_path / "maneuver_climb.json"
    path.write_text(json.dumps(rec))
    plan = load_plan(path)
    assert plan["kind"] == "climb"
    assert np.array_equal(plan["x"], result["x"]) and np.array_equal(plan["z"], result["z_rad"])


def test_a_closed_stdout_is_exit_1_in_one_line(capsys):
    """`vifs forces --json >&-`: Python starts with sys.stdout None (it was exit 70, an
    AttributeError on flush)."""
    with mock.patch.object(cli.sys, "stdout", None):
        code = cli.main(["forces", "--json"])
    err = capsys.readouterr().err.splitlines()
    assert code == 1 and len(err) == 1 and "stdout" in err[0] and "closed" in err[0], err


# ----------------------------------------------------------------------------------------------
# a study's --resume files and --scheduler address

def _study_settings(n: int):
    return settings(max_examples=n, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow,
                                           HealthCheck.function_scoped_fixture])


def _resumable(directory):
    """A two-task sweep's manifest and a table with both rows, as run_study writes them."""
    from analysis import study as sm
    from analysis.sweep import make_sweep, parse_vary

    study = make_sweep("blowfly_mfi", [], dict([parse_vary("wing.length_mm=9,10")]), "forces")
    rows = [{**t, "status": "ok", "wall_s": 0.1, **dict.fromkeys(study.outputs, 1.5)}
            for t in study.tasks]
    sm._write_table(directory / sm.TABLE, study.columns, rows)
    cli.write_json(directory / sm.MANIFEST, sm._manifest(study, "complete", 2))
    return study


@st.composite
def damaged_bytes(draw, original: bytes) -> bytes:
    """`original` with bytes spliced in, cut out or replaced, or a line repeated."""
    data = original
    for _ in range(draw(st.integers(1, 3))):
        at = draw(st.integers(0, len(data)))
        how = draw(st.sampled_from(["splice", "cut", "line", "replace"]))
        if how == "splice":
            data = data[:at] + draw(st.one_of(
                st.binary(max_size=12), st.sampled_from(
                    [b",", b"\n", b'"', b"\x00", b"\xff", b"[" * 3000, b"x" * 140_000,
                     b"99", b"maybe", b"-1", b"1e400", b"nan"]))) + data[at:]
        elif how == "cut":
            data = data[:at] + data[at + draw(st.integers(1, 40)):]
        elif how == "line":
            lines = data.splitlines(keepends=True)
            if lines:
                data += draw(st.sampled_from(lines))
        else:
            data = data[:at] + draw(st.binary(min_size=1, max_size=4)) + data[at + 4:]
    return data


@_study_settings(300)
@given(st.data(), st.sampled_from(["manifest.json", "results.csv"]))
def test_any_damaged_resume_file_is_resumed_or_one_refusal(tmp_path, data, name):
    """Whatever bytes a study's manifest or table hold, --resume's check gives back rows of
    the study's tasks, each once with a status, or refuses in one line naming the file; and
    it leaves the file as it was."""
    from analysis.study import StudyError, check_resume

    directory = tmp_path / "s"
    directory.mkdir(exist_ok=True)
    study = _resumable(directory)
    path = directory / name
    damaged = data.draw(damaged_bytes(path.read_bytes()))
    path.write_bytes(damaged)
    try:
        rows = check_resume(directory, study)
    except StudyError as e:
        text = str(e)
        assert "\n" not in text and len(text) < 1000, text
        assert repr(str(path)) in text or "holds another study" in text, text
    else:
        tasks = [r["task"] for r in rows]
        assert len(set(tasks)) == len(tasks) and set(tasks) <= {0, 1}
        assert all(r["status"] in ("ok", "failed") for r in rows)
    assert path.read_bytes() == damaged


@_study_settings(300)
@given(st.one_of(
    st.text(max_size=40),
    st.tuples(st.sampled_from(["tcp://", "tls://", "ucx://", "inproc://", "", "tcp:/", "TCP://"]),
              st.text(max_size=20),
              st.one_of(st.just(""), st.integers(-5, 10 ** 6).map(lambda n: f":{n}"),
                        st.text(max_size=6).map(lambda t: ":" + t))).map("".join)))
def test_any_scheduler_address_is_taken_or_one_refusal(address):
    """Any --scheduler text is a well-formed tcp:// or tls:// HOST:PORT, or one line saying
    what is expected. (The connection itself is replaced: no packet leaves the machine.)"""
    from analysis import study as sm

    with mock.patch.object(sm, "_first_message", side_effect=OSError("stand-in")) as probe:
        try:
            sm.check_scheduler(address)
        except sm.StudyError as e:
            text = str(e)
            assert "\n" not in text and len(text) < 1000, text
            assert text.startswith("--scheduler "), text
            if not probe.called:
                assert ("expected tcp://HOST:PORT or tls://HOST:PORT" in text
                        or "no TLS configuration" in text), text
        else:
            raise AssertionError(f"{address!r}: accepted with no scheduler there")
    if probe.called:
        scheme, host, port, _ = probe.call_args.args
        assert scheme in ("tcp", "tls") and host and 0 <= port <= 65535
