"""The `vifs` command line: presets, force budgets, trims, simulations, control, studies.

    vifs species [NAME]          list the presets, or show one preset's parameters
    vifs forces                  wingbeat-mean and peak forces, torques and powers at hover
    vifs fit-kinematics FILE     the kinematics family fitted to a measured wingbeat
    vifs simulate [--out DIR]    open-loop free flight from rest, with plots and data
    vifs trim                    hover trim of the averaged model and the full periodic orbit
    vifs power-curve [--out DIR] forward-flight trim and power over airspeed
    vifs stability [--out DIR]   modes of hover, A and B, Floquet multipliers, Bode plots
    vifs terrain [--out DIR]     terrain following by optic flow (reference Fig. 17)
    vifs fly [--out DIR]         closed-loop flight under linear MPC, LQR or nonlinear MPC:
                                 hover recovery or a planned maneuver (the main job)
    vifs wingbeat [--objective]  optimal hovering wingbeat by direct collocation
    vifs maneuver --kind KIND    minimum-time yaw turn, hop, climb or saccade, hover to hover
    vifs sweep --vary K=A:B:N    a parameter study (forces, trim, stability, wingbeat) on Dask
    vifs montecarlo [--runs N]   closed-loop Monte Carlo of vifs fly's recovery, on Dask

Common options (every subcommand): --species NAME_OR_TOML, --set SECTION.KEY=VALUE (repeatable),
--json (one JSON object on stdout and nothing else there; each number's unit ends its key), --debug
(the full traceback of an error on stderr).

Exit codes:
    0    success
    1    a file could not be written (an OSError: disk full, permissions, ...)
    2    bad input: one line on stderr, "vifs: error: ...", naming the option or parameter, the
         value and what is expected. Bad input is a UsageError (this module), a ParameterError
         (vifs_sym.params) or an argparse error, and nothing else: every option is checked here
         or by the parameter loader before any work starts.
    3    a simulation diverged (terrain: the body hit the ground)
    4    an optimisation found no solution (no hover trim, no wingbeat, no maneuver)
    70   an internal error, i.e. a bug (EX_SOFTWARE of sysexits.h): any other exception. One
         line, "vifs: internal error: ...", names the exception; --debug prints the traceback.
    130  interrupted (Ctrl-C, SIGINT)
    143  terminated (SIGTERM); 129 on SIGHUP: 128 + the signal's number, what a shell reports
         for a process the signal killed. SIGTERM and SIGHUP are handled like Ctrl-C: the run
         stops where it is and the same cleanup runs, so no temporary or half-written file is
         left (outputs or the compiled-code cache).
`main(argv)` returns the code instead of exiting, so tests and scripts can call it.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import difflib
import logging
import math
import os
import signal
import sys
import textwrap
import threading
import tomllib
import traceback
import warnings
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from vifs_sym import FlightModel, Insect, ParameterError, list_presets
from vifs_sym.forward import MAX_SPEED
from vifs_sym.integrators import MAX_STEPS_PER_BEAT, SimulationError, Simulator
from vifs_sym.model import require_thorax_kinematics
from vifs_sym.params import schema

from . import forces as fz
from .io import dumps_json, save_figure, save_npz, write_json
from .progress import ProgressBar, closing
from .units import quantity

PROG = "vifs"
DEFAULT_SPECIES = "blowfly_mfi"
EXIT_OK, EXIT_WRITE, EXIT_USAGE, EXIT_DIVERGED, EXIT_INFEASIBLE, EXIT_INTERRUPTED = (
    0, 1, 2, 3, 4, 130)
EXIT_BUG = 70  # EX_SOFTWARE: an exception that no user input explains


class UsageError(Exception):
    """Bad command-line input: exit code 2 with one line on stderr."""


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error raises UsageError (one line, no usage dump) instead of
    printing the usage and exiting."""

    def error(self, message):
        raise UsageError(f"{message} (see '{self.prog} --help')")


# ----------------------------------------------------------------------------------------------
# --species and --set


def parse_set(text: str) -> tuple[str, object]:
    """'section.key=value' -> ('section.key', value), value read as a TOML value (number,
    true/false, [1, 2, 3], "string"); a value that is not TOML is kept as a bare string, so
    aero.coefficients=dickinson1999 needs no quotes."""
    key, eq, raw = text.partition("=")
    key, raw = key.strip(), raw.strip()
    if not eq or not key:
        raise argparse.ArgumentTypeError(
            f"{_cut(text)!r} is not of the form SECTION.KEY=VALUE, e.g. wing.length_mm=12")
    if "\n" in text or "\r" in text:  # TOML would read a second line as a second key
        raise argparse.ArgumentTypeError(
            f"{_cut(text)!r} holds a line break; expected one SECTION.KEY=VALUE per --set")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    except RecursionError:  # tomllib recurses once per level of [[[...]]]
        raise argparse.ArgumentTypeError(
            f"{key} = {_cut(raw)} is nested too deeply; expected a number, true/false, "
            "a list of 3 numbers or a name") from None
    except ValueError:  # an integer of more digits than Python converts
        raise argparse.ArgumentTypeError(
            f"{key} = {_cut(raw)} is an integer of more than {sys.get_int_max_str_digits()} "
            "digits; expected a number") from None
    return key, value


def _cut(text: str, limit: int = 40) -> str:
    """A user's text as shown in a message: whole up to `limit` characters, else its start and
    its length (a 400-digit number stays one readable line)."""
    text = str(text)
    return text if len(text) <= limit else f"{text[:limit - 3]}... ({len(text)} characters)"


def _float(text: str) -> float:
    """float(text), of ASCII text only: Python's float() and int() also read the digits of
    other scripts ('١٢') and full-width ones ('５'), which are not numbers on a command line.
    Raises ValueError."""
    if not text.isascii():
        raise ValueError(f"{text!r} holds a character that is not ASCII")
    return float(text)


def _int(text: str) -> int:
    """int(text), of ASCII text only (as _float). Raises ValueError, also for an integer of
    more digits than Python converts."""
    if not text.isascii():
        raise ValueError(f"{text!r} holds a character that is not ASCII")
    return int(text)


def _check_key(key: str, option: str = "--set") -> None:
    """A preset field's name, or one UsageError of `option` suggesting the closest one."""
    known = [f"{f.section}.{f.key}" for f in schema()]
    if key in known:
        return
    close = difflib.get_close_matches(key, known, n=1, cutoff=0.8)
    hint = (f"did you mean {close[0]}?" if close
            else "expected one of " + ", ".join(known))
    raise UsageError(f"{option}: unknown parameter {_cut(key)!r}; {hint}")


def load_insect(species: str | None, sets: list[tuple[str, object]]) -> Insect:
    """The preset or TOML file, with every --set applied at once (so that related keys, such as
    a stroke amplitude and the stroke limit, can change together) and validated by
    vifs_sym.params."""
    ins = Insect.load(DEFAULT_SPECIES if species is None else species)
    for key, _ in sets:
        _check_key(key)
    out = ins.replace_many(sets, where=f"{ins.name} with --set")
    keys = {k for k, _ in sets}
    if "body.mass_mg" in keys and "body.inertia_mg_mm2" not in keys:  # an easy slip to make
        print(f"{PROG}: note: --set body.mass_mg leaves the inertia at the preset's "
              f"({_toml_value(ins.raw['body']['inertia_mg_mm2'])} mg mm^2); for the same shape "
              "scale body.inertia_mg_mm2 with the mass (docs/your-own-work.md)", file=sys.stderr)
    return out


def _settings(sets) -> dict:
    """The --set values as given (numbers as floats), for the JSON record."""

    def num(v):
        return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else v

    return {k: [num(x) for x in v] if isinstance(v, list) else num(v) for k, v in sets}


# ----------------------------------------------------------------------------------------------
# Formatting


def _num(x: float, fmt: str = "10.4g") -> str:
    """Four significant figures, so a fruit fly's nano-newtons read as well as a moth's."""
    if abs(x) < 1e-12:
        return format(0.0, fmt)  # no "-0" and no 1e-19 round-off noise
    return format(x, fmt)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    s = f"{float(v):.12g}"  # 12 digits: 125, not the 125.00000000000001 of a deg-rad round trip
    return s if any(c in s for c in ".en") else s + ".0"


def format_insect(ins: Insect) -> str:
    """Every parameter in preset units, as a TOML file (so it can be saved and edited, then
    used with --species FILE), each key with its unit and range as a comment."""
    d = ins.to_dict()
    fields = {(f.section, f.key): f for f in schema()}
    lines = [f"# {ins.name}: {ins.description}", f"# from {ins.source}", ""]
    for section, table in d.items():
        lines.append(f"[{section}]")
        rows = [(f"{k} = {_toml_value(v)}", fields.get((section, k))) for k, v in table.items()]
        width = max(len(r) for r, _ in rows)
        for text, f in rows:
            if f is None:
                lines.append(text)
            elif f.kind == "float":
                lines.append(f"{text:<{width}}  # {f.unit}, {f.lo:g} .. {f.hi:g}")
            elif f.kind == "choice":
                lines.append(f"{text:<{width}}  # one of {', '.join(f.choices)}")
            else:
                lines.append(f"{text:<{width}}  # true or false")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"


_FORCE_ROWS = (
    ("aerodynamic force, body frame",
     (("force_x", "x (forward)"), ("force_y", "y (left)"), ("force_z", "z (up)"))),
    ("aerodynamic torque about the centre of mass, body frame",
     (("torque_x", "x (roll)"), ("torque_y", "y (pitch, + nose down)"), ("torque_z", "z (yaw)"))),
    ("lift, along the stroke-plane normal",
     (("lift_l", "left wing"), ("lift_r", "right wing"))),
    ("drag, against a forward stroke",
     (("drag_l", "left wing"), ("drag_r", "right wing"))),
    ("power",
     (("aero_power", "aerodynamic"), ("actuator_power", "actuator (both wings)"))),
    ("aerodynamic load on the wing hinges",
     (("aero_stroke_torque_l", "stroke hinge, left"),
      ("aero_rotation_torque_l", "rotation axis, left"),
      ("aero_stroke_torque_r", "stroke hinge, right"),
      ("aero_rotation_torque_r", "rotation axis, right"))),
    ("actuator input torque",
     (("u_stroke_l", "stroke, left"), ("u_rotation_l", "rotation, left"),
      ("u_stroke_r", "stroke, right"), ("u_rotation_r", "rotation, right"))),
)


def _air(ins: Insect) -> str:
    w = ins.environment.wind
    return "still air" if not any(w) else "wind (" + ", ".join(f"{x:g}" for x in w) + ") m/s"


def _stroke_plane(r: fz.HoverForces) -> str:
    """Where the stroke plane is: horizontal, or its angle to the stream (or the horizontal)."""
    level_stream = r.airspeed == 0 or r.air_velocity[2] == 0
    if abs(r.stroke_plane_tilt) < 1e-9 and level_stream:
        return "stroke plane horizontal"
    return (f"stroke plane at {_num(math.degrees(r.stroke_plane_tilt), '.4g')} deg to "
            f"{'the stream' if r.airspeed else 'the horizontal'}, + tilted forward")


def _stream_rows(r: fz.HoverForces) -> list[str]:
    """The mean force in the stream's axes, mN and over the weight."""
    mN = fz.DISPLAY_UNITS["N"][1]
    labels = ("thrust, along the flight (against the stream)",
              "side, + left", "lift, normal to the stream, vertical plane")
    rows = [f"{'mean force in the stream axes':48s}{'mN':>8s}{'/ weight':>10s}"]
    rows += [f"  {label:46s}{_num(f * mN, '8.4g')}{_num(f / r.weight, '10.4g')}"
             for label, f in zip(labels, r.stream_force, strict=True)]
    return rows


def format_forces(r: fz.HoverForces, ins: Insect) -> str:
    uN = fz.DISPLAY_UNITS["N_m"][1]
    mN = fz.DISPLAY_UNITS["N"][1]
    ahead = r.air_velocity[0] < 0 and not any(r.air_velocity[1:])
    flow = ("at hover" if r.airspeed == 0 else
            f"in a free stream of {r.airspeed:.4g} m/s{' from ahead' if ahead else ''} "
            f"(advance ratio J = {r.advance_ratio:.3g})")
    if r.speed == 0:
        air = _air(ins)
    elif not any(ins.environment.wind):
        air = "the air moving back past it"
    else:  # the preset's wind and --speed together
        air = "air at (" + ", ".join(f"{v:.4g}" for v in r.air_velocity) + ") m/s past it"
    lines = [
        f"{r.species} {flow}: body at rest, pitch {_num(math.degrees(r.pitch), '.4g')} deg "
        f"(+ nose down; {_stroke_plane(r)}), {air}, {r.frequency:g} Hz;",
        f"wingbeat mean and peak |.| over {r.n_phases} phases",
        "",
        f"{'':40s}{'mean':>10s}{'peak':>10s}  unit",
    ]
    for title, rows in _FORCE_ROWS:
        lines.append(title)
        for name, label in rows:
            unit, k = fz.DISPLAY_UNITS[fz.UNIT_OF[name]]
            lines.append(f"  {label:38s}{_num(r.mean[name] * k)}{_num(r.peak[name] * k)}"
                         f"  {unit}")
    inside = {True: "inside", False: "OUTSIDE"}
    lines += [
        "",
        f"mean vertical force / weight  {r.vertical_force_ratio:.4g}  "
        f"({r.vertical_force * mN:.4g} mN / {r.weight * mN:.4g} mN, inertial vertical)",
        *([f"mean horizontal force / weight {r.horizontal_force / r.weight:.4g}  (+ forward: "
           "thrust)"] if r.speed else []),
        *(["", *_stream_rows(r), ""] if r.airspeed else []),
        f"torque limit {r.torque_limit * uN:g} uN m:",
        f"  peak actuator input                  {r.peak_actuator_input * uN:7.4g} uN m  "
        f"{inside[r.actuator_within_limit]}",
        f"  peak aerodynamic stroke-hinge torque {r.peak_aero_stroke_torque * uN:7.4g} uN m  "
        f"{inside[r.aero_torque_within_limit]}",
    ]
    return "\n".join(lines)


_RUN_ROWS = (
    ("force_x", "force x (forward)"), ("force_y", "force y (left)"), ("force_z", "force z (up)"),
    (None, "force z / weight"),
    ("torque_x", "torque x (roll)"), ("torque_y", "torque y (pitch, + nose down)"),
    ("torque_z", "torque z (yaw)"),
    ("lift_l", "lift, left wing"), ("lift_r", "lift, right wing"),
    ("aero_power", "aerodynamic power"), ("actuator_power", "actuator power"),
)


