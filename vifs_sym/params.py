"""Vehicle parameters: dataclasses, TOML presets and their validation.

Inside the code every quantity is SI (kg, m, s, rad, N, N m). Preset files use the units that
people quote for insects (mg, mm, deg, Hz, uN m); the unit is part of each TOML key
(`length_mm`, `mass_mg`) and is converted here, at the boundary, and nowhere else.

Every TOML key is declared once in `_SCHEMA` with its unit, its SI scale factor and a plausible
range, so that a bad value is refused with one message naming the field, the value and what was
expected, and `Insect.replace("wing.length_mm", 12)` (the CLI's `--set`) goes through the same
check.

The thorax's second-order design (`thorax_design`: stiffness, inertia and damping of each axis
from f0, Q, the torque limit and the reaches) is computed here rather than in actuator.py,
because loading a vehicle refuses a thorax that cannot exist, and actuator.py, which turns the
design into the model's matrices, imports this module (so this one cannot import it back).
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
import os
import re
import stat
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from .aero import lift_drag_coefficients

SPECIES_DIR = Path(__file__).parent / "species"

DEG = math.pi / 180.0


class ParameterError(ValueError):
    """A parameter value or preset file is unusable; the message names the field.

    `field`: what was wrong, as the TOML names it ("wing.length_mm", "meta", "[limits]"), or
    "species" for the file or preset name itself; None where no single field is to blame."""

    def __init__(self, message: str, field: str | None = None):
        super().__init__(message)
        self.field = field


# A preset file is a few kilobytes, a replay file one, a maneuver plan of 10 wingbeats 22 kB;
# anything past this is not one (and /dev/zero, or a file that grows as it is read, must not
# be read until memory runs out).
MAX_FILE_BYTES = 1 << 20


def shown(value, limit: int = 40) -> str:
    """repr(value), cut where it is long (a 400-digit number, a deeply nested list) so that a
    message stays one readable line."""
    try:
        text = repr(value)
    except (RecursionError, ValueError):  # nested too deeply; an int of > 4300 digits
        text = f"<{type(value).__name__}>"
    if len(text) <= limit:
        return text
    return f"{text[:limit - 3]}... ({len(text)} characters)"


@dataclass(frozen=True)
class Field:
    """One TOML key: section, key (with unit suffix), code attribute, SI scale, range."""

    section: str
    key: str
    attr: str
    unit: str
    scale: float
    lo: float
    hi: float
    size: int = 1  # number of components (3 for vectors)
    kind: str = "float"  # float | bool | choice
    choices: tuple[str, ...] = ()
    # the value (in the file's units) of a key a preset may leave out; None: the key is required
    default: object = None


def _f(section, key, attr, unit, scale, lo, hi, size=1, default=None):
    return Field(section, key, attr, unit, scale, lo, hi, size, default=default)


_MG, _MM, _UNM = 1e-6, 1e-3, 1e-6
_SCHEMA: tuple[Field, ...] = (
    # wing: one wing; both wings are mirror images
    _f("wing", "length_mm", "length", "mm", _MM, 0.3, 200.0),
    _f("wing", "area_mm2", "area", "mm^2", _MM**2, 0.05, 2.0e4),
    _f("wing", "chord_max_mm", "chord_max", "mm", _MM, 0.05, 100.0),
    _f("wing", "r2", "r2", "1 (fraction of wing length)", 1.0, 0.4, 0.8),
    _f("wing", "c_hat", "c_hat", "1 (fraction of max chord)", 1.0, 0.3, 1.0),
    _f("wing", "x0", "x0", "1 (fraction of chord from the leading edge)", 1.0, 0.0, 0.75),
    _f("wing", "root_offset_mm", "root_offset", "mm", _MM, 0.0, 50.0),
    # body
    _f("body", "mass_mg", "mass", "mg", _MG, 0.01, 1.0e5),
    _f("body", "inertia_mg_mm2", "inertia", "mg mm^2", _MG * _MM**2, 1e-6, 1e9, 3),
    _f("body", "damping_N_s_per_m", "damping", "N s/m", 1.0, 0.0, 1.0, 1),
    _f("body", "rotational_damping_N_m_s", "rotational_damping", "N m s", 1.0, 0.0, 1e-3),
    _f("body", "hinge_offset_mm", "hinge_offset", "mm", _MM, -50.0, 50.0, 3),
    _f("body", "stroke_plane_angle_deg", "stroke_plane_angle", "deg", DEG, -90.0, 90.0),
    # actuator (one thorax per wing)
    _f("actuator", "resonance_hz", "resonance_freq", "Hz", 1.0, 1.0, 2000.0),
    _f("actuator", "quality_factor", "quality_factor", "1 (peak / static gain)", 1.0, 1.01, 100.0),
    _f("actuator", "torque_limit_uNm", "torque_limit", "uN m", _UNM, 1e-3, 1e6),
    _f("actuator", "stroke_reach_deg", "stroke_reach", "deg (peak to peak)", DEG, 10.0, 360.0),
    _f("actuator", "rotation_reach_deg", "rotation_reach", "deg (peak to peak)", DEG, 10.0, 360.0),
    _f("actuator", "coupling", "coupling", "1 (|G12|/|G11|)", 1.0, 0.0, 0.5),
    # mechanical limits of the wing motion
    _f("limits", "stroke_max_deg", "stroke_max", "deg (|stroke angle|)", DEG, 10.0, 180.0),
    _f("limits", "rotation_max_deg", "rotation_max", "deg (|rotation angle|)", DEG, 10.0, 180.0),
    # nominal wing kinematics (both wings; see kinematics.py for the meaning of each)
    _f("kinematics", "frequency_hz", "frequency", "Hz", 1.0, 1.0, 2000.0),
    _f("kinematics", "stroke_amplitude_deg", "stroke_amplitude", "deg (peak to peak)", DEG,
       0.0, 300.0),
    _f("kinematics", "stroke_offset_deg", "stroke_offset", "deg", DEG, -90.0, 90.0),
    _f("kinematics", "stroke_shape", "stroke_shape", "1 (0 sine .. <1 triangle)", 1.0, 0.0, 0.99),
    _f("kinematics", "aoa_mid_deg", "aoa_mid", "deg", DEG, 0.0, 90.0),
    _f("kinematics", "rotation_shape", "rotation_shape", "1 (0 sine .. large square)", 1.0,
       0.0, 20.0),
    _f("kinematics", "rotation_phase_deg", "rotation_phase", "deg (+ advanced)", DEG,
       -90.0, 90.0),
    # optional: a preset without them has none (the two-angle wingbeat)
    _f("kinematics", "rotation_offset_deg", "rotation_offset",
       "deg (+ leading edge forward: lower downstroke angle of attack)", DEG, -90.0, 90.0,
       default=0.0),
    _f("kinematics", "deviation_amplitude_deg", "deviation_amplitude", "deg (tip above the "
       "stroke plane)", DEG, 0.0, 90.0, default=0.0),
    _f("kinematics", "deviation_phase_deg", "deviation_phase", "deg", DEG, -180.0, 180.0,
       default=0.0),
    _f("kinematics", "deviation_offset_deg", "deviation_offset", "deg (mean deviation, tip "
       "above the stroke plane)", DEG, -90.0, 90.0, default=0.0),
    Field("kinematics", "deviation_path", "deviation_path", "", 1.0, 0, 0, 1, "choice",
          ("oval", "figure-eight"), default="figure-eight"),
    # environment
    _f("environment", "air_density_kg_m3", "air_density", "kg/m^3", 1.0, 0.05, 5.0),
    # every study is relative to the weight (hover, lift / weight): no weight, nothing to study;
    # 0.1 m/s^2 is below the surface gravity of any body with air to fly in
    _f("environment", "gravity_m_s2", "gravity", "m/s^2", 1.0, 0.1, 30.0),
    _f("environment", "wind_m_s", "wind", "m/s (inertial x, y, z)", 1.0, -50.0, 50.0, 3),
    # aerodynamic model options
    Field("aero", "coefficients", "coefficients", "", 1.0, 0, 0, 1, "choice",
          ("deng2003", "dickinson1999")),
    Field("aero", "body_velocity", "body_velocity", "", 1.0, 0, 0, 1, "bool"),
    Field("aero", "body_rotation", "body_rotation", "", 1.0, 0, 0, 1, "bool"),
    _f("aero", "smoothing_speed_m_s", "smoothing_speed", "m/s", 1.0, 1e-6, 1.0),
)

_SECTIONS = ("wing", "body", "actuator", "limits", "kinematics", "environment", "aero")
_BY_KEY = {(f.section, f.key): f for f in _SCHEMA}


@dataclass(frozen=True)
class Wing:
    """Planform of one wing (SI). Both wings are mirror images.

    r2 is the nondimensional radius of the second moment of area, r2^2 = int c r^2 dr / (L^2 A);
    c_hat the normalised rotational chord, int c^2 r dr / (r2 L A c_max) (reference Eq. 6-9);
    x0 the chordwise position of the rotation axis from the leading edge, as a fraction of chord.
    """

    length: float
    area: float
    chord_max: float
    r2: float
    c_hat: float
    x0: float
    root_offset: float

    @property
    def chord_mean(self) -> float:
        return self.area / self.length


@dataclass(frozen=True)
class Body:
    """Rigid body (SI). inertia: principal moments (Ixx, Iyy, Izz) about the centre of mass in
    the body frame (x tail->head, y right->left hinge, z ventral->dorsal). hinge_offset: the
    stroke-plane origin (midpoint of the wing hinges) seen from the centre of mass, body frame.
    stroke_plane_angle: the stroke-plane frame is the body frame rotated by Ry(angle), i.e. tilted
    nose-down relative to the body, so a body pitched nose-up by the angle (the hovering body angle
    of an insect) has a horizontal stroke plane."""

    mass: float
    inertia: tuple[float, float, float]
    damping: float
    rotational_damping: float
    hinge_offset: tuple[float, float, float]
    stroke_plane_angle: float


@dataclass(frozen=True)
class Actuator:
    """Thorax of one wing, in design quantities; actuator.py derives M0, B0, K0, T0 from them."""

    resonance_freq: float  # Hz, where |G_ii| peaks
    quality_factor: float  # |G_ii(j w0)| / |G_ii(0)|
    torque_limit: float  # N m, |u| bound
    stroke_reach: float  # rad peak-to-peak stroke that the limit reaches at resonance
    rotation_reach: float  # rad peak-to-peak rotation that the limit reaches at resonance
    coupling: float  # |G12| / |G11| = |G21| / |G22|


@dataclass(frozen=True)
class Limits:
    stroke_max: float
    rotation_max: float


@dataclass(frozen=True)
class Kinematics:
    """Nominal wing kinematics, the same for both wings (see kinematics.py)."""

    frequency: float
    stroke_amplitude: float
    stroke_offset: float
    stroke_shape: float
    aoa_mid: float
    rotation_shape: float
    rotation_phase: float
    rotation_offset: float
    deviation_amplitude: float
    deviation_phase: float
    deviation_offset: float
    deviation_path: str


@dataclass(frozen=True)
class Environment:
    air_density: float
    gravity: float
    wind: tuple[float, float, float]


@dataclass(frozen=True)
class AeroOptions:
    """coefficients: 'deng2003' (reference Eq. 2) or 'dickinson1999' (robofly fits).
    body_velocity: add the body's velocity to the wing's (reference Eq. 10).
    body_rotation: also add w_b x r_cp (gives the flapping counter-torque).
    smoothing_speed: eps in |U| = sqrt(U.U + eps^2), keeps forces smooth at stroke reversal."""

    coefficients: str
    body_velocity: bool
    body_rotation: bool
    smoothing_speed: float


_CLASSES = {
    "wing": Wing, "body": Body, "actuator": Actuator, "limits": Limits,
    "kinematics": Kinematics, "environment": Environment, "aero": AeroOptions,
}


@dataclass(frozen=True)
class Insect:
    """A vehicle: everything the model needs, in SI. Build with `Insect.preset(name)` or
    `Insect.from_toml(path)`; change with `replace("section.key_unit", value)`."""

    name: str
    description: str
    wing: Wing
    body: Body
    actuator: Actuator
    limits: Limits
    kinematics: Kinematics
    environment: Environment
    aero: AeroOptions
    source: str = ""  # the file it came from
    raw: dict = dataclasses.field(default_factory=dict, repr=False, compare=False)

    @property
    def weight(self) -> float:
        return self.body.mass * self.environment.gravity

    @staticmethod
    def preset(name: str) -> Insect:
        """One of list_presets(), by its name (a name, never a path: "../x" is refused)."""
        presets = list_presets()
        if not isinstance(name, str) or name not in presets:
            raise ParameterError(
                f"species: no preset named {shown(name)}; expected one of {', '.join(presets)}",
                field="species")
        return Insect.from_toml(SPECIES_DIR / f"{name}.toml")

    @staticmethod
    def load(name_or_path: str | Path) -> Insect:
        """A preset name, or the path of a TOML file of the same form."""
        if not str(name_or_path).strip():
            raise ParameterError("species: empty name; expected a preset name "
                                 f"({', '.join(list_presets())}) or a TOML file",
                                 field="species")
        p = Path(name_or_path)
        # lexists: a symlink loop or a dangling link is a file the user named, not a preset
        if p.suffix == ".toml" or os.path.lexists(p) or os.sep in str(name_or_path):
            return Insect.from_toml(p)
        return Insect.preset(str(name_or_path))

    @staticmethod
    def from_toml(path: str | Path) -> Insect:
        """The vehicle of a TOML file. Every way the file can be unusable (not a regular file,
        too large, not UTF-8, not TOML, a bad value) is a ParameterError naming the file and
        the field."""
        path = Path(path)
        return Insect.from_dict(read_toml(path), source=str(path))

    @staticmethod
    def from_dict(data: dict, source: str = "", where: str | None = None) -> Insect:
        """where: how error messages name the origin (default: the file name)."""
        if where is None:
            where = Path(source).name if source else "preset"
        if not isinstance(data, dict):
            raise ParameterError(f"{where}: {shown(data)}; expected a dictionary of sections "
                                 "(what a TOML file holds)", field=None)
        meta = data.get("meta", {})
        if not isinstance(meta, dict):
            raise ParameterError(f"{where}: meta = {shown(meta)}; expected a section [meta] "
                                 "with name and description", field="meta")
        for key in ("name", "description"):
            if key in meta and not isinstance(meta[key], str):
                raise ParameterError(f"{where}: meta.{key} = {shown(meta[key])}; expected a "
                                     "string", field=f"meta.{key}")
        for section in data:
            if section != "meta" and section not in _SECTIONS:
                raise ParameterError(
                    f"{where}: unknown section [{_bare(section)}]; expected one of "
                    f"{', '.join(('meta',) + _SECTIONS)}", field=str(section)
                )
        parts = {}
        for section in _SECTIONS:
            table = data.get(section)
            if table is None:
                raise ParameterError(f"{where}: missing section [{section}]", field=section)
            if not isinstance(table, dict):
                raise ParameterError(f"{where}: {section} = {shown(table)}; expected a section "
                                     f"[{section}] of keys", field=section)
            fields = [f for f in _SCHEMA if f.section == section]
            known = {f.key for f in fields}
            for key in table:
                if key not in known:
                    raise ParameterError(
                        f"{where}: unknown key {section}.{_bare(key)}; expected one of "
                        f"{', '.join(sorted(known))}", field=f"{section}.{key}"
                    )
            values = {}
            for f in fields:
                if f.key not in table and f.default is None:
                    raise ParameterError(f"{where}: missing {section}.{f.key} ({_expected(f)})",
                                         field=f"{section}.{f.key}")
                values[f.attr] = _convert(f, table.get(f.key, f.default), where)
            parts[section] = _CLASSES[section](**values)
        insect = Insect(
            name=str(meta.get("name", Path(source).stem if source else "custom")),
            description=str(meta.get("description", "")),
            source=source,
            raw=data,
            **parts,
        )
        _check_consistency(insect, where)
        return insect

    def replace(self, dotted: str, value) -> Insect:
        """A copy with one TOML key changed, e.g. replace('wing.length_mm', 12.0). value may be
        any real number (NumPy's included), a list, tuple or array of 3 for a vector."""
        return self.replace_many([(dotted, value)], where=f"{self.name} with {dotted}")

    def replace_many(self, changes, where: str | None = None) -> Insect:
        """A copy with several TOML keys changed at once, [(dotted, value), ...], validated
        together (so that related keys, such as a stroke amplitude and the stroke limit, can
        change together); `where` names the change in an error. No changes: self."""
        changes = list(changes)
        if not changes:
            return self
        data = {s: dict(t) if isinstance(t, dict) else t for s, t in self.raw.items()}
        for dotted, value in changes:
            section, _, key = str(dotted).partition(".")
            if (section, key) not in _BY_KEY:
                keys = ", ".join(f"{f.section}.{f.key}" for f in _SCHEMA)
                raise ParameterError(f"unknown parameter {shown(dotted)}; expected one of "
                                     f"{keys}", field=str(dotted))
            data.setdefault(section, {})[key] = _plain(value)
        return Insect.from_dict(data, source=self.source,
                                where=where or f"{self.name} with changes")

    def to_dict(self) -> dict:
        """The vehicle in the preset's own units (what a TOML file would hold)."""
        out = {"meta": {"name": self.name, "description": self.description}}
        for f in _SCHEMA:
            v = getattr(getattr(self, f.section), f.attr)
            if f.kind == "float":
                v = [x / f.scale for x in v] if f.size > 1 else v / f.scale
            out.setdefault(f.section, {})[f.key] = v
        return out


def list_presets() -> list[str]:
    return sorted(p.stem for p in SPECIES_DIR.glob("*.toml"))


def read_toml(path: Path, label: str = "species") -> dict:
    """The table of a TOML input file (a species preset, or the one `label` names), read as
    _read_text reads it; anything that is not TOML is a ParameterError naming the file."""
    text = _read_text(path, label)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ParameterError(f"{label}: {path.name}: not valid TOML: {e}",
                             field=label) from None
    except RecursionError:  # tomllib recurses once per level of nesting
        raise ParameterError(f"{label}: {path.name}: not usable: nested too deeply for "
                             "TOML's parser; expected a file of sections and keys",
                             field=label) from None
    except ValueError:  # an integer of more digits than Python converts (sys.int_info)
        field, digits = _long_integer(text)
        raise ParameterError(f"{label}: {path.name}: {field} is an integer of {digits} "
                             f"digits; expected a number (an integer of at most "
                             f"{sys.get_int_max_str_digits()} digits)", field=field) from None


def _long_integer(text: str) -> tuple[str, int]:
    """Where a TOML text holds an integer of more digits than Python converts, which
    tomllib's ValueError does not say (the section.key of its line, else the line), and its
    digits."""
    limit = sys.get_int_max_str_digits()
    section = ""
    for n, line in enumerate(text.splitlines(), 1):
        head = re.match(r"\s*\[+\s*([^\]]+?)\s*\]", line)
        if head:
            section = head.group(1) + "."
        digits = max((len(run.replace("_", "")) for run in re.findall(r"[0-9_]+", line)),
                     default=0)
        if digits > limit:
            key = line.partition("=")[0].strip() if "=" in line else ""
            return (f"{section}{key}" if key else f"line {n}"), digits
    return "a number", limit + 1


class _LongInteger(str):
    """The digits of a JSON integer longer than Python converts (sys.get_int_max_str_digits),
    kept as text so that the check of the key holding it refuses it by name."""

    def __repr__(self) -> str:
        return f"<an integer of {len(self.lstrip('-'))} digits>"


def read_json(path: Path, label: str, expected: str = "a JSON file"):
    """What a JSON input file holds (a replay, a maneuver plan; `label` names it in the
    errors), read as _read_text reads it. Not JSON, nested past Python's recursion limit: a
    ParameterError naming the file. An integer of more digits than Python converts is a
    _LongInteger, which is no number."""
    text = _read_text(path, label, expected, kind="an input file")
    limit = sys.get_int_max_str_digits()

    def integer(digits: str):
        return int(digits) if not limit or len(digits.lstrip("-")) <= limit else \
            _LongInteger(digits)

    try:
        return json.loads(text, parse_int=integer)
    except json.JSONDecodeError as e:
        raise ParameterError(f"{label}: {shown(str(path), 300)} cannot be read as JSON ({e}); "
                             f"expected {expected}", field=label) from None
    except RecursionError:
        raise ParameterError(f"{label}: {shown(str(path), 300)} is nested too deeply to be "
                             f"read; expected {expected}", field=label) from None


def _read_text(path: Path, label: str = "species", expected: str = "a TOML file",
               kind: str = "a preset file") -> str:
    """The text of a species file (or another input file: `label` names it in the errors,
    `expected` says what it should be, `kind` what is too large), read only if it is a
    regular file of at most MAX_FILE_BYTES: a directory, a FIFO (which would wait for a writer
    forever), a device (/dev/zero never ends) or a socket is refused before it is opened."""
    name = str(path)

    def refuse(what: str):
        return ParameterError(f"{label}: {shown(name, 300)} {what}; expected {expected}",
                              field=label)

    if "\0" in name:  # the OS cannot even be asked about such a name
        raise refuse("is not a usable path (it holds a NUL character)")
    try:
        st = os.stat(path)  # follows symlinks; a loop is ELOOP
    except FileNotFoundError:
        raise ParameterError(f"{label}: file {shown(name, 300)} not found", field=label) \
            from None
    except OSError as e:
        raise refuse(f"cannot be read ({e.strerror or e})") from None
    kinds = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"),
             (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
             (stat.S_ISSOCK, "a socket"))
    for test, what in kinds:
        if test(st.st_mode):
            raise refuse(f"is {what}, not a regular file")
    if not stat.S_ISREG(st.st_mode):
        raise refuse("is not a regular file")
    if st.st_size > MAX_FILE_BYTES:
        raise refuse(f"is {st.st_size} bytes, larger than {kind} can be "
                     f"({MAX_FILE_BYTES} bytes)")
    try:
        # O_NONBLOCK: should the path have become a FIFO since the stat, open does not wait
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as e:
        raise refuse(f"cannot be read ({e.strerror or e})") from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise refuse("is not a regular file")
        chunks, size = [], 0
        while size <= MAX_FILE_BYTES:  # files of /proc report size 0: count what is read
            chunk = os.read(fd, 65536)
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as e:
        raise refuse(f"cannot be read ({e.strerror or e})") from None
    finally:
        os.close(fd)
    if size > MAX_FILE_BYTES:
        raise refuse(f"is larger than {kind} can be ({MAX_FILE_BYTES} bytes)")
    raw = b"".join(chunks)
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise refuse(f"is not UTF-8 text (byte 0x{raw[e.start]:02x} at offset {e.start}, "
                     "a binary file?)") from None


def _bare(name) -> str:
    """A section or key name as a message shows it: a string without its quotes, cut."""
    text = shown(name)
    return text[1:-1] if isinstance(name, str) and text.endswith("'") else text


def _plain(value):
    """NumPy scalars and arrays as the Python numbers and lists that a TOML file holds (one
    level deep: a vector is a flat list, and a list nested thousands deep is left to be
    refused as it is)."""
    def scalar(v):
        if isinstance(v, bool | str) or type(v).__module__ != "numpy":
            return v
        return v.tolist() if callable(getattr(v, "tolist", None)) else v

    value = scalar(value)
    if isinstance(value, list | tuple):
        return [scalar(v) for v in value]
    return value


def schema() -> tuple[Field, ...]:
    return _SCHEMA


def _expected(f: Field) -> str:
    if f.kind == "bool":
        return "expected true or false"
    if f.kind == "choice":
        return f"expected one of {', '.join(f.choices)}"
    what = "a list of 3 numbers" if f.size == 3 else "a number"
    return f"expected {what} in {f.unit} between {f.lo:g} and {f.hi:g}"


def _convert(f: Field, value, where: str):
    dotted = f"{f.section}.{f.key}"
    name = f"{where}: {dotted} = {shown(_plain(value))}"

    def refuse(what: str):
        return ParameterError(f"{name} {what}; {_expected(f)}", field=dotted)

    if f.kind == "bool":
        if not isinstance(value, bool):
            raise refuse("is not usable")
        return value
    if f.kind == "choice":
        if not isinstance(value, str) or value not in f.choices:
            raise refuse("is not usable")
        return value
    value = _plain(value)
    items = value if f.size > 1 else [value]
    if f.size > 1 and (not isinstance(value, list | tuple) or len(value) != f.size):
        raise refuse("is not usable")
    out = []
    for x in items:
        if isinstance(x, bool) or not isinstance(x, numbers.Real):
            raise refuse("is not a number")
        try:  # an integer of 400 digits has no float
            x = float(x)
        except OverflowError:
            raise refuse("is out of range") from None
        if not math.isfinite(x) or not (f.lo <= x <= f.hi):
            raise refuse("is out of range")
        out.append(x * f.scale)
    return tuple(out) if f.size > 1 else out[0]


def _check_consistency(ins: Insect, where: str) -> None:
    """Relations between fields that no single range can express."""
    w = ins.wing
    if w.chord_max < w.chord_mean:
        raise ParameterError(
            f"{where}: wing.chord_max_mm = {w.chord_max / _MM:g} is below the mean chord "
            f"area/length = {w.chord_mean / _MM:g} mm; expected chord_max_mm >= area_mm2/length_mm",
            field="wing.chord_max_mm")
    if w.chord_max > w.length:
        raise ParameterError(
            f"{where}: wing.chord_max_mm = {w.chord_max / _MM:g} exceeds the wing length "
            f"{w.length / _MM:g} mm; expected a wing longer than it is wide",
            field="wing.chord_max_mm")
    Ixx, Iyy, Izz = ins.body.inertia
    for a, b, c, n in ((Ixx, Iyy, Izz, "Ixx"), (Iyy, Izz, Ixx, "Iyy"), (Izz, Ixx, Iyy, "Izz")):
        if a > b + c:
            raise ParameterError(
                f"{where}: body.inertia_mg_mm2 = {[i / (_MG * _MM**2) for i in ins.body.inertia]}"
                f" violates the triangle inequality ({n} > sum of the other two); expected "
                "principal moments of a real rigid body", field="body.inertia_mg_mm2")
    k = ins.kinematics
    if k.stroke_amplitude / 2 + abs(k.stroke_offset) > ins.limits.stroke_max:
        raise ParameterError(
            f"{where}: kinematics.stroke_amplitude_deg/2 + |stroke_offset_deg| = "
            f"{(k.stroke_amplitude / 2 + abs(k.stroke_offset)) / DEG:g} exceeds "
            f"limits.stroke_max_deg = {ins.limits.stroke_max / DEG:g}; expected a nominal stroke "
            "inside the mechanical range", field="kinematics.stroke_amplitude_deg")
    if math.pi / 2 - k.aoa_mid + abs(k.rotation_offset) > ins.limits.rotation_max + 1e-12:
        raise ParameterError(
            f"{where}: 90 - kinematics.aoa_mid_deg + |rotation_offset_deg| = "
            f"{(math.pi / 2 - k.aoa_mid + abs(k.rotation_offset)) / DEG:g} exceeds "
            f"limits.rotation_max_deg = {ins.limits.rotation_max / DEG:g}; expected a nominal "
            "rotation inside the mechanical range", field="kinematics.rotation_offset_deg")
    try:
        require_realisable_thorax(ins)
    except ParameterError as e:
        raise ParameterError(f"{where}: {e}", field=e.field) from None


# ----------------------------------------------------------------------------------------------
# The thorax of one wing as a second-order system per axis (derivation: actuator.py, steps 1-3)


@dataclass(frozen=True)
class ThoraxDesign:
    """Each axis i (stroke, rotation) as G_ii(s) = 1 / (J_i s^2 + b_i s + k_i), SI. damping is
    all the damping that Q allows in air; aero_damping is the part of the stroke axis's that the
    quasi-steady drag moment stands for (its describing function at the stroke reach and f0)."""

    zeta: float
    natural_frequency: float  # rad/s
    stiffness: tuple[float, float]  # k_i, N m / rad
    inertia: tuple[float, float]  # J_i, kg m^2
    damping: tuple[float, float]  # b_i, N m s
    aero_damping: float  # N m s


def damping_for_peak(Q: float) -> tuple[float, float]:
    """(zeta, w_n / w_peak) of a second-order system whose peak is Q times its static gain."""
    if Q <= 1.0:
        raise ParameterError(f"actuator.quality_factor = {Q} has no resonant peak; expected > 1",
                             field="actuator.quality_factor")
    zeta = math.sqrt((1.0 - math.sqrt(1.0 - 1.0 / Q**2)) / 2.0)
    return zeta, 1.0 / math.sqrt(1.0 - 2.0 * zeta**2)


def thorax_design(ins: Insect) -> ThoraxDesign:
    """Steps 1-3 of actuator.py: the peak of |G_ii| at f0 is Q times its static gain, the torque
    limit drives each axis through its reach at resonance, and the drag moment's describing
    function at the stroke reach is the aerodynamic share of the stroke axis's damping."""
    act, wing = ins.actuator, ins.wing
    Q, u_max = act.quality_factor, act.torque_limit
    w0 = 2 * math.pi * act.resonance_freq
    zeta, ratio = damping_for_peak(Q)
    wn = w0 * ratio
    k = [2 * Q * u_max / act.stroke_reach, 2 * Q * u_max / act.rotation_reach]
    J = [ki / wn**2 for ki in k]
    b = [2 * zeta * wn * Ji for Ji in J]
    _, c_d = lift_drag_coefficients(ca.DM(ins.kinematics.aoa_mid), ins.aero.coefficients)
    k_a = 0.5 * ins.environment.air_density * wing.area * float(c_d) * (wing.r2 * wing.length) ** 3
    b_aero = 8 / (3 * math.pi) * k_a * w0 * act.stroke_reach / 2
    return ThoraxDesign(zeta=zeta, natural_frequency=wn, stiffness=tuple(k), inertia=tuple(J),
                        damping=tuple(b), aero_damping=b_aero)


def require_realisable_thorax(ins: Insect, design: ThoraxDesign | None = None) -> None:
    """Q in air caps the stroke that the torque limit can reach: the drag alone must leave the
    stroke axis some structural damping. Raises ParameterError naming the fields."""
    d = thorax_design(ins) if design is None else design
    b, b_aero = d.damping[0], d.aero_damping
    if b - b_aero > 0:
        return
    act = ins.actuator
    # b ~ 1/reach and b_aero ~ reach: they are equal at the largest feasible reach
    reach_max = math.degrees(act.stroke_reach) * math.sqrt(b / b_aero)
    raise ParameterError(
        f"actuator.quality_factor = {act.quality_factor:g} with stroke_reach_deg = "
        f"{math.degrees(act.stroke_reach):g} cannot be met: the aerodynamic damping alone "
        f"({b_aero:.3g} N m s) exceeds the total damping {b:.3g} N m s that Q allows; "
        f"expected stroke_reach_deg below {reach_max:.1f} for this wing, or a larger "
        "quality_factor", field="actuator.stroke_reach_deg")
