"""Property-based fuzzing (hypothesis) of what a user hands the tool: vehicle dictionaries and
preset files, preset names, --set, and the CLI's number options.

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

import contextlib
import io
import math
import os
import tempfile
from unittest import mock

import numpy as np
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


@fuzz_settings("numbers")
@given(option_values())
def test_any_number_option_is_taken_or_one_clean_refusal(argv):
    targets = {f"cmd_{c}": _checks_of(c) for c in
               ("forces", "simulate", "trim", "stability", "terrain", "wingbeat", "maneuver",
                "fly", "power_curve", "fit_kinematics")}
    targets.update({"cmd_sweep": _study_checks(cli.sweep_arguments),
                    "cmd_montecarlo": _study_checks(cli.montecarlo_arguments)})
    with mock.patch.multiple(cli, **targets):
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