def format_run(s: fz.RunSummary) -> str:
    ms = s.duration * 1e3
    how = "compiled C" if s.compiled else "CasADi virtual machine"
    lines = [
        f"{s.species}: open-loop flight from rest, wing kinematics held fixed",
        f"{s.beats} wingbeats at {s.frequency:g} Hz ({ms:.1f} ms), RK4 with "
        f"{s.steps_per_beat} steps per wingbeat ({how})",
        "",
        f"{'wingbeat means, body frame':34s}{'first beat':>11s}{'last beat':>11s}  unit",
    ]
    for name, label in _RUN_ROWS:
        if name is None:
            a, b, unit = s.first["force_z"] / s.weight, s.last["force_z"] / s.weight, ""
        else:
            unit, k = fz.DISPLAY_UNITS[fz.UNIT_OF[name]]
            a, b = s.first[name] * k, s.last[name] * k
        lines.append(f"  {label:32s}{_num(a, '11.3f')}{_num(b, '11.3f')}  {unit}".rstrip())
    att = [math.degrees(a) for a in s.attitude]
    lines += [
        "",
        f"final state at {ms:.1f} ms",
        "  position, inertial (z up)  " + "  ".join(
            f"{n} {_num(v * 1e3, '.3f')}" for n, v in zip("xyz", s.position, strict=True))
        + "  mm",
        "  attitude                   " + "  ".join(
            f"{n} {_num(v, '.2f')}" for n, v in zip(fz.ATTITUDE, att, strict=True))
        + "  deg (+pitch = nose down)",
        "  velocity, inertial         " + "  ".join(
            f"{n} {_num(v, '.4f')}" for n, v in zip("xyz", s.velocity, strict=True)) + "  m/s",
        "",
        *textwrap.wrap(s.note(), 100),
    ]
    return "\n".join(lines)


# what each sensor's raw outputs are in (the sensor modules' docstrings)
_SENSOR_UNITS = {"Ocelli": "sky luminance (y1 ~ roll, y2 ~ pitch)", "Compass": "V",
                 "HalteresSensor": "rad/s (with the wingbeat's bias)",
                 "OpticFlow": "luminance^2 (not a velocity)"}


def format_sensors(result, sensors) -> str:
    """Per sensor, each of its main outputs over the run: first and last value, min, mean and
    max (the whole traces are in simulation.npz and sensors.png)."""
    lines = [f"sensor outputs over the run{'':17s}{'first':>11s}{'last':>11s}{'min':>11s}"
             f"{'mean':>11s}{'max':>11s}"]
    for s in sensors:
        lines.append(f"  {s.name}, in {_SENSOR_UNITS.get(type(s).__name__, 'its own units')}")
        for n in s.primary_outputs():
            y = np.asarray(result.o(n), float)
            lines.append(f"    {n:40s}" + "".join(_num(v, "11.4g") for v in (
                y[0], y[-1], y.min(), y.mean(), y.max())))
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------
# Subcommands


def _emit(args, record: dict, text: str) -> None:
    print(dumps_json(record) if args.json else text)


def cmd_species(args) -> int:
    name = args.name if args.name is not None else args.species  # "" is no default
    if name is None and not args.set:
        presets = {}
        for p in list_presets():
            try:
                presets[p] = Insect.preset(p).description
            except ParameterError as e:  # a broken preset file should not hide the others
                presets[p] = f"(unusable: {e})"
        width = max((len(p) for p in presets), default=0)
        text = "\n".join(f"{p:<{width}}  {d}" for p, d in presets.items())
        text += "\n\n'vifs species NAME' shows a preset's parameters; "
        text += "'--species NAME_OR_TOML' selects one."
        _emit(args, {"presets": presets}, text)
        return EXIT_OK
    ins = load_insect(name, args.set)
    _emit(args, ins.to_dict(), format_insect(ins).rstrip())
    return EXIT_OK


def cmd_forces(args) -> int:
    ins = load_insect(args.species, args.set)
    pitch = None if args.body_pitch is None else math.radians(args.body_pitch)
    if args.kinematics is None:
        r = fz.hover_forces(ins, n_phases=args.phases, speed=args.speed, pitch=pitch)
        record = {**r.to_dict(), "source": ins.source, "set": _settings(args.set)}
        _emit(args, record, format_forces(r, ins))
        return EXIT_OK
    from vifs_sym.measured import load_kinematics

    measured = load_kinematics(args.kinematics)  # a ParameterError names the field: exit 2
    model = FlightModel(ins, drive="prescribed", kinematics=measured.kinematics)
    r = fz.hover_forces(ins, n_phases=args.phases, model=model, u=measured.coefficients,
                        speed=args.speed, pitch=pitch)
    r = dataclasses.replace(r, kinematics={"measured": measured.to_dict()})
    record = {**r.to_dict(), "source": ins.source, "set": _settings(args.set)}
    fit = (f", fitted to its time series: RMS residual {measured.fit_rms_deg:.3g} deg"
           if measured.fitted else "")
    text = (f"wing kinematics: {measured.name} from {args.kinematics} ({measured.n_harmonics} "
            f"harmonics{fit}); source: {measured.source}\n" + format_forces(r, ins))
    _emit(args, record, text)
    return EXIT_OK


def cmd_fit_kinematics(args) -> int:
    from vifs_sym.measured import fit_family, load_kinematics

    ins = load_insect(args.species, args.set)
    measured = load_kinematics(args.file)  # a ParameterError names the field: exit 2
    fit = fit_family(measured)
    ins_fit = ins.replace("kinematics.deviation_path", fit.deviation_path)
    model = FlightModel(ins, drive="prescribed", kinematics=measured.kinematics)
    series = fz.hover_forces(ins, n_phases=args.phases, model=model, u=measured.coefficients)
    family = fz.hover_forces(ins_fit, n_phases=args.phases, u=fit.kinematics)
    record = {"measured": measured.to_dict(), "family_fit": fit.to_dict(),
              "vertical_force_to_weight": {"series": series.vertical_force_ratio,
                                           "family_fit": family.vertical_force_ratio},
              "aero_power_W": {"series": series.mean["aero_power"],
                               "family_fit": family.mean["aero_power"]},
              "preset_keys": _fit_preset_keys(fit),
              "species": ins.name, "source": ins.source, "set": _settings(args.set)}
    _emit(args, record, format_family_fit(measured, fit, series, family, ins))
    return EXIT_OK


def _fit_preset_keys(fit) -> dict | None:
    """The fit as a preset's keys ({"kinematics.KEY": value}, the preset's units, as --set
    takes them), or None when the wings differ: a preset holds one wing's motion."""
    from vifs_sym.kinematics import WING_PARAMS

    left, right = fit.kinematics[:len(WING_PARAMS)], fit.kinematics[len(WING_PARAMS):]
    if not np.allclose(left, right, rtol=0, atol=1e-9):
        return None
    return dict(fit.preset_keys())


def format_family_fit(measured, fit, series, family, ins) -> str:
    from vifs_sym.kinematics import WING_PARAMS, kinematics_layout

    k = kinematics_layout().to_dict(fit.kinematics)
    lines = [f"{measured.name}: the kinematics family fitted to each wing (least squares over "
             f"one wingbeat; deviation path {fit.deviation_path})", "",
             f"{'':28}{'left':>10}{'right':>10}"]
    for n in WING_PARAMS:
        shape = n.endswith("_shape")
        f = (lambda v: v) if shape else math.degrees
        lines.append(f"  {n + ('' if shape else ' (deg)'):26}{f(k[n + '_left']):10.3f}"
                     f"{f(k[n + '_right']):10.3f}")
    lines += ["", "RMS error of the fit (deg)  " + ", ".join(
        f"{a} {fit.rms_deg['left.' + a]:.2f}" for a in ("stroke", "rotation", "deviation"))
        + " (left wing)", "",
        f"on {ins.name} (stroke plane horizontal, {ins.kinematics.frequency:g} Hz): mean "
        f"vertical force / weight {series.vertical_force_ratio:.4g} with the measured series, "
        f"{family.vertical_force_ratio:.4g} with the family fit"]
    keys = _fit_preset_keys(fit)
    if keys is not None:
        lines += ["", "as a preset's [kinematics] keys (both wings):"]
        lines += [f"{key.partition('.')[2]} = " + (f'"{v}"' if isinstance(v, str) else f"{v:.6g}")
                  for key, v in keys.items()]
    else:
        lines += ["", "the wings differ: a preset's [kinematics] holds one wing's motion"]
    return "\n".join(lines)


def cmd_simulate(args) -> int:
    sensors = _sensors(args.sensors) if args.sensors is not None else []
    if args.noise_seed is not None and not sensors:
        raise UsageError("--noise-seed: there is no sensor to add noise to; expected "
                         "--sensors LIST with it")
    ins = load_insect(args.species, args.set)
    out = _out_dir(args.out)
    model = FlightModel(ins, drive="prescribed", sensors=sensors)
    _check_run_size(model, args.beats, args.steps_per_beat)  # before the compile
    sim = Simulator(model, steps_per_beat=args.steps_per_beat, compiled=not args.no_compile)
    x0 = model.state.set(model.x0.copy(), "z", args.height)
    for s in sensors:  # filters start adapted to what they see at the start, where they can
        if hasattr(s, "adapted_state") and s.state_names():
            model.state.set(x0, s.name, s.adapted_state(
                model.environment, model.state.get(x0, "position"),
                model.state.get(x0, "attitude")))
    try:
        result = sim.run(args.beats, x0=x0)
    except SimulationError as e:  # the run up to the divergence is written, to look at the tumble
        if out is None or e.result is None:
            raise
        result = _with_noise(e.result, sensors, args.noise_seed)
        record = {"diverged": str(e), "diverged_at_s": float(result.t[-1]),
                  "source": ins.source, "set": _settings(args.set)}
        S = result.steps_per_beat
        if result.y.shape[0] >= S:  # at least one whole wingbeat to summarise
            record = {**fz.run_summary(_whole_beats(result), ins, compiled=sim.compiled)
                      .to_dict(), **record}
        written = _write_simulation(out, result, ins, sensors, record, model.environment)
        raise SimulationError(f"{e}; the run up to there is in "
                              + ", ".join(str(p) for p in written), e.result) from None
    result = _with_noise(result, sensors, args.noise_seed)
    summary = fz.run_summary(result, ins, compiled=sim.compiled)
    record = {**summary.to_dict(), "source": ins.source, "set": _settings(args.set)}
    written = [] if out is None else _write_simulation(out, result, ins, sensors, record,
                                                          model.environment)
    text = format_run(summary)
    if sensors:
        text += "\n\n" + format_sensors(result, sensors)
    if written:
        text += "\n\nwrote " + ", ".join(str(p) for p in written)
    _emit(args, record, text)
    return EXIT_OK


def _check_run_size(model, beats: int, steps_per_beat: int) -> None:
    """--beats and --steps-per-beat whose arrays would not fit in memory, refused up front
    with what they would need (Simulator.run checks the same, after the compile)."""
    from vifs_sym.integrators import (
        MEMORY_SHARE,
        RunTooLarge,
        format_bytes,
        require_run_fits,
    )

    try:
        require_run_fits(model, beats, steps_per_beat)
    except RunTooLarge as e:
        raise UsageError(
            f"--beats {_cut(beats)} with --steps-per-beat {steps_per_beat}: the run's states and "
            f"outputs would need {format_bytes(e.need)}, more than {MEMORY_SHARE:.0%} of the "
            f"{format_bytes(e.available)} of memory available; expected --beats <= {e.fit} "
            "(or fewer steps per wingbeat)") from None


def _with_noise(result, sensors, seed):
    if seed is None:
        return result
    from vifs_sym.sensors.base import add_measurement_noise

    result.y = add_measurement_noise(result, sensors, seed=seed)
    return result


def _whole_beats(result):
    """The run cut to its whole wingbeats (a diverged run ends inside one): what the
    per-wingbeat figures and summaries read."""
    from dataclasses import replace

    S = result.steps_per_beat
    n = result.y.shape[0] // S * S
    return replace(result, t=result.t[:n + 1], x=result.x[:n + 1], y=result.y[:n])


def _write_simulation(out: Path, result, ins, sensors, record: dict,
                      environment=None) -> list:
    """The plots, simulation.npz and summary.json of a run (of a diverged one: up to and
    including its first step outside the model's domain; the wingbeat and sensor figures over
    its whole wingbeats)."""
    from . import plots  # matplotlib only when plots are wanted

    beats = _whole_beats(result)
    written = []
    if beats.y.shape[0]:
        written.append(save_figure(out / "wingbeat.png", plots.wingbeat_figure(beats, ins.name),
                                   dpi=120))
    written.append(save_figure(out / "trajectory.png",
                               plots.trajectory_figure(result, ins.name), dpi=120))
    if sensors and beats.y.shape[0]:
        written.append(save_figure(out / "sensors.png", plots.sensors_figure(
            beats, ins.name, sensors, environment), dpi=120))
    written.append(save_npz(
        out / "simulation.npz", t=result.t, x=result.x, y=result.y,
        state_names=np.array(result.state.names), output_names=np.array(result.output.names),
        steps_per_beat=np.array(result.steps_per_beat), frequency_Hz=np.array(result.frequency),
    ))
    written.append(write_json(out / "summary.json", record))
    return written


