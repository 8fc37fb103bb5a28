"""Parameters: SI conversion of the presets, and refusal of bad values with a useful message."""

from __future__ import annotations

import math
import os
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

import vifs_sym as vs
from vifs_sym.params import SPECIES_DIR, ParameterError

BLOWFLY_TEXT = (SPECIES_DIR / "blowfly_mfi.toml").read_text()


def _edit(text: str, section: str, key: str, value: str | None) -> str:
    """The TOML text with `key` of [section] set to the literal `value` (None deletes it)."""
    out, current, done = [], None, False
    for line in text.splitlines():
        m = re.match(r"\s*\[(\w+)\]", line)
        if m:
            current = m.group(1)
        elif current == section and re.match(rf"\s*{re.escape(key)}\s*=", line):
            done = True
            if value is not None:
                out.append(f"{key} = {value}")
            continue
        out.append(line)
    assert done, f"{section}.{key} not in the blowfly file"
    return "\n".join(out) + "\n"


def _add(text: str, section: str, line: str) -> str:
    """The TOML text with `line` inserted at the top of [section]."""
    new, n = re.subn(rf"^\[{section}\]$", f"[{section}]\n{line}", text, flags=re.M)
    assert n == 1
    return new


def _load_error(tmp_path, text: str, loader=vs.Insect.from_toml) -> str:
    path = tmp_path / "user.toml"
    path.write_text(text)
    with pytest.raises(ParameterError) as e:
        loader(path)
    return str(e.value)


def test_blowfly_preset_in_si(blowfly):
    """The reference's MFI (Fig. 1, Sec. VI): 100 mg, 11 mm, 150 Hz, 10 uN m, Q = 3, in SI."""
    assert blowfly.body.mass == pytest.approx(1e-4, rel=1e-12)
    assert blowfly.wing.length == pytest.approx(0.011, rel=1e-12)
    assert blowfly.kinematics.frequency == 150.0
    assert blowfly.actuator.resonance_freq == 150.0
    assert blowfly.actuator.torque_limit == pytest.approx(1e-5, rel=1e-12)
    assert blowfly.actuator.quality_factor == 3.0
    # mm^2, mg mm^2 and deg convert by their own factors
    assert blowfly.wing.area == pytest.approx(37.8e-6, rel=1e-12)
    assert blowfly.body.inertia[0] == pytest.approx(122.5e-12, rel=1e-12)
    assert blowfly.kinematics.aoa_mid == pytest.approx(math.radians(40.0), rel=1e-12)
    assert blowfly.weight == pytest.approx(1e-4 * 9.81, rel=1e-12)


@pytest.mark.parametrize("name", vs.list_presets())
def test_every_preset_loads(name):
    """Every file in vifs_sym/species passes the validation and round-trips through to_dict."""
    ins = vs.Insect.preset(name)
    assert ins.name == name
    assert vs.Insect.load(name).body == ins.body
    again = vs.Insect.from_dict(ins.to_dict())
    for section in ("wing", "body", "actuator", "limits", "kinematics", "environment", "aero"):
        assert getattr(again, section) == getattr(ins, section), section


def test_unknown_preset_names_the_choices():
    with pytest.raises(ParameterError, match="blowfly_mfi"):
        vs.Insect.preset("no_such_fly")


def test_user_file_loads(tmp_path, blowfly):
    """A user TOML file, by from_toml or load(path), gives the same vehicle as the preset."""
    path = tmp_path / "mine.toml"
    path.write_text(_edit(BLOWFLY_TEXT, "wing", "length_mm", "11.5"))
    for ins in (vs.Insect.from_toml(path), vs.Insect.load(str(path))):
        assert ins.wing.length == pytest.approx(0.0115, rel=1e-12)
        assert ins.body == blowfly.body
    with pytest.raises(ParameterError, match="not found"):
        vs.Insect.from_toml(tmp_path / "missing.toml")


