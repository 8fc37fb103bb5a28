"""Force, torque and power budgets: at hover over one wingbeat, and of a simulated run.

`hover_forces(insect)` holds the body at rest at its hover attitude (pitched nose-up by the
stroke-plane angle, so the stroke plane is horizontal; level for the blowfly MFI), or at a given
pitch, in the preset's air (still unless environment.wind_m_s says otherwise) plus a free stream
from ahead, drives the wings with the preset's nominal kinematics and samples every model output
at n equally spaced phases of one wingbeat (vifs_sym.averaging.phase_samples). The wingbeat mean
is the rectangle rule over those phases, spectrally accurate for a periodic integrand; the peak is
max |.| over the same samples. The mean force is also given in the inertial frame and in the
stream's axes (vifs_sym.forward.stream_axes: thrust, side, lift), with the advance ratio of the
air's speed relative to the body, whatever poses it.

`run_summary(result, insect)` condenses a Simulator run: wingbeat means of the first and last
wingbeat (SimResult.beat_means) and where the body ended.

Everything here is SI. The flat dictionaries of `to_dict()` name the unit in each key:
`<output>_<mean|peak>_<unit>` with unit N, N_m (newton metre) or W, e.g. `lift_l_mean_N`,
`u_stroke_r_peak_N_m`; output names are those of vifs_sym.model.OUTPUTS (`_l`, `_r`: left and
right wing; `u_*` the actuator inputs; `aero_*_torque_*` the aerodynamic load on the stroke hinge
and the rotation axis).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from vifs_sym import FlightModel, Insect
from vifs_sym.averaging import phase_samples
from vifs_sym.body import stroke_to_body
from vifs_sym.forward import advance_ratio, forward_flight, stream_axes
from vifs_sym.frames import euler_to_rotation
from vifs_sym.model import model_params

# (output name, SI unit key) of every reported quantity, in display order
FORCE_OUTPUTS: tuple[tuple[str, str], ...] = (
    ("force_x", "N"), ("force_y", "N"), ("force_z", "N"),
    ("torque_x", "N_m"), ("torque_y", "N_m"), ("torque_z", "N_m"),
    ("lift_l", "N"), ("lift_r", "N"), ("drag_l", "N"), ("drag_r", "N"),
    ("aero_power", "W"), ("actuator_power", "W"),
    ("aero_stroke_torque_l", "N_m"), ("aero_rotation_torque_l", "N_m"),
    ("aero_stroke_torque_r", "N_m"), ("aero_rotation_torque_r", "N_m"),
    ("u_stroke_l", "N_m"), ("u_rotation_l", "N_m"),
    ("u_stroke_r", "N_m"), ("u_rotation_r", "N_m"),
)
UNIT_OF = dict(FORCE_OUTPUTS)
STREAM_AXES = ("thrust", "side", "lift")  # the rows of vifs_sym.forward.stream_axes

# SI unit key -> (display unit, factor from SI) for people
DISPLAY_UNITS = {"N": ("mN", 1e3), "N_m": ("uN m", 1e6), "W": ("mW", 1e3)}

ACTUATOR_INPUTS = ("u_stroke_l", "u_rotation_l", "u_stroke_r", "u_rotation_r")
AERO_STROKE_TORQUES = ("aero_stroke_torque_l", "aero_stroke_torque_r")

# Attitude change above which a run is said to have drifted
DRIFT_THRESHOLD_DEG = 1.0


def si_key(name: str, stat: str | None = None) -> str:
    """'lift_l', 'mean' -> 'lift_l_mean_N'."""
    return "_".join(p for p in (name, stat, UNIT_OF[name]) if p)


@dataclass(frozen=True)
class HoverForces:
    """Wingbeat mean and peak (max |.|) of every FORCE_OUTPUTS quantity at hover, SI."""

    species: str
    frequency: float  # Hz
    n_phases: int
    weight: float  # N
    torque_limit: float  # N m, |u| bound of the actuator
    mean: dict[str, float]
    peak: dict[str, float]
    kinematics: dict = field(default_factory=dict)  # the nominal kinematics, preset units
    pitch: float = 0.0  # rad, the hover attitude the body is held at (+ = nose down)
    vertical_force: float = float("nan")  # N, wingbeat-mean aerodynamic force, inertial z
    speed: float = 0.0  # m/s, the free stream from ahead (0: hover)
    advance_ratio: float = 0.0  # J = U / (2 Phi f R), U the airspeed, Phi the stroke's range
    horizontal_force: float = float("nan")  # N, wingbeat-mean aerodynamic force, inertial x
    # the air's velocity relative to the body (inertial, m/s): the preset's wind less --speed
    air_velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # N, wingbeat-mean aerodynamic force in the stream's axes: (thrust, side, lift)
    stream_force: tuple[float, float, float] = (float("nan"),) * 3
    # rad, the stroke plane's normal tilted towards the direction of flight from the stream's
    # lift axis: the stroke plane's angle to the stream, + tilted forward (0 at hover attitude)
    stroke_plane_tilt: float = 0.0

    @property
    def airspeed(self) -> float:
        """The free stream's speed, m/s (the body is at rest: the air's speed past it)."""
        return float(np.linalg.norm(self.air_velocity))

    @property
    def vertical_force_ratio(self) -> float:
        """Wingbeat-mean vertical (inertial) aerodynamic force over the weight (> 1: it can
        climb)."""
        return self.vertical_force / self.weight

    @property
    def peak_actuator_input(self) -> float:
        return max(self.peak[n] for n in ACTUATOR_INPUTS)

    @property
    def peak_aero_stroke_torque(self) -> float:
        return max(self.peak[n] for n in AERO_STROKE_TORQUES)

    @property
    def actuator_within_limit(self) -> bool:
        return self.peak_actuator_input <= self.torque_limit

    @property
    def aero_torque_within_limit(self) -> bool:
        return self.peak_aero_stroke_torque <= self.torque_limit

    def to_dict(self) -> dict:
        out = {
            "species": self.species,
            "frequency_Hz": float(self.frequency),
            "n_phases": int(self.n_phases),
            "weight_N": float(self.weight),
            "pitch_deg": math.degrees(self.pitch),
            "vertical_force_mean_N": float(self.vertical_force),
            "vertical_force_to_weight": float(self.vertical_force_ratio),
            "speed_m_s": float(self.speed),
            "advance_ratio": float(self.advance_ratio),
            "horizontal_force_mean_N": float(self.horizontal_force),
            "airspeed_m_s": self.airspeed,
            **{f"air_velocity_{a}_m_s": float(v)
               for a, v in zip("xyz", self.air_velocity, strict=True)},
            "stroke_plane_tilt_deg": math.degrees(self.stroke_plane_tilt),
            **{f"stream_{axis}_mean_N": float(f)
               for axis, f in zip(STREAM_AXES, self.stream_force, strict=True)},
            "stream_lift_to_weight": float(self.stream_force[2] / self.weight),
            "torque_limit_N_m": float(self.torque_limit),
            "peak_actuator_input_N_m": float(self.peak_actuator_input),
            "peak_aero_stroke_torque_N_m": float(self.peak_aero_stroke_torque),
            "actuator_input_within_limit": bool(self.actuator_within_limit),
            "aero_stroke_torque_within_limit": bool(self.aero_torque_within_limit),
        }
        for name, _ in FORCE_OUTPUTS:
            out[si_key(name, "mean")] = float(self.mean[name])
            out[si_key(name, "peak")] = float(self.peak[name])
        out["kinematics"] = dict(self.kinematics)
        return out


def hover_forces(insect: Insect, n_phases: int = 256, model: FlightModel | None = None,
                 u=None, speed: float = 0.0, pitch: float | None = None) -> HoverForces:
    """Forces at hover over one wingbeat, by quadrature over n_phases phases.

    model: a prescribed-drive FlightModel of `insect` to reuse (built if None); u: its input
    (default the preset's nominal kinematics); speed: a free stream of that many m/s from
    ahead (horizontal, added to the preset's wind); pitch: the body's pitch (rad, + nose
    down; None: the hover attitude, -body.stroke_plane_angle), so that the stroke plane is
    tilted pitch + stroke_plane_angle forward of the horizontal."""
    if int(n_phases) != n_phases or n_phases < 2:
        raise ValueError(f"--phases = {n_phases}; expected an integer >= 2")
    if pitch is not None and not (math.isfinite(pitch) and abs(pitch) <= math.pi / 2):
        raise ValueError(f"pitch = {pitch!r} rad; expected a number from -pi/2 to pi/2")
    n_phases = int(n_phases)
    if model is None:
        model = FlightModel(insect, drive="prescribed")
    elif model.drive != "prescribed":
        raise ValueError(f"hover_forces needs drive='prescribed', not {model.drive!r}")
    u = model.u0 if u is None else np.asarray(u, dtype=float)
    x = model.x0.copy()
    # the hover attitude: pitched nose-up by the stroke-plane angle, so the stroke plane is
    # horizontal (level for the MFI, whose stroke plane is parallel to its body)
    x[model.state.index("pitch")] = -insect.body.stroke_plane_angle if pitch is None else pitch
    flown = forward_flight(insect, speed)
    p = model_params(flown, model.environment)
    _, y = phase_samples(model, x, u, p, n_phases)
    idx = {n: model.output.index(n) for n, _ in FORCE_OUTPUTS}
    mean = {n: float(y[:, i].mean()) for n, i in idx.items()}
    peak = {n: float(np.abs(y[:, i]).max()) for n, i in idx.items()}
    attitude = [float(a) for a in model.state.get(x, "attitude")]
    R, yaw = rotation_matrix(*attitude), attitude[2]
    f = R @ np.array([mean["force_x"], mean["force_y"], mean["force_z"]])  # inertial
    air = np.array(flown.environment.wind, dtype=float)  # past the body at rest
    axes = stream_axes(air, heading=yaw)
    normal = axes @ R @ np.array(ca.DM(stroke_to_body(insect.body.stroke_plane_angle)))[:, 2]
    return HoverForces(
        species=insect.name, frequency=insect.kinematics.frequency, n_phases=n_phases,
        weight=insect.weight, torque_limit=insect.actuator.torque_limit, mean=mean, peak=peak,
        kinematics=insect.to_dict()["kinematics"], pitch=attitude[1],
        vertical_force=float(f[2]), horizontal_force=float(f[0]), speed=float(speed),
        advance_ratio=advance_ratio(insect, float(np.linalg.norm(air)),
                                    stroke_amplitude(y, model.output)),
        air_velocity=tuple(float(v) for v in air),
        stream_force=tuple(float(v) for v in axes @ f),
        stroke_plane_tilt=math.atan2(normal[0], normal[2]),
    )


def stroke_amplitude(y, output) -> float:
    """The stroke's peak-to-peak angle (rad, the mean of the two wings) in phase samples y."""
    return float(np.mean([np.ptp(y[:, output.index(n)]) for n in ("stroke_l", "stroke_r")]))


# ----------------------------------------------------------------------------------------------
# Simulated runs

RUN_OUTPUTS = ("force_x", "force_y", "force_z", "torque_x", "torque_y", "torque_z",
               "lift_l", "lift_r", "aero_power", "actuator_power")
ATTITUDE = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class RunSummary:
    """Wingbeat means of the first and last wingbeat and the final body state, SI (angles rad).

    Attitude: ZYX Euler angles, positive pitch = nose down. velocity: inertial frame;
    velocity_body: body frame (the model's state)."""

    species: str
    beats: int
    steps_per_beat: int
    frequency: float
    duration: float
    weight: float
    compiled: bool
    first: dict[str, float]
    last: dict[str, float]
    position: tuple[float, float, float]
    attitude: tuple[float, float, float]
    velocity: tuple[float, float, float]
    velocity_body: tuple[float, float, float]
    max_attitude_change: dict[str, float]  # max |angle| over the run, per Euler angle

    @property
    def drift(self) -> float:
        """Largest attitude change over the run (rad); the body starts level."""
        return max(self.max_attitude_change.values())

    @property
    def drifted(self) -> bool:
        return math.degrees(self.drift) > DRIFT_THRESHOLD_DEG

    def note(self) -> str:
        """One sentence on what the attitude did."""
        ms = self.duration * 1e3
        if not self.drifted:
            return (f"The attitude stayed within {math.degrees(self.drift):.2f} deg of level over "
                    f"these {ms:.1f} ms.")
        which = max(self.max_attitude_change, key=self.max_attitude_change.get)
        final = math.degrees(self.attitude[ATTITUDE.index(which)])
        how = {"pitch": ("nose down", "nose up"), "roll": ("right wing down", "left wing down"),
               "yaw": ("nose left", "nose right")}[which][0 if final > 0 else 1]
        return (f"The attitude drifted: with the wing motion held fixed the body {which}ed "
                f"{abs(final):.1f} deg {how} in {ms:.1f} ms; open-loop hover is unstable, so "
                "staying in hover needs feedback control of the wing kinematics.")

    def to_dict(self) -> dict:
        out = {
            "species": self.species,
            "beats": int(self.beats),
            "steps_per_beat": int(self.steps_per_beat),
            "integrator": "rk4",
            "compiled": bool(self.compiled),
            "frequency_Hz": float(self.frequency),
            "duration_s": float(self.duration),
            "weight_N": float(self.weight),
        }
        for tag, means in (("first_beat", self.first), ("last_beat", self.last)):
            d = {si_key(n, "mean"): float(means[n]) for n in RUN_OUTPUTS}
            d["force_z_mean_to_weight"] = float(means["force_z"] / self.weight)
            out[tag] = d
        out["final"] = {
            **{f"{a}_m": float(v) for a, v in zip("xyz", self.position, strict=True)},
            **{f"{a}_deg": math.degrees(v) for a, v in zip(ATTITUDE, self.attitude, strict=True)},
            **{f"v{a}_m_s": float(v) for a, v in zip("xyz", self.velocity, strict=True)},
            **{f"v{a}_body_m_s": float(v)
               for a, v in zip("xyz", self.velocity_body, strict=True)},
        }
        out["max_attitude_change_deg"] = {a: math.degrees(v)
                                          for a, v in self.max_attitude_change.items()}
        out["attitude_drifted"] = bool(self.drifted)
        out["note"] = self.note()
        return out


def rotation_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Body -> inertial rotation as a NumPy array (vifs_sym.frames convention)."""
    return np.array(ca.DM(euler_to_rotation(roll, pitch, yaw)).full())


def run_summary(result, insect: Insect, compiled: bool = False) -> RunSummary:
    """Condense a SimResult of a FlightModel of `insect`."""
    S = result.steps_per_beat
    beats = result.y.shape[0] // S
    last = result.x[-1]
    st = result.state
    att = tuple(float(last[st.index(a)]) for a in ATTITUDE)
    v_b = np.array([last[st.index(n)] for n in ("vx", "vy", "vz")])
    return RunSummary(
        species=insect.name, beats=beats, steps_per_beat=S, frequency=float(result.frequency),
        duration=float(result.t[-1] - result.t[0]), weight=insect.weight, compiled=compiled,
        first=result.beat_means(0), last=result.beat_means(-1),
        position=tuple(float(last[st.index(n)]) for n in "xyz"), attitude=att,
        velocity=tuple(float(v) for v in rotation_matrix(*att) @ v_b),
        velocity_body=tuple(float(v) for v in v_b),
        max_attitude_change={a: float(np.abs(result.s(a)).max()) for a in ATTITUDE},
    )