def format_trim(t) -> str:
    d = t.to_dict()
    k = d["kinematics_deg"]
    what = ("hover trim" if t.speed == 0 else
            f"trim in level forward flight at {t.speed:g} m/s, least actuator power,")
    lines = [f"{d['insect']}: {what} of the wingbeat-averaged model "
             f"({d['solver']['n_phase']} phases, {d['solver']['status']}, "
             f"{d['solver']['iterations']} IPOPT iterations + Newton polish)", ""]
    lines.append(f"{'':28}{'left':>10}{'right':>10}")
    for n, unit in (("amplitude", "deg"), ("offset", "deg"), ("aoa_mid", "deg"),
                    ("rotation_phase", "deg"), ("rotation_offset", "deg"), ("stroke_shape", ""),
                    ("rotation_shape", "")):
        lines.append(f"  {n + (' (' + unit + ')' if unit else ''):26}"
                     f"{k[n + '_left']:10.3f}{k[n + '_right']:10.3f}")
    lines += ["",
              f"body attitude       roll {d['roll_deg']:.3f}  pitch {d['pitch_deg']:.3f} deg "
              "(+pitch = nose down)",
              f"balance residual    {d['residual_max_accel']:.2e} m/s^2 or rad/s^2 "
              f"({d['residual_relative']:.1e} of g)",
              f"mean lift / weight  {d['mean_lift_N'] / d['weight_N']:.6f}",
              f"power               aerodynamic {quantity(d['aero_power_W'], 'W')}, actuator "
              f"{quantity(d['actuator_power_W'], 'W')} "
              f"({d['actuator_power_per_body_mass_W_per_kg']:.1f} W/kg of body)",
              f"peak actuator input {quantity(d['peak_actuator_torque_Nm'], 'N m')} of "
              f"{quantity(d['torque_limit_Nm'], 'N m')} ("
              + ("limit active" if d["torque_limit_active"] else "inside the limit") + ")"]
    return "\n".join(lines)


def format_stability(rep) -> str:
    flight = "hover" if rep.trim.speed == 0 else f"level-flight ({rep.trim.speed:g} m/s)"
    lines = [format_trim(rep.trim), "",
             f"periodic {flight} orbit of the full model: periodicity residual "
             f"{rep.orbit.residual:.2e} ({rep.orbit.steps_per_beat} RK4 steps per wingbeat)",
             f"longitudinal/lateral coupling in A: {rep.linearization.coupling:.1e} "
             "(relative)", ""]
    for name, ms in rep.subsystem_modes.items():
        lines.append(f"{name} modes (averaged model):")
        for m in ms:
            t = (f"doubles in {m.time_to_double * 1e3:.1f} ms" if m.time_to_double else
                 f"halves in {m.time_to_halve * 1e3:.1f} ms" if m.time_to_halve else "neutral")
            lines.append(f"  {m.eigenvalue.real:9.3f} {m.eigenvalue.imag:+9.3f}j  "
                         f"wn {m.natural_frequency:8.3f} rad/s  zeta {m.damping_ratio:6.3f}  "
                         f"{t:18}  {m.description}")
        lines.append("")
    lines.append("Floquet multipliers of the full flapping model vs exp(lambda T) of the "
                 "averaged one:")
    disagree = []
    for c in rep.floquet.comparison:
        lam, mu = c["averaged_lambda_1_s"], c["floquet_multiplier"]
        verdict = (f"both {c['floquet_stability']}" if c["stability_agrees"] else
                   f"DISAGREE: averaged {c['averaged_stability']}, full "
                   f"{c['floquet_stability']} (|mu| {math.hypot(*mu):.3f})")
        lines.append(f"  {c['subsystem'][:3]}  lambda {lam[0]:9.3f}{lam[1]:+9.3f}j -> "
                     f"exp(lambda T) "
                     f"{c['exp_lambda_T'][0]:.5f}{c['exp_lambda_T'][1]:+.5f}j   mu "
                     f"{mu[0]:.5f}{mu[1]:+.5f}j   rel. diff of mu-1 "
                     f"{c['relative_difference_of_mu_minus_1']:.3f}   {verdict}")
        if not c["stability_agrees"] and (lam[1] >= 0):  # a complex pair counts once
            disagree.append(f"{c['subsystem']} lambda {lam[0]:.3g}{lam[1]:+.3g}j")
    if disagree:
        lines += ["", *textwrap.wrap(
            f"The two models disagree on the stability of {len(disagree)} mode"
            f"{'s' if len(disagree) > 1 else ''} ({'; '.join(disagree)}): the full flapping "
            "model's Floquet multiplier is the one to believe; averaging misses what happens "
            "within a wingbeat (docs/stability.md).", 100)]
    else:
        lines += ["", "The two models agree on the stability of every mode."]
    return "\n".join(lines)


def cmd_trim(args) -> int:
    from ocp.trim import TrimError, forward_trim, hover_trim, periodic_orbit
    from vifs_sym.forward import forward_flight

    ins = load_insect(args.species, args.set)
    try:
        if args.speed == 0:
            t = hover_trim(ins, n_phase=args.phases)
        else:
            t = forward_trim(ins, args.speed, n_phase=args.phases)
        orbit = periodic_orbit(forward_flight(ins, args.speed), t,
                               steps_per_beat=args.steps_per_beat)
    except TrimError as e:
        return _no_solution(e)
    record = {**t.to_dict(), "periodic_orbit": orbit.to_dict(), "source": ins.source,
              "set": _settings(args.set)}
    text = format_trim(t) + (f"\nperiodic orbit      residual {orbit.residual:.2e} of the full "
                             f"model over one wingbeat ({orbit.steps_per_beat} RK4 steps)")
    _emit(args, record, text)
    return EXIT_OK


def cmd_power_curve(args) -> int:
    from ocp.trim import power_curve

    ins = load_insect(args.species, args.set)
    out = _out_dir(args.out)
    limited = not args.no_torque_limit
    with closing(_progress(args, "power curve", unit="speed")) as bar:
        points = power_curve(ins, args.speeds, n_phase=args.phases, torque_limit=limited,
                             progress=bar)
    rows = []
    for pt in points:
        row = {"speed_m_s": pt.speed, "trimmed": pt.trim is not None}
        if pt.trim is None:
            row["reason"] = pt.reason
        else:
            row.update(advance_ratio=pt.advance_ratio, **pt.trim.to_dict())
        rows.append(row)
    record = {"species": ins.name, "torque_limit_respected": limited, "points": rows,
              "source": ins.source, "set": _settings(args.set)}
    text = format_power_curve(ins, points, limited)
    if out is not None:
        from . import plots

        written = [write_json(out / "power_curve.json", record),
                   save_figure(out / "power_curve.png",
                               plots.power_curve_figure(ins.name, points, limited), dpi=120)]
        text += "\n\nwrote " + ", ".join(str(w) for w in written)
    _emit(args, record, text)
    if not any(pt.trim is not None for pt in points):
        print(f"{PROG}: error: no speed trims; the first reason: {points[0].reason}",
              file=sys.stderr)
        return EXIT_INFEASIBLE
    return EXIT_OK


def format_power_curve(ins, points, limited: bool) -> str:
    from vifs_sym.body import BODY

    head = (f"{ins.name}: level forward flight, least actuator power at each airspeed "
            + ("(thorax input inside its limit)" if limited else
               "(thorax input unbounded; peak input / limit shown)"))
    lines = [head, "", f"{'U m/s':>6}{'J':>7}{'pitch':>8}{'ampl':>7}{'aoa':>6}{'r.off':>7}"
                       f"{'P_aero':>9}{'P_act':>9}{'W/kg':>7}{'peak/lim':>9}",
             f"{'':6}{'':7}{'deg':>8}{'deg':>7}{'deg':>6}{'deg':>7}{'mW':>9}{'mW':>9}"]
    for pt in points:
        t = pt.trim
        if t is None:
            lines.append(f"{pt.speed:6.2f}  no trim: {_one_line(pt.reason)}")
            continue
        k = t.kinematics
        lines.append(
            f"{pt.speed:6.2f}{pt.advance_ratio:7.3f}{math.degrees(BODY.get(t.x, 'pitch')):8.1f}"
            f"{math.degrees(k['amplitude_left']):7.1f}{math.degrees(k['aoa_mid_left']):6.1f}"
            f"{math.degrees(k['rotation_offset_left']):7.1f}{t.aero_power * 1e3:9.3f}"
            f"{t.actuator_power * 1e3:9.3f}{t.power_per_mass:7.1f}"
            f"{t.peak_actuator_torque / t.torque_limit:9.3f}")
    lines.append("")
    lines.append("pitch + = nose down; J = U / (2 Phi f R); W/kg: actuator power per body mass")
    return "\n".join(lines)


def cmd_stability(args) -> int:
    from ocp.trim import TrimError

    from .frequency import (
        ACTUATOR_DB,
        ACTUATOR_NOTE,
        VEHICLE_DB,
        VEHICLE_NOTE,
        actuator_bode,
        vehicle_bode,
    )
    from .stability import hover_stability, state_scales

    ins = load_insect(args.species, args.set)
    out = _out_dir(args.out)
    try:
        with closing(_progress(args, "stability", unit="step")) as bar:
            rep = hover_stability(ins, n_phase=args.phases, steps_per_beat=args.steps_per_beat,
                                  progress=bar, speed=args.speed)
    except TrimError as e:
        return _no_solution(e)
    record = {**rep.to_dict(), "source": ins.source, "set": _settings(args.set)}
    text = format_stability(rep)
    if out is not None:
        from . import plots

        lin = rep.linearization
        groups = {n: np.linalg.eigvals(A) for n, A in rep.subsystem_A().items()}
        states = rep.subsystem_states()
        written = [
            save_figure(out / "eigenvalues.png", plots.eigenvalue_figure(
                ins.name, groups, rep.floquet, ins.kinematics.frequency), dpi=120),
            save_figure(out / "modes.png", plots.mode_shapes_figure(
                ins.name, rep.subsystem_modes, states,
                {n: state_scales(ins, s) for n, s in states.items()}, rep.subsystem_A()),
                dpi=120),
            save_figure(out / "bode_actuator.png", plots.bode_figure(
                f"{ins.name}: thorax actuator G(jw), linear loaded model",
                actuator_bode(ins), unit=ACTUATOR_DB, inputs_note=ACTUATOR_NOTE), dpi=120),
            save_figure(out / "bode_vehicle.png", plots.bode_figure(
                f"{ins.name}: hover, control axes -> attitude (averaged linear model)",
                vehicle_bode(ins, lin), pairs=[(0, 1), (1, 2), (2, 3)], unit=VEHICLE_DB,
                inputs_note=VEHICLE_NOTE), dpi=120),
            write_json(out / "stability.json", record),
        ]
        text += "\n\nwrote " + ", ".join(str(p) for p in written)
    _emit(args, record, text)
    return EXIT_OK


def cmd_terrain(args) -> int:
    from .terrain import plot_terrain, run_terrain, run_terrain_flapping

    if args.compile and not args.guided:
        raise UsageError("--compile: only with --guided (the guided body's wingbeat runs in "
                         "CasADi's VM unless compiled; the flapping model's flight is always "
                         "compiled)")
    ins = load_insect(args.species, args.set)
    require_thorax_kinematics(ins)  # before the work
    out = _out_dir(args.out)
    if args.guided:
        r = run_terrain(ins, speed=args.speed, start_height=args.height, compiled=args.compile)
        how = ["a GUIDED body: constant speed, level attitude, first-order climb rate steered "
               "by the two-threshold rule (--guided)"]
    else:
        from ocp.trim import TrimError

        try:
            with closing(_progress(args, "flying")) as bar:
                r = run_terrain_flapping(ins, speed=args.speed, start_height=args.height,
                                         progress=bar)
        except TrimError as e:  # no hover to design the flight's LQR about
            return _no_solution(e)
        m = r.meta
        how = ["the full flapping model with actuators, under an LQR on the one-wingbeat map "
               "(true state) tracking the speed and the climb rate the two-threshold rule "
               "commands;",
               f"peak commanded torque {m['peak_torque_commanded_Nm'] * 1e6:.3g} of "
               f"{m['torque_limit_Nm'] * 1e6:g} uN m ({m['beats_over_torque_limit']} wingbeats "
               "over the limit)"
               + ("" if m["reached_end"] else "; did NOT reach the end of the course")]
    record = {**r.to_dict(), "source": ins.source, "set": _settings(args.set)}
    crest = int(np.argmax(r.ground))
    text = "\n".join([
        f"{ins.name}: terrain following by optic flow (reference Fig. 17), flown by", *how, "",
        f"speed {r.speed:g} m/s over {r.x[-1] - r.x[0]:.2f} m; thresholds upper "
        f"{r.upper:.4g}, lower {r.lower:.4g} (leaky flow)",
        f"clearance: start {r.clearance[0] * 100:.1f} cm, minimum {r.min_clearance * 100:.1f} cm"
        f", over the crest of the {r.ground.max() * 100:.1f} cm bump {r.clearance[crest] * 100:.1f}"
        f" cm (height {r.height[crest] * 100:.1f} cm), at the end {r.clearance[-1] * 100:.1f} cm",
        "crashed into the ground" if r.crashed else "kept clear of the ground over the whole "
                                                    "profile",
    ])
    if out is not None:
        written = [plot_terrain(r, out / "terrain.png"), write_json(out / "terrain.json", record)]
        text += "\n\nwrote " + ", ".join(str(p) for p in written)
    _emit(args, record, text)
    return EXIT_DIVERGED if r.crashed else EXIT_OK


def cmd_wingbeat(args) -> int:
    from ocp.collocation import OCPError

    from .wingbeat_report import format_wingbeat, run_wingbeat_study, wingbeat_figure

    ins = load_insect(args.species, args.set)
    require_thorax_kinematics(ins)  # before the work
    out = _out_dir(args.out)
    try:
        with closing(_progress(args, "wingbeat", unit="step")) as bar:
            rep = run_wingbeat_study(ins, args.objective, n_intervals=args.intervals,
                                     progress=bar)
    except OCPError as e:
        return _no_solution(e)
    record = {**rep.to_dict(), "source": ins.source, "set": _settings(args.set)}
    text = format_wingbeat(rep)
    if out is not None:
        written = [save_figure(out / "wingbeat_optimal.png", wingbeat_figure(rep), dpi=120),
                   write_json(out / "wingbeat_optimal.json", record)]
        text += "\n\nwrote " + ", ".join(str(p) for p in written)
    _emit(args, record, text)
    return EXIT_OK


def _maneuver_size(kind: str, size: float | None) -> float | None:
    """--size in SI (degrees for a turn, millimetres for a hop or a climb), inside its bound."""
    if size is None:
        return None
    limit, unit = _MANEUVER_SIZE[kind]
    if abs(size) > limit:
        raise UsageError(f"--size {size:g}: expected at most {limit:g} {unit} either way for "
                         f"--kind {kind} (a maneuver is solved whole, hover to hover, in at most "
                         f"{MAX_MANEUVER_BEATS} wingbeats)")
    return math.radians(size) if kind == "yaw" else size * 1e-3