# (section, key, TOML literal, substrings the message must contain besides section.key)
BAD_VALUES = [
    ("body", "mass_mg", "-100.0", ["-100.0", "mg", "0.01", "100000"]),
    ("body", "mass_mg", "0.0", ["0.0", "mg", "0.01"]),
    ("body", "mass_mg", "nan", ["nan", "mg"]),
    ("body", "mass_mg", "inf", ["inf", "mg"]),
    ("wing", "length_mm", "-inf", ["-inf", "mm"]),
    ("environment", "wind_m_s", "[0.0, nan, 0.0]", ["nan", "m/s"]),
    ("body", "mass_mg", '"100"', ["'100'", "mg"]),
    ("body", "mass_mg", "true", ["True", "mg"]),
    ("body", "inertia_mg_mm2", "[122.5, 561.3]", ["[122.5, 561.3]", "3", "mg mm^2"]),
    ("body", "inertia_mg_mm2", "122.5", ["122.5", "3", "mg mm^2"]),
    ("body", "inertia_mg_mm2", "[122.5, true, 561.3]", ["True", "mg mm^2"]),
    ("aero", "body_velocity", "1", ["1", "true or false"]),
    ("aero", "coefficients", '"ellington1984"', ["ellington1984", "deng2003", "dickinson1999"]),
    ("kinematics", "frequency_hz", "5000.0", ["5000.0", "Hz", "2000"]),
    ("environment", "gravity_m_s2", "0.0", ["0.0", "m/s^2", "0.1"]),  # no weight to carry
]


@pytest.mark.parametrize(("section", "key", "literal", "needles"), BAD_VALUES,
                         ids=[f"{s}.{k}={v}" for s, k, v, _ in BAD_VALUES])
def test_bad_value_refused_with_field_value_and_range(tmp_path, section, key, literal, needles):
    """A bad value in a user file is refused; the message names section.key, the value and what
    was expected (unit and range, or the allowed choices)."""
    msg = _load_error(tmp_path, _edit(BLOWFLY_TEXT, section, key, literal))
    assert f"{section}.{key}" in msg
    assert "expected" in msg
    for s in needles:
        assert s in msg, (s, msg)


def test_unknown_key_refused(tmp_path):
    msg = _load_error(tmp_path, _add(BLOWFLY_TEXT, "wing", "span_mm = 22.0"))
    assert "wing.span_mm" in msg and "length_mm" in msg  # the known keys are listed


def test_missing_key_refused(tmp_path):
    msg = _load_error(tmp_path, _edit(BLOWFLY_TEXT, "wing", "r2", None))
    assert "missing" in msg and "wing.r2" in msg and "0.4" in msg and "0.8" in msg


def test_unknown_and_missing_section_refused(tmp_path):
    msg = _load_error(tmp_path, BLOWFLY_TEXT + "\n[sensors]\ngain = 1.0\n")
    assert "[sensors]" in msg and "kinematics" in msg
    no_limits = re.sub(r"^\[limits\]$", "[limitz]", BLOWFLY_TEXT, flags=re.M)
    assert "[limitz]" in _load_error(tmp_path, no_limits)


def test_invalid_toml_refused(tmp_path):
    msg = _load_error(tmp_path, BLOWFLY_TEXT.replace("mass_mg = 100.0", "mass_mg = = 100"))
    assert "user.toml" in msg and "TOML" in msg


def test_chord_max_below_mean_chord(tmp_path):
    """c_max >= A / L for any planform: 37.8 mm^2 / 11 mm = 3.44 mm, so 3.0 mm is impossible."""
    msg = _load_error(tmp_path, _edit(BLOWFLY_TEXT, "wing", "chord_max_mm", "3.0"))
    assert "wing.chord_max_mm" in msg and "3" in msg and "3.43636" in msg and "expected" in msg