def cmd_maneuver(args) -> int:
    from ocp.collocation import OCPError
    from ocp.trim import TrimError

    from .maneuver_report import format_maneuver, maneuver_figure, run_maneuver_study

    ins = load_insect(args.species, args.set)
    require_thorax_kinematics(ins)  # before the work
    out = _out_dir(args.out)
    size = _maneuver_size(args.kind, args.size)
    try:
        with closing(_progress(args, f"maneuver {args.kind} (IPOPT)", unit=" it")) as bar:
            rep = run_maneuver_study(ins, args.kind, size=size, n_beats=args.beats,
                                     progress=bar)
    except (OCPError, TrimError) as e:  # ManeuverError is an OCPError
        return _no_solution(e)
    record = {**rep.to_dict(), "source": ins.source, "set": _settings(args.set)}
    text = format_maneuver(rep)
    if out is not None:
        stem = f"maneuver_{args.kind}"
        written = [save_figure(out / f"{stem}.png", maneuver_figure(rep), dpi=120),
                   write_json(out / f"{stem}.json", record)]
        text += "\n\nwrote " + ", ".join(str(p) for p in written)
    _emit(args, record, text)
    return EXIT_OK


def _key_values(option: str, text: str, known: dict) -> dict[str, float]:
    """'a=1,b=2' -> {'a': 1.0, 'b': 2.0}, every key one of `known`, every value finite."""
    out = {}
    for item in text.split(","):
        key, eq, raw = item.partition("=")
        key = key.strip()
        if not eq or key not in known:
            raise UsageError(f"{option}: {_cut(item.strip())!r} is not of the form KEY=VALUE "
                             f"with KEY one of {', '.join(known)}")
        if key in out:  # the last would win without a word
            raise UsageError(f"{option}: {key} given twice; expected each key once")
        try:
            value = _float(raw)
        except ValueError:
            raise UsageError(f"{option}: {key} = {_cut(raw.strip())!r} is not a number; "
                             f"expected {known[key]}") from None
        if not math.isfinite(value):
            raise UsageError(f"{option}: {key} = {_cut(raw.strip())} is not usable; expected a "
                             f"finite number ({known[key]})")
        out[key] = value
    return out


# How far --start may put the body from hover, in its units: roll and yaw one half-turn, pitch
# short of the ZYX singularity at 90 deg; 1 m, 10 m/s (past any insect's top speed) and
# 1000 rad/s (~160 turns a second) for the rest.
_START_LIMITS = {"roll": 180.0, "pitch": 89.0, "yaw": 180.0, "x": 1000.0, "y": 1000.0,
                 "z": 1000.0, "vx": 1000.0, "vy": 1000.0, "vz": 1000.0, "wx": 1000.0,
                 "wy": 1000.0, "wz": 1000.0}


_DEFAULT_START = "roll=15,pitch=15,x=5"


def _start(text: str | None) -> dict[str, float]:
    """--start roll=15,pitch=15,x=5 (deg, mm, cm/s, rad/s) -> deviations in SI; None: the
    default start (a maneuver flight starts from hover instead, cmd_fly)."""
    from .closed_loop import START_UNITS

    text = _DEFAULT_START if text is None else text
    known = {n: f"{u} from hover" for n, (_, u) in START_UNITS.items()}
    kv = _key_values("--start", text, known)
    for k, v in kv.items():
        if abs(v) > _START_LIMITS[k]:
            raise UsageError(f"--start: {k} = {v:g} is not usable; expected at most "
                             f"{_START_LIMITS[k]:g} {START_UNITS[k][1]} either way"
                             + (" (ZYX Euler angles are singular at 90 deg)" if k == "pitch"
                                else ""))
    return {k: v * START_UNITS[k][0] for k, v in kv.items()}


def _wind_limit() -> float:
    """The largest |wind| a vehicle file may have (environment.wind_m_s): a gust's bound too."""
    return next(f.hi for f in schema() if f.key == "wind_m_s")


def _gust(text: str):
    """--gust SPEED or speed=..,direction=x|y|z,start=..,duration=.. -> a DiscreteGust."""
    from vifs_sym.environment import DiscreteGust

    axes = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
    text = text.strip()
    try:
        speed = _float(text)
    except ValueError:
        pass
    else:
        if not (math.isfinite(speed) and abs(speed) <= _wind_limit()):
            raise UsageError(f"--gust: speed = {_cut(text)}; expected a number of m/s from "
                             f"{-_wind_limit():g} to {_wind_limit():g} (the range of "
                             "environment.wind_m_s)")
        return DiscreteGust(speed=speed)
    direction = "y"
    parts = []
    for item in text.split(","):
        key, _, raw = item.partition("=")
        if key.strip() == "direction":
            direction = raw.strip()
            if direction not in axes:
                raise UsageError(f"--gust: direction = {_cut(direction)!r}; expected x, y or z")
        else:
            parts.append(item)
    kv = _key_values("--gust", ",".join(parts), {"speed": "m/s (peak)", "start": "s",
                                                 "duration": "s (> 0)"}) if parts else {}
    if kv.get("duration", 1.0) <= 0:
        raise UsageError(f"--gust: duration = {kv['duration']}; expected > 0 s")
    if abs(kv.get("speed", 0.0)) > _wind_limit():
        raise UsageError(f"--gust: speed = {kv['speed']:g}; expected a number of m/s from "
                         f"{-_wind_limit():g} to {_wind_limit():g} (the range of "
                         "environment.wind_m_s)")
    return DiscreteGust(direction=axes[direction], **kv)


def _mismatch(text: str) -> dict[str, float]:
    """--mismatch 0.1 (mass and inertia +10 %, thorax quality factor -10 %) or
    mass=0.1,inertia=-0.1,... (relative changes)."""
    from .closed_loop import MISMATCH_KEYS

    try:
        x = _float(text)
    except ValueError:
        kv = _key_values("--mismatch", text, {k: "a relative change, e.g. 0.1 for +10 %"
                                              for k in MISMATCH_KEYS})
    else:  # heavier, more inertia and a more damped thorax than designed for: the harder way
        # (a more resonant thorax may not be realisable: Q caps the stroke reach). The resonance
        # is left to be named: 10 % off resonance the thorax loses a quarter of its stroke and
        # the blowfly cannot hover at all
        kv = {"mass": x, "inertia": x, "quality_factor": -x}
    bad = {k: v for k, v in kv.items() if not (math.isfinite(v) and -0.5 < v < 0.5)}
    if bad:
        k, v = next(iter(bad.items()))
        raise UsageError(f"--mismatch: {k} = {v:g}; expected a relative change between -0.5 "
                         "and 0.5")
    return kv


def _progress(args, what: str, unit: str = "beat") -> ProgressBar | None:
    """The progress callback of a long command: a bar on stderr when stderr is a terminal and
    the output is text; under --json, or not on a terminal, only with --progress. None when
    no bar is shown, so the library skips the reporting (for IPOPT, its iteration callback)."""
    if not (getattr(args, "progress", False) or (not args.json and sys.stderr.isatty())):
        return None
    return ProgressBar(what, unit)


def cmd_fly(args) -> int:
    from vifs_sym.cache import memo_status

    from .closed_loop import Scenario
    from .flight_report import (
        commands_figure,
        estimates_figure,
        flight_figure,
        format_flight,
        path_figure,
    )

    if args.replay is not None:
        ins, sc = _replayed(args)
    else:
        ins = load_insect(args.species, args.set)
        require_thorax_kinematics(ins)  # before the work
        maneuver = _fly_maneuver(args)
        # a maneuver starts from hover unless told otherwise; a regulation flight from a tilt
        start = {} if maneuver is not None and args.start is None else _start(args.start)
        sc = Scenario(controller=args.controller, design=args.design, feedback=args.feedback,
                      duration=args.duration, start=start, seed=args.seed,
                      gust=None if args.gust is None else _gust(args.gust),
                      mismatch={} if args.mismatch is None else _mismatch(args.mismatch),
                      noise_scale=args.noise, maneuver=maneuver,
                      nmpc_prediction=args.prediction_model)
    out = _out_dir(args.out)
    _check_flight_size(ins, sc.duration, Scenario.steps_per_beat)
    try:
        sc.check()
    except ValueError as e:  # the combination of options (each alone is argparse's)
        raise UsageError(str(e)) from e
    from .closed_loop import vehicle_with_mismatch

    try:  # before the design's work
        vehicle_with_mismatch(ins, sc.mismatch)
    except ParameterError as e:
        given = args.mismatch or sc.mismatch
        raise UsageError(f"--mismatch {_cut(str(given))}: the simulated vehicle is not "
                         f"realisable: {e}") from e
    if not args.json:
        print(f"{PROG}: designing the {sc.controller.upper()} loop ({sc.design} model, "
              f"{sc.feedback} feedback)...", file=sys.stderr)
    from ocp.trim import TrimError

    try:
        loop = _fly_loop(ins, sc)
    except _NoPlan as e:  # the planner found no maneuver: exit 4, as vifs maneuver does
        return _no_solution(e.error)
    except TrimError as e:  # no hover to design the loop about (e.g. in a strong headwind)
        return _no_solution(e)
    from .compiled_loop import flight_runner

    # the LQR and its filter compile into the loop, end to end; the QPs are solved from
    # Python between the compiled wingbeats (analysis.controllers)
    with closing(_progress(args, "flying")) as bar:
        r = flight_runner(loop).fly(progress=bar)
    record = {**r.to_dict(), "source": ins.source, "set": _settings(args.set),
              "design_memo": memo_status("design")}  # loaded, written or not kept: why
    text = format_flight(r)
    if out is not None:
        lg = r.log
        written = [
            save_figure(out / "flight.png", flight_figure(r), dpi=120),
            save_figure(out / "path.png", path_figure(r), dpi=120),
            save_figure(out / "commands.png", commands_figure(r), dpi=120),
        ]
        if lg.estimate_names and r.scenario.feedback != "truth":
            written.append(save_figure(out / "estimates.png", estimates_figure(r), dpi=120))
        written += [
            save_npz(out / "flight.npz", t=lg.t, x=lg.x, state_names=np.array(lg.state_names),
                     estimate=lg.estimate, truth=lg.truth,
                     estimate_names=np.array(lg.estimate_names), v=lg.v, z=lg.z,
                     axes=np.array(r.design.axes), torque_commanded=lg.torque_commanded,
                     torque_applied=lg.torque_applied, saturated=lg.saturated,
                     power=lg.power, readings=lg.readings,
                     reading_names=np.array(lg.reading_names), t_fine=lg.t_fine,
                     x_fine=lg.x_fine, torque_fine=lg.torque_fine,
                     applied_fine=lg.applied_fine),
            write_json(out / "flight.json", record),
        ]
        text += "\n\nwrote " + ", ".join(str(p) for p in written)
    _emit(args, record, text)
    if r.diverged:
        print(f"{PROG}: error: {r.diverged}", file=sys.stderr)
        return EXIT_DIVERGED
    return EXIT_OK


# the options a replay file decides (vifs montecarlo's worst runs): given with --replay, they
# are refused (the parser records their defaults beside them: args.replayed_defaults)
_REPLAYED = ("species", "set", "controller", "maneuver", "maneuver_size", "maneuver_beats",
             "plan", "design", "feedback", "duration", "start", "gust", "mismatch", "noise",
             "seed")


def _replayed(args):
    """--replay FILE: the run's vehicle and Scenario; an option that the file decides, given
    too, is refused (which of the two was meant is not ours to guess)."""
    given = [k for k, v in args.replayed_defaults.items() if getattr(args, k) != v]
    if given:
        raise UsageError(f"--replay: --{given[0].replace('_', '-')} given too; expected "
                         "--replay alone (the file holds the vehicle and the whole scenario)")
    return load_replay(args.replay)


def _fly_maneuver(args):
    """--maneuver KIND [--maneuver-size X] [--maneuver-beats N] | --plan FILE -> ManeuverSpec."""
    from .closed_loop import ManeuverSpec

    if args.plan is not None:
        from ocp.tracking import load_plan

        if not os.path.isfile(args.plan):  # False too for a name the OS cannot take
            raise UsageError(f"--plan: {_cut(args.plan)!r} is not a file; expected a "
                             "maneuver_KIND.json written by vifs maneuver --out")
        load_plan(args.plan, label="--plan")  # before the work; a ParameterError names the key
        return ManeuverSpec(kind=args.maneuver or "plan", plan_file=args.plan,
                            plan_model=args.plan_model)
    if args.maneuver is None:
        if args.maneuver_size is not None or args.maneuver_beats is not None:
            raise UsageError("--maneuver-size and --maneuver-beats need --maneuver KIND")
        return None
    kind = args.maneuver
    size = None if args.maneuver_size is None else _maneuver_size(kind, args.maneuver_size)
    return ManeuverSpec(kind=kind, size=size, beats=args.maneuver_beats,
                        plan_model=args.plan_model)


def _fly_loop(ins, sc):
    """The designed loop; a maneuver the planner cannot plan or fly exits 2 or 4."""
    from ocp.collocation import OCPError

    from .closed_loop import ClosedLoop

    try:
        return ClosedLoop(ins, sc)
    except OCPError as e:  # ManeuverError: the plan cannot be flown
        raise _NoPlan(e) from e
    except ValueError as e:
        if sc.maneuver is None:
            raise
        raise UsageError(f"--maneuver/--plan: {e}") from e


class _NoPlan(Exception):
    def __init__(self, error):
        super().__init__(str(error))
        self.error = error


# What a closed-loop flight keeps per integrator step, generously: the plant's state (body,
# wings, sensor filters), the commanded and applied torques and their fine-grained copies.
_FLIGHT_STEP_BYTES = 96 * 8


def _check_flight_size(ins, duration: float, steps_per_beat: int) -> None:
    """--duration whose flight would not fit in memory, refused before the design's work."""
    from vifs_sym.integrators import MEMORY_SHARE, format_bytes, memory_available

    f = ins.kinematics.frequency
    beats = duration * f  # a float: --duration 1e308 makes it inf, not an OverflowError
    need = beats * steps_per_beat * _FLIGHT_STEP_BYTES
    have = memory_available()
    if have is not None and need > MEMORY_SHARE * have:
        most = MEMORY_SHARE * have / (f * steps_per_beat * _FLIGHT_STEP_BYTES)
        keeps = (f"~{format_bytes(need)}" if math.isfinite(need)
                 else "more memory than any machine has")
        raise UsageError(f"--duration {duration:g}: {beats:.4g} wingbeats at {f:g} Hz would keep "
                         f"{keeps}, more than {MEMORY_SHARE:.0%} of the "
                         f"{format_bytes(have)} of memory available; expected --duration <= "
                         f"{most:.4g} s")


def _sensors(spec: str) -> list:
    """--sensors LIST -> sensor objects with their default parameters."""
    from vifs_sym.sensors import make_sensors

    try:
        sensors = make_sensors(spec)
    except ValueError as e:  # make_sensors' refusal of the list, which names what it expects
        raise UsageError(str(e)) from e
    names = [s.name for s in sensors]
    twice = next((n for n in names if names.count(n) > 1), None)
    if twice is not None:  # the model's outputs are named by the sensor
        raise UsageError(f"--sensors {_cut(spec)!r}: {twice} named twice; expected each "
                         "sensor once")
    return sensors


def _out_dir(path):
    if path is None:
        return None
    if not path.strip():
        raise UsageError("--out: empty path; expected a directory to write into")
    out = Path(path)
    try:  # before the work, so that a bad --out fails fast, as bad input
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"--out: cannot create directory {str(out)!r}: {e.strerror}") from e
    return out


# ----------------------------------------------------------------------------------------------
# Studies: vifs sweep and vifs montecarlo (analysis.study, sweep, montecarlo; docs/studies.md)

MAX_TASKS = 100_000


def _study_options(p, default_out: str) -> None:
    g = p.add_argument_group("where and how the study runs")
    g.add_argument("--out", metavar="DIR", default=default_out,
                   help=f"the study's directory: results.csv (one row per task, written as "
                        f"each arrives), manifest.json and the plots (default {default_out})")
    g.add_argument("--workers", metavar="N", default=None, type=_positive_int(1, 1024),
                   help="worker processes of the local Dask cluster (default and most: one per "
                        "core, as many as the memory holds at ~500 MB each)")
    g.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run on an existing Dask cluster instead (tcp://HOST:PORT or "
                        "tls://HOST:PORT, e.g. tcp://host:8786; it must answer within 10 s); "
                        "its workers must have vifs-sym installed, and share VIFS_CACHE_DIR "
                        "where they share a file system")
    g.add_argument("--resume", action="store_true",
                   help="continue the study in --out: compute only the tasks without a row")


def _add_study_commands(sub, common) -> None:
    from .sweep import EVALUATIONS

    p = sub.add_parser(
        "sweep", parents=[common], help="a parameter study: a grid or random sample over "
                                        "preset fields, on Dask",
        description="Evaluate the vehicle at every point of a grid (or a random sample) over "
                    "preset fields, in parallel on a local Dask cluster (one worker per core) "
                    "or an existing one (--scheduler). Each point is one evaluation: forces "
                    "(the preset's own wingbeat), trim (hover trim: kinematics, hover power "
                    "per mass), stability (the trim, the averaged model's eigenvalues per "
                    "subsystem and their margins, the Floquet multipliers' largest modulus) or "
                    "wingbeat (the optimal free wingbeat against the best kinematics-family "
                    "one). Rows are written to DIR/results.csv as they arrive (a point that "
                    "fails is a row with its reason); an interrupted study continues with "
                    "--resume. Plots: the outputs over one varied field (lines), a heat map "
                    "over two, eigenvalue loci for stability.")
    p.add_argument("--vary", metavar="SECTION.KEY=A:B:N|V1,V2,..", action="append",
                   default=[], required=True,
                   help="a preset field to vary, in the preset's units: N points from A to B, "
                        "or the listed values (A:B with --sample: a range to draw from); "
                        "repeatable (the grid is every combination)")
    p.add_argument("--eval", dest="evaluation", default="trim", choices=list(EVALUATIONS),
                   help="what each point computes (default trim)")
    p.add_argument("--outputs", metavar="NAME,...", default=None,
                   help="the outputs to keep (default: all of the evaluation's; "
                        + "; ".join(f"{k}: {', '.join(v[:4])}{', ...' if len(v) > 4 else ''}"
                                    for k, v in EVALUATIONS.items()) + ")")
    p.add_argument("--sample", metavar="N", default=None, type=_positive_int(1, MAX_TASKS),
                   help="N random points instead of the grid, each field uniform in its range "
                        "or among its values")
    p.add_argument("--seed", metavar="N", default=0, type=_positive_int(0),
                   help="seed of --sample (default 0)")
    p.add_argument("--plot", metavar="OUTPUT", default=None,
                   help="the output to plot (default: the first kept; the heat map shows one)")
    _study_options(p, "sweep")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser(
        "montecarlo", parents=[common],
        help="closed-loop Monte Carlo of vifs fly's hover recovery, on Dask",
        description="N closed-loop flights of vifs fly's scenario (hover recovery, onboard "
                    "sensors by default), each with a random start, gust, sensor noise and "
                    "model mismatch drawn from the distributions below (one seed per run, "
                    "the draws kept in the table), flown by each controller on the same "
                    "draws. Prints the success rate (recovered, not diverged) with its 95 %% "
                    "Wilson interval and the distributions of recovery time, peak torque and "
                    "position RMS error; writes DIR/results.csv, summary.json, "
                    "montecarlo.png and DIR/worst/*.json, the worst runs, each flown again "
                    "by vifs fly --replay FILE. About 1 s per run of 1 s on a core (LQR, "
                    "compiled end to end; the MPC about 1.5 s), plus about 10 s per worker to "
                    "design the loop.")
    p.add_argument("--runs", metavar="N", default=100, type=_positive_int(1, MAX_TASKS),
                   help="random runs (default 100), each flown by every controller")
    p.add_argument("--controller", default="lqr,mpc", metavar="LIST",
                   help="comma-separated controllers: lqr, mpc (default lqr,mpc)")
    p.add_argument("--feedback", choices=["onboard", "mocap", "truth"], default="onboard",
                   help="as vifs fly (default onboard)")
    p.add_argument("--duration", metavar="S", default=1.0, type=_number(
        lambda x: 0 < x <= 10, "a number of s in (0, 10]"), help="each flight (default 1 s)")
    p.add_argument("--start-spread", metavar="K=V,...", default=None,
                   help="the start's deviations, each uniform in +-V, units as vifs fly "
                        "--start (default roll=15,pitch=15,x=5,y=5,z=5; 'none' for hover)")
    p.add_argument("--gust-spread", metavar="SPEED", default=0.3, type=_number(
        lambda x: 0 <= x <= 5, "a peak speed from 0 to 5 m/s"),
                   help="the gust's peak speed is uniform in [0, SPEED] m/s, its horizontal "
                        "direction uniform, its start uniform in 0.05-0.3 s, 50 ms long "
                        "(default 0.3; 0: no gust)")
    p.add_argument("--mismatch-spread", metavar="K=V,...", default=None,
                   help="relative changes of mass and inertia, each uniform in +-V (default "
                        "inertia=0.1; 'none' for the nominal vehicle)")
    p.add_argument("--noise", metavar="SCALE", default=1.0, type=_number(
        lambda x: 0 <= x <= 1000, "a number from 0 to 1000"),
                   help="sensor noise as a multiple of the filter's levels (default 1)")
    p.add_argument("--seed", metavar="N", default=0, type=_positive_int(0),
                   help="the study's seed; each run's is drawn from it (default 0)")
    p.add_argument("--worst", metavar="K", default=5, type=_positive_int(0, 1000),
                   help="replay files of the K worst runs per controller (default 5)")
    _study_options(p, "montecarlo")
    p.set_defaults(func=cmd_montecarlo)


# --- running a study ---------------------------------------------------------------------------


def _run(args, study, what: str):
    """run_study with the CLI's progress bar and errors; an interrupt says what is kept."""
    from .study import (
        StudyError,
        check_resume,
        check_scheduler,
        check_workers,
        default_workers,
        run_study,
    )

    try:  # bad input (workers, scheduler, a resume) is refused before anything is said
        check_workers(args.workers, args.scheduler)
        if args.scheduler is not None:
            check_scheduler(args.scheduler)
        out = _out_dir(args.out)
        if args.resume:
            check_resume(out, study)
    except StudyError as e:
        raise UsageError(str(e)) from e
    bar = _progress(args, what, unit="task")
    if not args.json:
        where = args.scheduler or f"{args.workers or default_workers()} local worker(s)"
        print(f"{PROG}: {what}: {len(study.tasks)} tasks on {where}, rows to "
              f"{out / 'results.csv'}", file=sys.stderr)
    logging.getLogger("distributed").setLevel(logging.ERROR)
    try:
        with closing(bar):
            return run_study(study, out, workers=args.workers, scheduler=args.scheduler,
                             resume=args.resume, progress=bar)
    except StudyError as e:
        raise UsageError(str(e)) from e
    except KeyboardInterrupt:
        from .study import read_table

        kept = len(read_table(out / "results.csv")[1]) if (out / "results.csv").is_file() else 0
        print(f"{PROG}: {what} stopped: {kept} of {len(study.tasks)} rows kept in "
              f"{out / 'results.csv'}; the same command with --resume computes the rest",
              file=sys.stderr)
        raise


def _vary(texts: list[str]) -> dict:
    from .sweep import parse_vary

    fields = {f"{f.section}.{f.key}": f for f in schema()}
    vary = {}
    for text in texts:
        if not text.isascii():  # parse_vary's float() would read '١٠' (see _float)
            raise UsageError(f"--vary: {_cut(text)!r} holds a character that is not ASCII; "
                             "expected SECTION.KEY=A:B:N or SECTION.KEY=V1,V2,..")
        try:
            key, spec = parse_vary(text)
        except ValueError as e:
            raise UsageError(str(e)) from e
        _check_key(key, "--vary")
        f = fields[key]
        if f.kind != "float" or f.size != 1:
            raise UsageError(f"--vary {key}: a {'list' if f.size > 1 else f.kind} field; "
                             "expected a field of one number")
        values = spec.get("values") or list(spec["range"])
        for v in values:
            if not f.lo <= v <= f.hi:
                raise UsageError(f"--vary {key}: {v:g} is out of range; expected {f.unit} "
                                 f"between {f.lo:g} and {f.hi:g}")
        if key in vary:
            raise UsageError(f"--vary {key}: given twice")
        vary[key] = spec
    return vary


def sweep_arguments(args) -> tuple[dict, str]:
    """The sweep's make_sweep arguments and the output to plot, every option checked (before
    anything is computed: a grid too large to list is refused by its size)."""
    from .sweep import chosen_outputs, grid_axes

    load_insect(args.species, args.set)  # the base vehicle: bad --species/--set first
    vary = _vary(args.vary)
    try:
        if args.sample is None:
            size = math.prod(len(a) for a in grid_axes(vary))
            if size > MAX_TASKS:
                raise UsageError(f"--vary: the grid has {size:.4g} points; expected at most "
                                 f"{MAX_TASKS} (fewer points, or --sample N)")
        outputs = chosen_outputs(args.evaluation, None if args.outputs is None else
                                 [o.strip() for o in args.outputs.split(",")])
    except ValueError as e:
        raise UsageError(str(e)) from e
    plot = args.plot or outputs[0]
    if plot not in outputs:
        raise UsageError(f"--plot: {_cut(plot)!r} is not a kept output; expected one of "
                         f"{', '.join(outputs)}")
    return {"species": args.species or DEFAULT_SPECIES, "sets": args.set, "vary": vary,
            "evaluation": args.evaluation, "outputs": outputs, "sample": args.sample,
            "seed": args.seed}, plot


def cmd_sweep(args) -> int:
    from .study_plots import eigenvalue_loci_figure, sweep_figure
    from .sweep import make_sweep

    kwargs, plot = sweep_arguments(args)
    study = make_sweep(**kwargs)
    vary = kwargs["vary"]
    r = _run(args, study, "sweep")
    written = [r.table, r.directory / "manifest.json"]
    keys = list(vary)
    written.append(save_figure(r.directory / "sweep.png",
                               sweep_figure(r.rows, keys, plot, args.sample is None), dpi=120))
    if "longitudinal_eig1_re" in study.outputs:  # stability, with the eigenvalues kept
        written.append(save_figure(r.directory / "eigenvalues.png",
                                   eigenvalue_loci_figure(r.rows, keys[0]), dpi=120))
    record = {"study": "sweep", "tasks": len(study.tasks), "computed": r.computed,
              "failed": r.failed, "wall_s": r.wall_s, "workers": r.workers,
              "directory": str(r.directory), "rows": r.rows}
    text = [f"sweep of {', '.join(keys)} ({args.evaluation}): {len(r.rows)} rows, {r.failed} "
            f"failed, {r.computed} computed now in {r.wall_s:.1f} s on {r.workers} worker(s)"]
    for row in r.rows[:20]:
        ins = "  ".join(f"{k}={row[k]:g}" for k in keys)
        val = row.get(plot)
        text.append(f"  {ins}  {plot} = "
                    + (f"{val:.5g}" if isinstance(val, float) else str(row["error"] or val)))
    if len(r.rows) > 20:
        text.append(f"  ... ({len(r.rows) - 20} more in the table)")
    text.append("wrote " + ", ".join(str(p) for p in written))
    _emit(args, record, "\n".join(text))
    return EXIT_OK


def _spread(option: str, text: str | None, known: dict, default):
    if text is None:
        return None if default is None else dict(default)
    if text.strip() == "none":
        return {}
    kv = _key_values(option, text, known)
    for k, v in kv.items():
        if v < 0:
            raise UsageError(f"{option}: {k} = {v:g}; expected a spread >= 0")
    return kv


def montecarlo_arguments(args) -> dict:
    """The Monte Carlo's make_montecarlo arguments, every option checked."""
    from .closed_loop import START_UNITS

    require_thorax_kinematics(load_insect(args.species, args.set))
    controllers = [c.strip() for c in args.controller.split(",")]
    for c in controllers:
        if c not in ("lqr", "mpc"):
            raise UsageError(f"--controller: {_cut(c)!r}; expected lqr, mpc or both (lqr,mpc)")
    if len(set(controllers)) != len(controllers):
        raise UsageError(f"--controller: {args.controller!r} names a controller twice")
    start = _spread("--start-spread", args.start_spread,
                    {n: f"a spread in {u}" for n, (_, u) in START_UNITS.items()}, None)
    for k, v in (start or {}).items():
        limit = _START_LIMITS[k]
        if v > limit:
            raise UsageError(f"--start-spread: {k} = {v:g}; expected at most {limit:g}")
    mismatch = _spread("--mismatch-spread", args.mismatch_spread,
                       {k: "a relative change" for k in ("mass", "inertia")}, None)
    for k, v in (mismatch or {}).items():
        if not v < 0.5:
            raise UsageError(f"--mismatch-spread: {k} = {v:g}; expected a relative change "
                             "below 0.5")
    if args.runs * len(controllers) > MAX_TASKS:
        raise UsageError(f"--runs {args.runs} x {len(controllers)} controllers is "
                         f"{args.runs * len(controllers)} flights; expected at most {MAX_TASKS}")
    return {"species": args.species or DEFAULT_SPECIES, "sets": args.set, "runs": args.runs,
            "controllers": controllers, "feedback": args.feedback, "duration": args.duration,
            "seed": args.seed, "start_spread": start, "gust_speed": args.gust_spread,
            "mismatch_spread": mismatch, "noise_scale": args.noise}