def test_inertia_triangle_inequality(tmp_path):
    """Principal moments of a rigid body obey Ixx <= Iyy + Izz (and cyclic)."""
    msg = _load_error(tmp_path, _edit(BLOWFLY_TEXT, "body", "inertia_mg_mm2",
                                      "[1200.0, 561.3, 561.3]"))
    assert "body.inertia_mg_mm2" in msg and "1200" in msg and "triangle" in msg
    assert "Ixx" in msg


def test_nominal_stroke_outside_mechanical_limit(tmp_path):
    """amplitude/2 + |offset| = 49 + 45 deg exceeds stroke_max_deg = 90."""
    text = _edit(BLOWFLY_TEXT, "kinematics", "stroke_offset_deg", "45.0")
    msg = _load_error(tmp_path, text, loader=vs.Insect.load)
    assert "kinematics.stroke_amplitude_deg" in msg and "stroke_offset_deg" in msg
    assert "94" in msg and "limits.stroke_max_deg" in msg and "90" in msg


def test_replace_converts_and_validates(blowfly):
    """replace() takes the TOML unit, converts to SI, and refuses what the file loader refuses."""
    longer = blowfly.replace("wing.length_mm", 11.5)
    assert longer.wing.length == pytest.approx(0.0115, rel=1e-12)
    assert blowfly.wing.length == pytest.approx(0.011, rel=1e-12)  # the original is unchanged
    assert longer.replace("aero.coefficients", "dickinson1999").aero.coefficients == "dickinson1999"
    bad = [("body.mass_mg", -5.0, "-5.0"), ("body.mass_mg", float("nan"), "nan"),
           ("body.mass_mg", "100", "'100'"), ("body.mass_mg", True, "True"),
           ("body.inertia_mg_mm2", [1.0, 1.0], "[1.0, 1.0]"),
           ("aero.coefficients", "foo", "foo"), ("wing.chord_max_mm", 2.0, "2"),
           ("body.inertia_mg_mm2", [10.0, 1.0, 1.0], "10"),
           ("kinematics.stroke_amplitude_deg", 200.0, "100")]
    for dotted, value, shown in bad:
        with pytest.raises(ParameterError) as e:
            blowfly.replace(dotted, value)
        assert dotted in str(e.value) and shown in str(e.value) and "expected" in str(e.value)


@pytest.mark.parametrize("dotted", ["wing.span_mm", "wings.length_mm", "length_mm", "meta.name",
                                    "wing.length"])
def test_replace_refuses_unknown_keys(blowfly, dotted):
    with pytest.raises(ParameterError) as e:
        blowfly.replace(dotted, 1.0)
    assert repr(dotted) in str(e.value) and "wing.length_mm" in str(e.value)


def test_to_dict_round_trip(blowfly):
    """to_dict() is in the file's units and from_dict() of it gives the same vehicle."""
    d = blowfly.to_dict()
    assert d["body"]["mass_mg"] == pytest.approx(100.0, rel=1e-12)
    assert d["kinematics"]["stroke_amplitude_deg"] == pytest.approx(98.0, rel=1e-12)
    assert d["aero"]["body_velocity"] is True
    again = vs.Insect.from_dict(d)
    assert again.name == blowfly.name and again.description == blowfly.description
    for section in ("wing", "body", "actuator", "limits", "kinematics", "environment", "aero"):
        assert getattr(again, section) == getattr(blowfly, section), section
    # a second round trip is the identity on the dictionary too
    assert vs.Insect.from_dict(again.to_dict()).to_dict() == again.to_dict()


def test_unreadable_or_misshapen_files_are_parameter_errors(tmp_path):
    """What a user can get wrong about the file itself is a ParameterError with one message
    (the CLI's exit 2), never an OSError or a stray exception from inside the loader."""
    with pytest.raises(ParameterError, match="is a directory, not a regular file"):
        vs.Insect.from_toml(tmp_path)
    with pytest.raises(ParameterError, match="empty name"):
        vs.Insect.load("  ")
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00[wing]")
    with pytest.raises(ParameterError, match="not UTF-8"):
        vs.Insect.from_toml(binary)
    assert "meta = 3" in _load_error(tmp_path, "meta = 3\n" + BLOWFLY_TEXT.replace(
        "[meta]", "[meta_unused]"))
    no_table = re.sub(r"^\[limits\]$", "", BLOWFLY_TEXT, flags=re.M)
    no_table = re.sub(r"^(stroke_max_deg|rotation_max_deg) = .*$", "", no_table, flags=re.M)
    msg = _load_error(tmp_path, "limits = 3\n" + no_table)
    assert "limits = 3" in msg and "[limits]" in msg