def cmd_montecarlo(args) -> int:
    from .montecarlo import format_summary, make_montecarlo, replay_record, summarize, worst
    from .study_plots import montecarlo_figure

    kwargs = montecarlo_arguments(args)
    controllers = kwargs["controllers"]
    study = make_montecarlo(**kwargs)
    r = _run(args, study, "montecarlo")
    summary = summarize(r.rows)
    worst_dir = r.directory / "worst"
    written = [r.table, r.directory / "manifest.json"]
    replays = []
    if args.worst:
        worst_dir.mkdir(exist_ok=True)
        for c in controllers:
            for row in worst(r.rows, c, args.worst):
                path = worst_dir / f"{c}_run{row['run']}.json"
                write_json(path, {**replay_record(row, study.setup),
                                  "row": {k: row[k] for k in study.columns}})
                replays.append(str(path))
    written.append(write_json(r.directory / "summary.json",
                              {"summary": summary, "distributions": study.describe,
                               "worst": replays}))
    written.append(save_figure(r.directory / "montecarlo.png",
                               montecarlo_figure(r.rows, study.setup), dpi=120))
    record = {"study": "montecarlo", "runs": args.runs, "tasks": len(study.tasks),
              "computed": r.computed, "failed": r.failed, "wall_s": r.wall_s,
              "workers": r.workers, "directory": str(r.directory), "summary": summary,
              "worst": replays}
    text = (f"Monte Carlo: {args.runs} runs x {', '.join(controllers)} ({args.feedback} "
            f"feedback, {args.duration:g} s each): {r.computed} flown now in {r.wall_s:.1f} s "
            f"on {r.workers} worker(s)\n" + format_summary(summary)
            + (f"\nworst runs: vifs fly --replay {replays[0]} (and {len(replays) - 1} more in "
               f"{worst_dir})" if replays else "")
            + "\nwrote " + ", ".join(str(p) for p in written))
    _emit(args, record, text)
    return EXIT_OK


# What a replay file (analysis.montecarlo.replay_record, written as worst/*.json) holds: each
# key and the JSON type of its value; a task's start_*, mismatch_* and gust_* keys are numbers
_REPLAY_KEYS = {"format": str, "species": str, "set": list, "setup": dict, "task": dict}
_REPLAY_SETUP = {"feedback": str, "duration_s": float, "noise_scale": float}
_REPLAY_TASK = {"task": int, "run": int, "controller": str, "seed": int}
_REPLAY_GUST = ("gust_speed_m_s", "gust_heading_deg", "gust_start_s")


def load_replay(path: str) -> tuple:
    """(insect, Scenario) of a replay file of vifs montecarlo: checked against what
    replay_record writes (_replay_schema), then by the checks of the options it replays
    (--species and --set, --start, --gust, --mismatch, --noise, --duration, --seed), before
    analysis.montecarlo.scenario_of rebuilds the run. One UsageError names the key."""
    from vifs_sym.params import read_json

    from .montecarlo import scenario_of

    if not os.path.isfile(path):  # False too for a name the OS cannot take
        raise UsageError(f"--replay: {_cut(path)!r} is not a file; expected a worst/*.json of "
                         "vifs montecarlo")
    rec = read_json(Path(path), "--replay", expected="a worst/*.json of vifs montecarlo")

    def refuse(key: str, what: str):
        return UsageError(f"--replay: {_cut(path)!r}: {key} {what}")

    _replay_schema(rec, refuse)
    try:  # as --species and --set
        ins = load_insect(rec["species"], [tuple(item) for item in rec["set"]])
        require_thorax_kinematics(ins)
    except (UsageError, ParameterError) as e:
        raise refuse("species, set", f"are not usable: {e}") from None
    _replay_options(ins, rec["task"], rec["setup"], refuse)
    try:
        sc = scenario_of(rec["task"], rec["setup"])
        sc.check()  # the controller and the feedback
    except ValueError as e:
        raise refuse("task", f"is not usable: {e}") from None
    return ins, sc


def _replay_schema(rec, refuse) -> None:
    """A replay record's keys and the types of their values, as replay_record writes them."""
    from .montecarlo import REPLAY_FORMAT

    if not isinstance(rec, dict):
        raise refuse("the file", f"holds a {type(rec).__name__}; expected a JSON object (a "
                                 "worst/*.json of vifs montecarlo)")
    if rec.get("format") != REPLAY_FORMAT:
        raise refuse("format", f"= {_cut(repr(rec.get('format')))}; expected "
                               f"{REPLAY_FORMAT!r}")
    _replay_keys(rec, "", _REPLAY_KEYS, ("row",), refuse)  # row: the table's, for reference
    setup, task = rec["setup"], rec["task"]
    # setup's species and sets: the study's, which the record's species and set repeat
    _replay_keys(setup, "setup.", _REPLAY_SETUP, ("species", "sets"), refuse)
    numbers = [k for k in task if k.startswith(("start_", "mismatch_")) or k in _REPLAY_GUST]
    _replay_keys(task, "task.", {**_REPLAY_TASK, **dict.fromkeys(numbers, float)}, (), refuse)
    missing = [k for k in _REPLAY_GUST if k not in task]
    if missing and len(missing) < len(_REPLAY_GUST):
        raise refuse(f"task.{missing[0]}", f"is missing; expected {', '.join(_REPLAY_GUST)} "
                                           "together")
    for i, item in enumerate(rec["set"]):
        if not (isinstance(item, list) and len(item) == 2 and isinstance(item[0], str)):
            raise refuse(f"set[{i}]", f"= {_cut(repr(item))}; expected [\"SECTION.KEY\", "
                                      "VALUE]")


def _replay_options(ins, task: dict, setup: dict, refuse) -> None:
    """The replayed numbers through the checks of the options they replay, each given the
    option's text for the value (repr: the same float back)."""
    from .closed_loop import Scenario
    from .montecarlo import GUST_DURATION

    def options(prefix: str) -> str:  # the task's values as the option's K=V,... text
        return ",".join(f"{k[len(prefix):]}={v!r}" for k, v in task.items()
                        if k.startswith(prefix))

    def duration(text: str):  # vifs fly's --duration: the number, then the flight's memory
        _check_flight_size(ins, _positive(text), Scenario.steps_per_beat)

    gust = (f"speed={task['gust_speed_m_s']!r},start={task['gust_start_s']!r},"
            f"duration={GUST_DURATION!r}" if "gust_speed_m_s" in task else "")
    for key, check, text in (("task.start_*", _start, options("start_")),
                             ("task.mismatch_*", _mismatch, options("mismatch_")),
                             ("task.gust_*", _gust, gust),
                             ("setup.noise_scale", _noise_scale, repr(setup["noise_scale"])),
                             ("setup.duration_s", duration, repr(setup["duration_s"])),
                             ("task.seed", _positive_int(0), repr(task["seed"]))):
        try:
            if text:
                check(text)
        except (UsageError, argparse.ArgumentTypeError) as e:
            raise refuse(key, f"is not usable: {e}") from None
    if gust and task["gust_speed_m_s"] < 0:  # a Monte Carlo gust's peak: its heading its way
        raise refuse("task.gust_speed_m_s", f"= {task['gust_speed_m_s']!r}; expected a peak "
                                            "speed >= 0 m/s (gust_heading_deg gives its way)")


def _replay_keys(record: dict, where: str, keys: dict, optional: tuple, refuse) -> None:
    """Every key of `keys` in `record`, of its type (float: a finite number; int: one >= 0),
    and no other key but the `optional` ones."""
    for key in record:
        if key not in keys and key not in optional:
            raise refuse(f"{where}{_cut(key)}", f"is not a key of a replay file; expected "
                                                f"{', '.join(keys)}")
    names = {str: "a string", list: "a list", dict: "an object", int: "an integer >= 0",
             float: "a finite number"}
    for key, kind in keys.items():
        if key not in record:
            raise refuse(f"{where}{key}", f"is missing; expected {names[kind]}")
        v = record[key]
        if kind in (int, float):
            ok = isinstance(v, int | float) and not isinstance(v, bool)
            if ok and kind is int:
                ok = isinstance(v, int) and v >= 0
            elif ok:
                try:
                    ok = math.isfinite(v)
                except OverflowError:  # an integer past any float
                    ok = False
        else:
            ok = isinstance(v, kind)
        if not ok:
            raise refuse(f"{where}{key}", f"= {_cut(repr(v))}; expected {names[kind]}")


# ----------------------------------------------------------------------------------------------
# Parser


def _positive_int(minimum: int, maximum: int | None = None, why: str = ""):
    """argparse type: an integer in [minimum, maximum]; `why` says what the upper bound
    protects (time or memory), in the message that refuses a larger one."""
    def parse(text: str) -> int:
        try:
            n = _int(text)
        except ValueError:  # also an integer of more than 4300 digits
            raise argparse.ArgumentTypeError(f"{_cut(text)!r} is not an integer") from None
        if n < minimum:
            raise argparse.ArgumentTypeError(
                f"{_cut(n)} is too small; expected an integer >= {minimum}")
        if maximum is not None and n > maximum:
            raise argparse.ArgumentTypeError(
                f"{_cut(n)} is too large; expected an integer from {minimum} to {maximum}"
                + (f" ({why})" if why else ""))
        return n
    parse.__name__ = "integer"
    return parse


def _number(accept, expected: str):
    """argparse type: a finite float that accept(x) takes; else one line with `expected`."""
    def parse(text: str) -> float:
        try:
            x = _float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{_cut(text)!r} is not a number; expected "
                                             f"{expected}") from None
        if not (math.isfinite(x) and accept(x)):
            raise argparse.ArgumentTypeError(f"{_cut(text)} is not usable; expected {expected}")
        return x
    parse.__name__ = "number"
    return parse


_positive = _number(lambda x: x > 0, "a finite number > 0")
# The highest start above the ground (m): the optic flow that a sensor sees falls as 1 / height,
# at 10 m to 1 % of its value at the default 10 cm; past that a height only loses digits
# (1e308 m gave a clearance of "inf cm")
MAX_HEIGHT = 10.0
_height = _number(lambda x: 0 < x <= MAX_HEIGHT, f"a height in m, > 0 and at most {MAX_HEIGHT:g}")
# --noise of vifs fly, and of a replay's noise scale
_noise_scale = _number(lambda x: 0 <= x <= 1000, "a number from 0 to 1000, a multiple of the "
                                                 "noise levels the filter is tuned for")


# Upper bounds of the size options, each with what it protects. Measured on the 2-core
# development machine (blowfly): a trim costs ~35 ms and ~0.7 MB per quadrature phase (768
# phases: 27 s, 0.6 GB); the periodic orbit ~35 ms and ~3 MB per RK4 step (640 steps: 22 s,
# 2 GB); the forces quadrature ~3.5 kB per phase and is converged to 1e-12 at 4096 phases.
MAX_FORCE_PHASES = 65536
MAX_TRIM_PHASES = 1024
MAX_ORBIT_STEPS = 640
# the horizon that the minimum-time maneuver search goes up to (ocp.maneuver_search's n_max)
MAX_MANEUVER_BEATS = 400
MAX_WINGBEAT_INTERVALS = 200
# the largest --size of a maneuver: two full turns; a metre sideways or up
_MANEUVER_SIZE = {"yaw": (720.0, "deg"), "hop": (1000.0, "mm"), "climb": (1000.0, "mm"),
                  "saccade": (1000.0, "mm")}


def _trim_options(p) -> None:
    p.add_argument("--phases", default=48, metavar="N", type=_positive_int(
        4, MAX_TRIM_PHASES, "the trim's time and memory grow with the phases, about 35 ms and "
                            "0.7 MB each; the default 48 resolves the wingbeat mean"),
                   help="quadrature phases per wingbeat of the averaged model (default 48, at "
                        f"most {MAX_TRIM_PHASES})")
    p.add_argument("--steps-per-beat", default=40, metavar="N", type=_positive_int(
        4, MAX_ORBIT_STEPS, "the periodic orbit's Newton Jacobian grows with the steps, about 3 MB "
                            "each"),
                   help="RK4 steps per wingbeat of the full periodic orbit (default 40, at most "
                        f"{MAX_ORBIT_STEPS})")


def _speed_option(p, what: str) -> None:
    p.add_argument("--speed", default=0.0, metavar="M_S", type=_number(
        lambda x: 0 <= x <= MAX_SPEED, f"an airspeed in m/s from 0 to {MAX_SPEED:g}"),
        help=f"airspeed in m/s {what}; the air comes from ahead (the vehicle in a headwind)")


def _speeds(text: str) -> list[float]:
    """argparse type of --speeds: 'A:B:N' (N >= 2 from A to B) or 'U1,U2,...', each 0..50."""
    try:
        if ":" in text:
            a, b, n = text.split(":")
            n = _int(n)
            if not 2 <= n <= 200:
                raise ValueError
            values = np.linspace(_float(a), _float(b), n).tolist()
        else:
            values = [_float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{_cut(text)!r} is not usable; expected A:B:N (2 to 200 speeds from A to B, m/s) "
            "or U1,U2,...") from None
    if not values or not all(math.isfinite(v) and 0 <= v <= MAX_SPEED for v in values):
        raise argparse.ArgumentTypeError(
            f"{_cut(text)!r} is not usable; expected airspeeds in m/s from 0 to {MAX_SPEED:g}")
    return values


def build_parser() -> argparse.ArgumentParser:
    presets = ", ".join(list_presets())
    common = _Parser(add_help=False)
    g = common.add_argument_group("common options")
    g.add_argument("--species", metavar="NAME_OR_TOML", default=None,
                   help=f"a preset name (one of: {presets}; default {DEFAULT_SPECIES}) or the "
                        "path of a TOML file of the same form")
    g.add_argument("--set", metavar="SECTION.KEY=VALUE", action="append", default=[],
                   type=parse_set,
                   help="change one preset parameter, in the preset's units, e.g. "
                        "kinematics.stroke_amplitude_deg=110 or wing.length_mm=12; repeatable. "
                        "VALUE is a TOML value: 12, true, [0, 0, 1], dickinson1999")
    g.add_argument("--json", action="store_true",
                   help="print one JSON object on stdout and nothing else there; each "
                        "number's key ends in its unit (_N, _Nm, _W, _m, _s, _rad, _deg, _m_s, "
                        "_Hz, ...; counts and ratios have none)")
    g.add_argument("--debug", action="store_true",
                   help="on an error, print the full traceback on stderr (for a bug report)")
    g.add_argument("--progress", action="store_true",
                   help="progress bars on stderr for long work even under --json or when "
                        "stderr is not a terminal (by default: on a terminal, text output)")

    parser = _Parser(
        prog=PROG,
        description="vifs: the Virtual Insect Flight Simulator (CasADi symbolic models of "
                    "flapping-wing flight, after Deng, Schenato, Wu & Sastry).",
        epilog="Run 'vifs COMMAND --help' for a command's options. Exit codes: 0 success, "
               "1 a file could not be written, 2 bad input (one line naming the option or "
               "parameter, the value and what is expected), 3 simulation diverged, 4 no "
               "solution (trim, wingbeat, maneuver), 70 internal error: a bug (rerun with "
               "--debug for the traceback), 130 interrupted, 143 terminated (SIGTERM; 129 "
               "SIGHUP).",
    )
    from vifs_sym import __version__
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser(
        "species", parents=[common], help="list the presets, or show one's parameters",
        description="Without NAME: list the presets with their descriptions. With NAME (or "
                    "--species, or any --set): every parameter in the preset's units, as a TOML "
                    "file that --species accepts back; --json gives the same as a dict.")
    p.add_argument("name", nargs="?", metavar="NAME", help="preset name or TOML file to show")
    p.set_defaults(func=cmd_species)

    p = sub.add_parser(
        "forces", parents=[common], help="force, torque and power budget of one hovering wingbeat",
        description="At hover (body at rest, pitched so that the stroke plane is horizontal, in "
                    "the preset's air) with the preset's "
                    "nominal wing kinematics (changed by --set), sample one wingbeat at --phases "
                    "equally spaced phases and report the wingbeat mean and the peak |.| of the "
                    "body-frame aerodynamic force and torque, lift and drag per wing, "
                    "aerodynamic and actuator power, the aerodynamic hinge torques and the "
                    "actuator input torques; the mean vertical force over the weight; and "
                    "whether the peak actuator input and the peak aerodynamic stroke-hinge "
                    "torque are inside the actuator's torque limit. In a free stream (--speed, "
                    "or a wind): its advance ratio and the mean force in the stream's axes; "
                    "--body-pitch tilts the body, and the stroke plane with it, against the "
                    "stream (forward flight as CFD and experiments pose it). Table units: mN, "
                    "uN m, mW.")
    p.add_argument("--phases", default=256, metavar="N", type=_positive_int(
        2, MAX_FORCE_PHASES, "past a few thousand phases the means change at round-off only, "
                             "and each phase takes ~3.5 kB"),
                   help=f"phases per wingbeat in the quadrature (default 256, at most "
                        f"{MAX_FORCE_PHASES})")
    p.add_argument("--kinematics", default=None, metavar="FILE",
                   help="measured wing kinematics instead of the preset's: a TOML file of "
                        "Fourier coefficients per wing and angle, or a time series fitted by "
                        "one (format: docs/kinematics.md), or a shipped set by name: "
                        "drosophila_fry2005 (Fry et al. 2005)")
    _speed_option(p, "of the free stream (default 0: hover); the table then gives the "
                     "advance ratio J and the force in the stream's axes (thrust, side, lift)")
    p.add_argument("--body-pitch", default=None, metavar="DEG", type=_number(
        lambda x: abs(x) <= 90, "a body pitch in deg from -90 to 90 (+ nose down)"),
        help="hold the body at this pitch (deg, + nose down, as every attitude in vifs) "
             "instead of the hover attitude (pitched nose-up by body.stroke_plane_angle_deg, "
             "stroke plane horizontal); the stroke plane is then tilted "
             "DEG + body.stroke_plane_angle_deg forward of the horizontal free stream")
    p.set_defaults(func=cmd_forces)

    p = sub.add_parser(
        "fit-kinematics", parents=[common],
        help="the kinematics family fitted to a measured wingbeat",
        description="Fit the ten-parameter kinematics family (stroke amplitude, offset and "
                    "shape; mid-stroke angle of attack, rotation shape, timing and offset; "
                    "deviation amplitude, phase and offset, oval or figure-eight path) to each "
                    "wing of a measured wingbeat by least squares, and compare the forces of "
                    "the fit with the series' on the --species vehicle. Prints the fit as a "
                    "preset's [kinematics] keys, for trim and control design.")
    p.add_argument("file", metavar="FILE", help="a kinematics file (docs/kinematics.md) or a "
                                                "shipped set: drosophila_fry2005")
    p.add_argument("--phases", default=256, metavar="N", type=_positive_int(
        2, MAX_FORCE_PHASES, "past a few thousand phases the means change at round-off only"),
                   help="phases per wingbeat of the force quadrature (default 256)")
    p.set_defaults(func=cmd_fit_kinematics)

    p = sub.add_parser(
        "simulate", parents=[common], help="open-loop free flight from rest",
        description="Free flight from rest (level, still) with the nominal wing kinematics "
                    "(changed by --set) held fixed: RK4 at a fixed step, compiled to C unless "
                    "--no-compile. Prints the wingbeat-mean forces, torques and powers of the "
                    "first and the last wingbeat and the final body state. Open-loop hover is "
                    "unstable, so over more than a few wingbeats the body tips over; a run that "
                    "reaches pitch +-90 deg (where Euler angles are singular) stops with exit "
                    "code 3.")
    p.add_argument("--beats", type=_positive_int(1), default=10, metavar="N",
                   help="number of wingbeats (default 10; a run whose states and outputs would "
                        "take more than half the memory available is refused up front)")
    p.add_argument("--steps-per-beat", default=40, metavar="N", type=_positive_int(
        1, MAX_STEPS_PER_BEAT, "the wingbeat is built with every step, ~18 kB each, and is "
                               "converged long before"),
                   help=f"integrator steps per wingbeat (default 40, at most "
                        f"{MAX_STEPS_PER_BEAT})")
    p.add_argument("--no-compile", action="store_true",
                   help="run in CasADi's virtual machine instead of compiled C (same numbers, "
                        "slower, no C compiler needed)")
    p.add_argument("--sensors", metavar="LIST", default=None,
                   help="fly with these sensors inside the compiled model: a comma-separated "
                        "list of ocelli, compass, halteres, optic_flow, or 'all'; their outputs "
                        "go to the data and to sensors.png")
    p.add_argument("--noise-seed", type=_positive_int(0), default=None, metavar="SEED",
                   help="add each sensor's measurement noise, reproducibly for SEED (>= 0; "
                        "needs --sensors)")
    p.add_argument("--height", type=_height, default=0.1, metavar="M",
                   help="initial height above the (flat) ground in m (default 0.1, at most "
                        f"{MAX_HEIGHT:g}), which the optic-flow sensor sees")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="write wingbeat.png (reference Fig. 7 over the last two wingbeats), "
                        "trajectory.png, simulation.npz (t, x, y, state_names, output_names) and "
                        "summary.json (what --json prints) into DIR, created if missing; each "
                        "file atomically")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser(
        "trim", parents=[common], help="hover trim: wing kinematics and attitude that hover",
        description="The kinematic parameters (amplitude, offset, mid-stroke angle of attack, "
                    "rotation timing per wing) and body attitude at which the wingbeat-averaged "
                    "model hovers, closest to the preset's nominal kinematics, with the actuator "
                    "input inside its torque limit at every phase and the stroke inside its "
                    "mechanical range; then the periodic hover orbit of the full flapping model "
                    "near it. With --speed: steady level forward flight at that airspeed instead, "
                    "the rotation offsets free too and the least actuator power chosen. Exit "
                    "code 4 when no trim exists.")
    _trim_options(p)
    _speed_option(p, "of steady level forward flight (default 0: hover)")
    p.set_defaults(func=cmd_trim)

    p = sub.add_parser(
        "power-curve", parents=[common], help="forward-flight trim and power over airspeed",
        description="Trim steady level forward flight at each airspeed (the hover controls, "
                    "each wing's rotation offset and the body attitude free, the least "
                    "actuator power chosen, warm-started from the previous speed) and report "
                    "the aerodynamic and actuator power, the attitude, the kinematics and the "
                    "advance ratio J = U / (2 Phi f R). A speed without a trim is a row with "
                    "its reason. --no-torque-limit: what the aerodynamics ask of an unbounded "
                    "thorax (the peak input is still reported against the limit). With --out: "
                    "power_curve.json and power_curve.png. Exit code 4 when no speed trims.")
    p.add_argument("--speeds", default="0:4.5:10", metavar="A:B:N|U1,U2,..",
                   type=_speeds, help="airspeeds in m/s: N from A to B, or a list (default "
                                      "0:4.5:10)")
    p.add_argument("--no-torque-limit", action="store_true",
                   help="leave the actuator input unbounded (report it against the limit)")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="directory for power_curve.json and power_curve.png")
    p.add_argument("--phases", default=48, metavar="N", type=_positive_int(
        4, MAX_TRIM_PHASES, "the trim's time and memory grow with the phases"),
                   help="quadrature phases per wingbeat of the averaged model (default 48)")
    p.set_defaults(func=cmd_power_curve)

    p = sub.add_parser(
        "stability", parents=[common], help="modes of hover and Floquet multipliers",
        description="Trim, linearise the averaged model (exact Jacobians), and report its "
                    "eigenvalues and modes (natural frequency, damping ratio, time to double or "
                    "halve, dominant states) for the longitudinal and lateral subsystems, A and "
                    "B with their state and input names, and the Floquet multipliers of the full "
                    "model's periodic hover orbit beside exp(lambda T). --out DIR writes "
                    "eigenvalues.png, modes.png, bode_actuator.png, bode_vehicle.png and "
                    "stability.json. With --speed: about steady level forward flight at that "
                    "airspeed instead (vifs trim --speed). Exit code 4 when no trim exists.")
    _trim_options(p)
    _speed_option(p, "of steady level forward flight (default 0: hover)")
    p.add_argument("--out", metavar="DIR", default=None, help="write the plots and JSON here")
    p.set_defaults(func=cmd_stability)

    p = sub.add_parser(
        "terrain", parents=[common], help="terrain following by optic flow (Fig. 17)",
        description="The reference's Fig. 17: the insect flies over textured ground with a bump "
                    "and holds its clearance with the two-threshold optic-flow rule (climb above "
                    "the upper threshold, descend below the lower). Flown by the full flapping "
                    "model with its actuators and the optic flow sensor, under an LQR on the "
                    "one-wingbeat map that tracks the speed and the commanded climb rate "
                    "(seconds once its plant is compiled; the first run compiles it); --guided "
                    "flies a kinematic guided body instead (constant speed, "
                    "level attitude, first-order climb rate). Exit code 3 if it hits the "
                    "ground.")
    p.add_argument("--speed", default=0.5, metavar="M_S", type=_number(
        lambda x: 0.05 <= x <= 10.0,
        "a speed from 0.05 to 10 m/s: the two-threshold rule is calibrated on the optic flow "
        "at this speed, and below ~0.02 m/s the default texture's flow no longer falls with "
        "height; 10 m/s is past any insect's top speed"),
                   help="forward speed in m/s (default 0.5; 0.05 to 10)")
    p.add_argument("--height", type=_height, default=0.10, metavar="M",
                   help=f"starting height in m (default 0.10, at most {MAX_HEIGHT:g})")
    p.add_argument("--guided", action="store_true",
                   help="fly the kinematic guided body, not the flapping model")
    p.add_argument("--compile", action="store_true",
                   help="with --guided (refused without it: the flapping model's flight is "
                        "always compiled): compile the wingbeat to C (a few seconds; the VM is "
                        "faster for one run)")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="write terrain.png (profile and height; flow and thresholds) and "
                        "terrain.json")
    p.set_defaults(func=cmd_terrain)

    p = sub.add_parser(
        "wingbeat", parents=[common], help="optimal hovering wingbeat (direct collocation)",
        description="The actuator inputs of both wings over one periodic wingbeat, through the "
                    "thorax dynamics with the aerodynamic load fed back, that hover (mean lift = "
                    "weight, other mean forces and torques zero) inside the torque limit and the "
                    "stroke range at least cost; beside it the best wingbeat of the kinematics "
                    "family. Both are verified by re-simulation in the compiled integrator. "
                    "--out DIR writes wingbeat_optimal.png and .json. Exit code 4 when no "
                    "hovering wingbeat exists.")
    p.add_argument("--objective", default="positive_power",
                   choices=["positive_power", "aero_power", "input_energy"],
                   help="mean positive actuator power (smoothed; default), mean aerodynamic "
                        "power, or input energy")
    p.add_argument("--intervals", default=40, metavar="N", type=_positive_int(
        4, MAX_WINGBEAT_INTERVALS, "the study solves at N and refines at 2N intervals: "
                                   "160 take about 80 s, and the time grows faster than N"),
                   help="collocation intervals over the wingbeat (default 40, at most "
                        f"{MAX_WINGBEAT_INTERVALS})")
    p.add_argument("--out", metavar="DIR", default=None, help="write the plot and JSON here")
    p.set_defaults(func=cmd_wingbeat)

    p = sub.add_parser(
        "maneuver", parents=[common], help="optimal maneuver from hover to hover",
        description="A yaw turn (default 90 deg), a lateral hop, a climb (default three wing "
                    "lengths) or a saccade (forward, default three wing lengths, with a 90 deg "
                    "turn) from hover to hover, on the wingbeat-averaged model with the wing "
                    "kinematics held once per wingbeat, inside the torque limit, the stroke "
                    "range and the parameter ranges: in minimum time (whole wingbeats), or at "
                    "minimum effort in --beats wingbeats. The optimum is re-simulated, and its "
                    "per-wingbeat kinematics are played open loop on the full flapping model; "
                    "the report says how far that ends from the averaged prediction. "
                    "In minimum time a climb takes about 15 s, a hop about 80 s, a 90 deg "
                    "turn about 6 min and a saccade about 7 min (2-core machine; the first run "
                    "for a vehicle compiles its model, about 2 min); --beats is quicker. "
                    "--out DIR writes maneuver_KIND.png and .json. Exit code 4 when the "
                    "maneuver cannot be flown (the message names the constraint).")
    p.add_argument("--kind", required=True, choices=["yaw", "hop", "climb", "saccade"],
                   help="yaw: turn to the left; hop: sideways to the left; climb: up; saccade: "
                        "forward with a 90 deg turn to the left on the way")
    p.add_argument("--size", default=None, metavar="X",
                   type=_number(lambda x: x != 0, "a finite nonzero number (deg for yaw, mm "
                                                  "for hop, climb and saccade)"),
                   help="the turn in deg (yaw, at most 720) or the distance in mm (hop, "
                        "climb, saccade, at most 1000); negative for the other way")
    p.add_argument("--beats", default=None, metavar="N", type=_positive_int(
        1, MAX_MANEUVER_BEATS, "the horizon the minimum-time search goes up to; the NLP grows "
                               "with every wingbeat"),
                   help="fly it in N wingbeats at minimum effort instead of minimum time (at "
                        f"most {MAX_MANEUVER_BEATS})")
    p.add_argument("--out", metavar="DIR", default=None, help="write the plot and JSON here")
    p.set_defaults(func=cmd_maneuver)

    from .controllers import CONTROLLERS  # light: the controllers' modules load when built

    p = sub.add_parser(
        "fly", parents=[common],
        help="closed-loop flight: hover recovery or a planned maneuver under LQR, linear MPC "
             "or nonlinear MPC",
        description="The main job: the full flapping model with its actuators (flown through "
                    "the wing-trajectory generator) and sensors, from a disturbed start, "
                    "controlled once per wingbeat by an LQR, a linear MPC or a nonlinear MPC "
                    "designed on the exact one-wingbeat map (or the averaged model), fed by a "
                    "Kalman filter on the onboard sensors (ocelli, halteres, compass, optic "
                    "flow), plus motion capture, or by the true state. Prints the recovery "
                    "time, final and peak "
                    "errors, peak torque against the limit, saturated time, power, estimation "
                    "errors and the speed. Designing the loop takes about 8 s (linearising the "
                    "wingbeat map through the sensors; kept in the cache, so a later run loads "
                    "it in well under a second), and the first run compiles the plant "
                    "(10-30 s, cached). --out DIR writes flight.png, path.png, commands.png, "
                    "estimates.png (not with --feedback truth: nothing is estimated), "
                    "flight.npz and "
                    "flight.json. Exit code 3 if the simulation diverges (the "
                    "data up to then is still written).")
    p.add_argument("--controller", choices=list(CONTROLLERS), default="mpc",
                   help="; ".join(f"{n}: {c.help}" for n, c in CONTROLLERS.items())
                        + " (default: mpc)")
    p.add_argument("--maneuver", default=None, choices=["climb", "yaw", "hop", "saccade"],
                   help="track a planned maneuver (ocp.maneuver, planned first; with "
                        "--controller lqr or nmpc): the report gives the tracking error "
                        "against the plan")
    p.add_argument("--maneuver-size", default=None, metavar="X", type=_number(
        lambda x: x != 0, "a finite nonzero number (deg for yaw, mm otherwise)"),
                   help="the maneuver's size in deg (yaw) or mm (hop, climb, and a saccade's "
                        "forward distance; default: the planner's)")
    p.add_argument("--maneuver-beats", default=None, metavar="N", type=_positive_int(
        1, 400, "the planner's horizon"),
                   help="plan the maneuver at minimum effort in N wingbeats (default: minimum "
                        "time; a 33 mm climb plans in about 30 s, a 90 deg turn in minutes). On "
                        "the exact map a 30 deg turn flies inside the torque limit in 45 "
                        "wingbeats (not in 30), the saccade in 100 (in 80 it needs ~5 %% "
                        "more than the limit; not in 40 or 60)")
    p.add_argument("--plan", default=None, metavar="FILE",
                   help="track the plan in FILE (maneuver_KIND.json of vifs maneuver --out) "
                        "instead of planning one")
    p.add_argument("--plan-model", default="exact", choices=["exact", "averaged"],
                   help="what the loop tracks: the plan re-solved on the exact one-wingbeat "
                        "map near the planner's, in its wingbeats (default; ocp.exact_plan: "
                        "about 2 s for a 5 mm climb in 30 wingbeats, 2-4 min for a 30 deg turn or "
                        "the saccade; the report gives its open-loop end error and peak "
                        "torque, and warns where it needs more than the torque limit), or the "
                        "planner's averaged plan projected onto the 6 control axes (not "
                        "flyable for turns of 30 deg and more)")
    p.add_argument("--prediction-model", default="wingbeat", choices=["wingbeat", "averaged"],
                   help="the NMPC's prediction model: the exact one-wingbeat map (default) or "
                        "the averaged model's sensitivities on the exact map's values")
    p.add_argument("--design", choices=["wingbeat", "averaged"], default="wingbeat",
                   help="the controller's model: the exact one-wingbeat map (default) or the "
                        "averaged model (wrong laterally; for comparison)")
    p.add_argument("--feedback", choices=["onboard", "mocap", "truth"], default="onboard",
                   help="onboard sensors only (default; position is not observed), with motion "
                        "capture of the position (0.1 mm, 2 ms latency), or the true state")
    p.add_argument("--duration", type=_positive, default=1.0, metavar="S",
                   help="simulated time in s (default 1; with a maneuver, the plan and then "
                        "hover at its end state)")
    p.add_argument("--start", default=None, metavar="K=V,...",
                   help="the disturbed start, as deviations from hover: roll, pitch, yaw in "
                        "deg, x, y, z in mm, vx, vy, vz in cm/s, wx, wy, wz in rad/s "
                        f"(default {_DEFAULT_START}; hover with a maneuver)")
    p.add_argument("--gust", default=None, metavar="SPEED|K=V,...",
                   help="a 1 - cosine gust: its peak speed in m/s (sideways, from 0.1 s for "
                        "50 ms), or speed=..,direction=x|y|z,start=..,duration=..")
    p.add_argument("--mismatch", default=None, metavar="X|K=V,...",
                   help="the simulated vehicle differs from the one the controller was "
                        "designed for: X (e.g. 0.1) makes it X heavier, with X more inertia "
                        "and a thorax of X less quality factor; or give relative changes as "
                        "mass=..,inertia=..,quality_factor=..,resonance=.. (the resonance "
                        "only by name: 10 %% off it the blowfly cannot hover)")
    p.add_argument("--noise", type=_noise_scale, default=1.0, metavar="SCALE",
                   help="sensor noise, as a multiple of the levels the filter is tuned for "
                        "(default 1; 0 for none; at most 1000)")
    p.add_argument("--seed", type=_positive_int(0), default=0, metavar="N",
                   help="seed of the sensor noise drawn in the loop (default 0)")
    p.add_argument("--replay", metavar="FILE", default=None,
                   help="fly a run of vifs montecarlo again (a worst/*.json file): its "
                        "vehicle, controller, start, gust, mismatch, noise and seed, exactly; "
                        "the scenario options above are then not given")
    p.add_argument("--out", metavar="DIR", default=None, help="write the plots and data here")
    p.set_defaults(func=cmd_fly, replayed_defaults={k: p.get_default(k) for k in _REPLAYED})

    _add_study_commands(sub, common)
    parser.commands = list(sub.choices)  # what bare `vifs` lists
    return parser