def test_unrealisable_thorax_refused_by_every_loader(tmp_path, blowfly):
    """The preset documents that Q = 3 in air caps the blowfly's stroke reach at 136 deg: a
    file, a dictionary and replace() with 137 deg are all refused, naming the origin and the
    two fields; 135 deg loads."""
    text = _edit(BLOWFLY_TEXT, "actuator", "stroke_reach_deg", "137.0")
    msgs = [_load_error(tmp_path, text), _load_error(tmp_path, text, loader=vs.Insect.load)]
    with pytest.raises(ParameterError) as e:
        vs.Insect.from_dict(tomllib.loads(text), where="my dict")
    msgs.append(str(e.value))
    assert msgs[0].startswith("user.toml: ") and msgs[2].startswith("my dict: ")
    for msg in msgs:
        assert "actuator.quality_factor = 3" in msg and "stroke_reach_deg = 137" in msg
    path = tmp_path / "ok.toml"
    path.write_text(_edit(BLOWFLY_TEXT, "actuator", "stroke_reach_deg", "135.0"))
    assert vs.Insect.from_toml(path).actuator.stroke_reach == pytest.approx(math.radians(135))


@pytest.mark.parametrize(("section", "key", "literal", "needles"), BAD_VALUES,
                         ids=[f"{s}.{k}={v}" for s, k, v, _ in BAD_VALUES])
def test_parameter_error_carries_the_field(tmp_path, section, key, literal, needles):
    """The field is an attribute of the error as well as in its text (for a program that
    catches it)."""
    path = tmp_path / "user.toml"
    path.write_text(_edit(BLOWFLY_TEXT, section, key, literal))
    with pytest.raises(ParameterError) as e:
        vs.Insect.from_toml(path)
    assert e.value.field == f"{section}.{key}"


def test_a_400_digit_number_is_out_of_range_not_an_overflow(tmp_path, blowfly):
    """TOML has integers of any length; float() of one with 400 digits overflows. It is a value
    out of range, named with its field, and the message stays short."""
    big = "1" * 400
    msg = _load_error(tmp_path, _edit(BLOWFLY_TEXT, "wing", "length_mm", big))
    assert "wing.length_mm" in msg and "out of range" in msg and "400 characters" in msg
    assert len(msg) < 300
    with pytest.raises(ParameterError, match="out of range") as e:
        blowfly.replace("body.inertia_mg_mm2", [1.0, int(big), 1.0])
    assert e.value.field == "body.inertia_mg_mm2"


def test_deeply_nested_toml_and_misshapen_meta_are_parameter_errors(tmp_path):
    """A list nested thousands deep (tomllib recurses per level) and a meta that is no
    section, or whose name is no string, are refused like any bad file."""
    nested = "x = " + "[" * 5000 + "]" * 5000 + "\n" + BLOWFLY_TEXT
    path = tmp_path / "nested.toml"
    path.write_text(nested)
    with pytest.raises(ParameterError, match="nested too deeply") as e:
        vs.Insect.from_toml(path)
    assert e.value.field == "species" and "nested.toml" in str(e.value)
    body = BLOWFLY_TEXT[BLOWFLY_TEXT.index("[wing]"):]
    for meta, field in (("meta = 5", "meta"), ("meta = [1, 2]", "meta"),
                        ('meta = {name = 5}', "meta.name"),
                        ('meta = {description = ["a"]}', "meta.description")):
        path.write_text(meta + "\n" + body)
        with pytest.raises(ParameterError) as e:
            vs.Insect.from_toml(path)
        assert e.value.field == field and field in str(e.value), str(e.value)