def _one_line(e: BaseException, limit: int | None = None) -> str:
    text = " ".join(str(e).split()) or type(e).__name__
    return text if limit is None or len(text) <= limit else text[:limit - 3] + "..."


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"{PROG}: warning: {_one_line(message)}", file=sys.stderr)


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised wherever the program is, as Ctrl-C raises KeyboardInterrupt:
    the cleanup that an interrupt runs (atomic writers, the compile cache) runs for these too.
    The default action of these signals ends the process on the spot, leaving its temporary
    files behind."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


_signalled: list[int] = []  # the stopping signals that reached the running main(), in order


def _stop(signum, frame):
    _signalled.append(signum)
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Terminated(signum)


def _stopped(signum: int) -> tuple[str, int]:
    """The line and the exit code of a run stopped by `signum`: 128 + its number, as a shell
    reports a process that the signal killed (130 for Ctrl-C, 143 for SIGTERM)."""
    if signum == signal.SIGINT:
        return "interrupted", EXIT_INTERRUPTED
    return f"terminated ({signal.Signals(signum).name})", 128 + signum


@contextmanager
def _signals_as_interrupts():
    """While the command runs, SIGINT raises KeyboardInterrupt as usual and SIGTERM and SIGHUP
    raise Terminated, each recorded (main thread only: Python runs handlers there). A signal
    ignored when we start (nohup, a background job) stays ignored; the previous handlers are
    restored after, so main() leaves a caller's process as it found it."""
    _signalled.clear()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for name, default in (("SIGINT", signal.default_int_handler), ("SIGTERM", signal.SIG_DFL),
                              ("SIGHUP", signal.SIG_DFL)):
            sig = getattr(signal, name, None)
            if sig is not None and signal.getsignal(sig) == default:
                previous[sig] = signal.signal(sig, _stop)
    try:
        yield _signalled
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def main(argv: list[str] | None = None) -> int:
    with warnings.catch_warnings(), _signals_as_interrupts() as signalled:
        warnings.showwarning = _show_warning  # one line each, not the source line too
        code = _main(argv)
        if signalled and code != _stopped(signalled[0])[1]:
            # The interrupt was caught below us and the run went on or failed: CasADi turns one
            # during an IPOPT solve into a failed solve (NonIpopt_Exception_Thrown), which
            # would read "no solution" (exit 4). The run was still asked to stop; say so.
            line, code = _stopped(signalled[0])
            print(f"{PROG}: {line}", file=sys.stderr)
        return code


def _no_solution(e: Exception) -> int:
    """Exit 4 with the solver's message; but where a stopping signal came during the solve,
    the interruption instead: CasADi turns Ctrl-C or SIGTERM inside IPOPT into a failed solve
    (NonIpopt_Exception_Thrown), and "no solution found" would not be the answer."""
    if _signalled:
        signum = _signalled[0]
        raise KeyboardInterrupt if signum == signal.SIGINT else Terminated(signum)
    print(f"{PROG}: error: {_one_line(e)}", file=sys.stderr)
    return EXIT_INFEASIBLE


def _error(message: str, code: int, debug: bool, label: str = "error") -> int:
    """Print the traceback of the exception being handled (with --debug), then one line."""
    if debug:
        traceback.print_exc()
    print(f"{PROG}: {label}: {message}", file=sys.stderr)
    return code


@contextlib.contextmanager
def _stdout_only_for_python():
    """File descriptor 1 points at stderr while the block runs, and Python's sys.stdout at the
    real stdout: --json promises one JSON document on stdout, and C libraries (LAPACK's
    "On entry to DLASCL", a solver's banner) write to fd 1 directly. C's buffered stdout is
    flushed before fd 1 is given back, so that what it holds goes to stderr too."""
    sys.stdout.flush()
    try:
        own = sys.stdout.fileno() == 1  # not under a test's capture, which has its own stream
    except (AttributeError, ValueError, OSError):
        own = False
    try:
        saved = os.dup(1)
    except OSError:  # no fd 1 at all: nothing to guard
        yield
        return
    python_stdout = sys.stdout
    if own:
        sys.stdout = os.fdopen(os.dup(saved), "w", encoding=python_stdout.encoding,
                               errors=python_stdout.errors, newline=None)
    os.dup2(2, 1)
    try:
        yield
    finally:
        _flush_c_stdio()
        try:
            if own:
                sys.stdout.flush()
        finally:
            os.dup2(saved, 1)
            os.close(saved)
            if own:
                try:
                    sys.stdout.close()
                except OSError:
                    pass
                sys.stdout = python_stdout


def _flush_c_stdio() -> None:
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # no C library to be had (not Linux or macOS)
        pass


def _main(argv: list[str] | None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    args = None

    def debug() -> bool:  # before the arguments are parsed, look for the flag itself
        return getattr(args, "debug", False) if args is not None else "--debug" in argv

    try:
        args = parser.parse_args(argv)
        if args.command is None:
            parser.error(f"no command given; expected one of {', '.join(parser.commands)}")
        if sys.stdout is None:  # started with fd 1 closed: the output has nowhere to go
            return _error("cannot write to stdout: it is closed; expected an open standard "
                          "output (a terminal, a file or a pipe)", EXIT_WRITE, debug())
        if args.json:
            with _stdout_only_for_python():
                return args.func(args)
        return args.func(args)
    except SystemExit as e:  # --help and --version
        return e.code if isinstance(e.code, int) else EXIT_OK
    except (UsageError, ParameterError) as e:  # bad input, and only that
        return _error(_one_line(e), EXIT_USAGE, debug())
    except SimulationError as e:
        return _error(_one_line(e), EXIT_DIVERGED, debug())
    except BrokenPipeError:  # `vifs ... | head`: the reader left; say nothing more
        try:  # keep Python's exit-time flush of stdout from failing again
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError, AttributeError):
            pass
        return EXIT_WRITE
    except OSError as e:
        return _error(_one_line(e), EXIT_WRITE, debug())
    except KeyboardInterrupt as e:  # Ctrl-C, and SIGTERM or SIGHUP as Terminated
        if debug():
            traceback.print_exc()
        line, code = _stopped(getattr(e, "signum", signal.SIGINT))
        print(f"{PROG}: {line}", file=sys.stderr)
        return code
    except Exception as e:  # anything else is a bug, whatever its type (ValueError included)
        kind = type(e).__qualname__
        if type(e).__module__ not in ("builtins", "__main__"):
            kind = f"{type(e).__module__}.{kind}"
        hint = "traceback above" if debug() else "run again with --debug for the traceback"
        # cut: the message of a CasADi or solver error can run to pages
        return _error(f"{kind}: {_one_line(e, limit=300)} (a bug in {PROG}, not bad input; "
                      f"{hint})", EXIT_BUG, debug(), label="internal error")


if __name__ == "__main__":
    sys.exit(main())