def test_only_regular_files_of_sane_size_are_read(tmp_path):
    """A directory, a FIFO (reading one waits for a writer forever), a device (/dev/zero never
    ends), a symlink loop, a file over 1 MiB and a binary file are each refused before or
    instead of being read, by a ParameterError whose field is "species" and whose text names
    the file and what it is."""
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    loop = tmp_path / "loop.toml"
    os.symlink(tmp_path / "loop2.toml", loop)
    os.symlink(loop, tmp_path / "loop2.toml")
    large = tmp_path / "large.toml"
    with open(large, "wb") as f:
        f.truncate(2 << 20)  # sparse: 2 MiB of nothing on disk
    binary = tmp_path / "binary.toml"
    binary.write_bytes(BLOWFLY_TEXT.encode()[:100] + bytes(range(128, 256)))
    cases = [(tmp_path, "is a directory"), (fifo, "is a FIFO"),
             (loop, "symbolic links"), (large, "larger than a preset file can be"),
             (binary, "is not UTF-8 text (byte 0x80 at offset 100")]
    if os.path.exists("/dev/zero"):
        cases.append((Path("/dev/zero"), "is a character device"))
    if os.path.exists("/proc/self/mem"):
        cases.append((Path("/proc/self/mem"), "cannot be read"))
    for path, what in cases:
        for loader in (vs.Insect.from_toml, vs.Insect.load):
            with pytest.raises(ParameterError) as e:
                loader(path)
            assert e.value.field == "species", path
            assert str(path) in str(e.value) and what in str(e.value), str(e.value)


def test_preset_names_are_names_not_paths(tmp_path):
    """preset() takes one of list_presets() and nothing else: "../../x" does not read a TOML
    file outside species/, even where one exists there. load() of a path reads the file."""
    outside = tmp_path / "planted.toml"
    outside.write_text(BLOWFLY_TEXT.replace('name = "blowfly_mfi"', 'name = "planted"'))
    relative = os.path.relpath(outside.with_suffix(""), SPECIES_DIR)
    assert (SPECIES_DIR / f"{relative}.toml").resolve() == outside.resolve()  # it would resolve
    for name in (relative, "../species/blowfly_mfi", "blowfly_mfi.toml", str(outside), "",
                 5, None):
        with pytest.raises(ParameterError, match="no preset named") as e:
            vs.Insect.preset(name)
        assert e.value.field == "species"
    assert vs.Insect.load(str(outside)).name == "planted"  # as a path it is the user's file


def test_replace_takes_numpy_numbers_and_speaks_python(blowfly):
    """replace() from Python takes NumPy scalars and arrays as the numbers they are, and its
    refusals name the parameter without the CLI's --set."""
    assert blowfly.replace("wing.length_mm", np.int64(11)).wing.length == pytest.approx(0.011)
    assert blowfly.replace("wing.length_mm", np.float32(11.25)).wing.length == pytest.approx(
        0.01125)
    wind = blowfly.replace("environment.wind_m_s", np.array([0.5, 0.0, 0.0])).environment.wind
    assert wind == (0.5, 0.0, 0.0)
    again = blowfly.replace("wing.length_mm", np.int64(11)).replace("wing.r2", 0.61)
    assert again.wing.length == pytest.approx(0.011)  # the raw copy holds plain numbers
    for dotted, value in (("wing.lenght_mm", 1.0), ("body.mass_mg", np.float64("nan")),
                          ("body.mass_mg", np.bool_(True)), ("environment.wind_m_s", np.ones(2))):
        with pytest.raises(ParameterError) as e:
            blowfly.replace(dotted, value)
        assert "--set" not in str(e.value) and dotted in str(e.value), str(e.value)
        assert e.value.field == dotted
