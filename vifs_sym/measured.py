"""Measured wing kinematics from a file: Fourier coefficients as published, or a
periodic time series fitted by a Fourier series, per wing and angle; and the kinematics family
fitted to them (fit_family), the way from a measured wingbeat to trim and control.

The file is TOML (docs/kinematics.md has the format and an example):

    [meta]
    name = "..."                # optional
    source = "..."              # where the numbers come from (required: data without a
                                # source is not measured data)
    harmonics = 8               # time series only: the fitted series' harmonics

    [left.stroke]               # and [left.rotation], optionally [left.deviation];
                                # [right.*] the same (absent: as left)
    a0_deg = 0.0
    a_deg = [..]                # a_1 .. a_N
    b_deg = [..]                # b_1 .. b_N, as many as a_deg
    # or a time series over one wingbeat:
    # phase = [..]              # tau in [0, 1), strictly increasing
    # angle_deg = [..]

angle(tau) = a0 + sum_n a_n cos(2 pi n tau) + b_n sin(2 pi n tau), tau = f t the wingbeat
phase, in the conventions of vifs_sym.kinematics: tau = 0 at the rear stroke reversal, stroke
positive forward, rotation 0 with the wing perpendicular to the stroke plane (angle of attack
90 deg in hover) and positive with the leading edge tilted forward, deviation positive with the
wing tip above the stroke plane. A file gives the deviation for both wings or for neither.
Series of fewer harmonics than the longest are padded with zeros. Every way a file can be
unusable is a ParameterError naming the file and the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from .kinematics import (
    ANGLES,
    DEVIATION_PATHS,
    PRESET_ATTRIBUTE,
    WING_MOTIONS,
    WING_PARAMS,
    FourierKinematics,
    kinematics_layout,
)
from .params import ParameterError, read_toml, schema

WINGS = ("left", "right")
MAX_HARMONICS = 200
# The least stroke a file may give (peak to peak): the wing's speed, its forces and the
# advance ratio's denominator scale with the stroke, and no wing flies on less than a degree
MIN_STROKE_DEG = 1.0


@dataclass(frozen=True)
class MeasuredKinematics:
    name: str
    source: str
    path: str
    n_harmonics: int
    coefficients: np.ndarray  # FourierKinematics(n).layout() order, rad
    fitted: bool  # from a time series (the fit's RMS residual in fit_rms_deg)
    fit_rms_deg: float = 0.0
    deviation: bool = False  # the file gives the stroke deviation

    @property
    def kinematics(self) -> FourierKinematics:
        return FourierKinematics(self.n_harmonics, deviation=self.deviation)

    def to_dict(self) -> dict:
        return {"name": self.name, "source": self.source, "file": self.path,
                "harmonics": self.n_harmonics, "deviation": self.deviation,
                "fitted_from_time_series": self.fitted, "fit_rms_deg": self.fit_rms_deg}


def fit_fourier(phase, angle, n: int) -> tuple[np.ndarray, float]:
    """(a0, a_1..a_n, b_1..b_n) of the least-squares Fourier series of n harmonics through a
    periodic series (phase in [0, 1)), and the RMS residual, in the units of angle."""
    phase, angle = np.asarray(phase, float), np.asarray(angle, float)
    k = np.arange(1, n + 1)
    A = np.hstack([np.ones((phase.size, 1)), np.cos(2 * np.pi * np.outer(phase, k)),
                   np.sin(2 * np.pi * np.outer(phase, k))])
    c = np.linalg.lstsq(A, angle, rcond=None)[0]
    return c, float(np.sqrt(np.mean((A @ c - angle) ** 2)))


SHIPPED = Path(__file__).parent / "species" / "kinematics"


def list_kinematics() -> list[str]:
    """The names of the published kinematics sets shipped with vifs (vifs_sym/species/
    kinematics/*.toml, each with its source)."""
    return sorted(p.stem for p in SHIPPED.glob("*.toml"))


def load_kinematics(path) -> MeasuredKinematics:
    """A kinematics file, or the name of a shipped set (list_kinematics())."""
    if str(path) in list_kinematics() and not Path(path).exists():
        path = SHIPPED / f"{path}.toml"
    path = Path(path)
    where = f"kinematics: {path.name}"
    data = read_toml(path, label="kinematics")

    def refuse(field: str, what: str):
        return ParameterError(f"{where}: {field} {what}", field=field)

    unknown = sorted(set(data) - {"meta", *WINGS})
    if unknown:
        raise refuse(unknown[0], "is not a section of a kinematics file; expected meta, left, "
                                 "right")
    meta = data.get("meta", {})
    if not isinstance(meta, dict):
        raise refuse("meta", "is not a section")
    bad = sorted(set(meta) - {"name", "source", "harmonics"})
    if bad:
        raise refuse(f"meta.{bad[0]}", "is not a key of [meta]; expected name, source, "
                                       "harmonics")
    source = meta.get("source")
    if not isinstance(source, str) or not source.strip():
        raise refuse("meta.source", "is missing; expected where the numbers come from (a "
                                    "citation, or 'made up' for a test)")
    name = meta.get("name", path.stem)
    if not isinstance(name, str):
        raise refuse("meta.name", "is not a string")
    if "left" not in data:
        raise refuse("left", "is missing; expected [left.stroke] and [left.rotation]")
    harmonics = meta.get("harmonics")
    series, fitted, rms = {}, False, 0.0
    sections = {wing: data.get(wing, data["left"]) for wing in WINGS}
    for wing, sec in sections.items():
        if not isinstance(sec, dict):
            raise refuse(wing, "is not a section")
        extra = sorted(set(sec) - set(ANGLES))
        if extra:
            raise refuse(f"{wing}.{extra[0]}", f"is not an angle; expected {', '.join(ANGLES)}")
    deviation = "deviation" in sections["left"]
    if deviation != ("deviation" in sections["right"]):
        raise refuse("right.deviation" if deviation else "left.deviation",
                     "is missing; expected the deviation of both wings or of neither")
    angles = ANGLES if deviation else ANGLES[:2]
    for wing, sec in sections.items():
        for angle in angles:
            field = f"{wing}.{angle}"
            if angle not in sec or not isinstance(sec[angle], dict):
                raise refuse(field, "is missing; expected a0_deg, a_deg, b_deg or phase, "
                                    "angle_deg")
            c, r = _angle(sec[angle], field, harmonics, refuse)
            if angle == "stroke" and _peak_to_peak(c) < MIN_STROKE_DEG:
                raise refuse(field, f"moves {_peak_to_peak(c):.3g} deg peak to peak; expected "
                                    f"a stroke of at least {MIN_STROKE_DEG:g} deg")
            fitted |= r is not None
            rms = max(rms, r or 0.0)
            series[field] = c
    n = max((len(c) - 1) // 2 for c in series.values())
    coefficients = []
    for wing in WINGS:
        for angle in angles:
            c = series[f"{wing}.{angle}"]
            m = (len(c) - 1) // 2
            padded = np.zeros(1 + 2 * n)
            padded[0], padded[1:1 + m], padded[1 + n:1 + n + m] = c[0], c[1:1 + m], c[1 + m:]
            coefficients.append(np.radians(padded))
    return MeasuredKinematics(name=name, source=source.strip(), path=str(path), n_harmonics=n,
                              coefficients=np.concatenate(coefficients), fitted=fitted,
                              fit_rms_deg=rms, deviation=deviation)


def _numbers(value, field: str, refuse) -> np.ndarray:
    items = value if isinstance(value, list) else [value]
    if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in items):
        raise refuse(field, "is not a number or a list of numbers")
    out = np.array(items, float)
    if not np.all(np.isfinite(out)) or np.any(np.abs(out) > 1e4):
        raise refuse(field, "holds a value that is not finite or beyond 1e4 deg")
    return out


def _peak_to_peak(c: np.ndarray) -> float:
    """The peak-to-peak angle of the series (a0, a_1..a_m, b_1..b_m), sampled at 16 phases per
    harmonic."""
    m = (len(c) - 1) // 2
    wt = 2 * np.pi * np.outer(np.arange(16 * max(m, 1)) / (16 * max(m, 1)), np.arange(1, m + 1))
    return float(np.ptp(np.cos(wt) @ c[1:1 + m] + np.sin(wt) @ c[1 + m:]))


def _angle(sec: dict, field: str, harmonics, refuse):
    """(a0, a_1..a_m, b_1..b_m) in degrees, and the fit's RMS residual (None: given)."""
    keys = set(sec)
    if keys <= {"a0_deg", "a_deg", "b_deg"} and "a0_deg" in keys:
        a0 = _numbers(sec["a0_deg"], f"{field}.a0_deg", refuse)
        a = _numbers(sec.get("a_deg", []), f"{field}.a_deg", refuse)
        b = _numbers(sec.get("b_deg", []), f"{field}.b_deg", refuse)
        if a0.size != 1:
            raise refuse(f"{field}.a0_deg", "is not one number")
        if a.size != b.size:
            raise refuse(f"{field}.b_deg", f"has {b.size} coefficients and a_deg {a.size}; "
                                           "expected as many")
        if a.size > MAX_HARMONICS:
            raise refuse(f"{field}.a_deg", f"has {a.size} harmonics; expected at most "
                                           f"{MAX_HARMONICS}")
        if a.size == 0 and field.endswith("stroke"):
            raise refuse(f"{field}.a_deg", "is empty: a stroke that does not move; expected "
                                           "at least one harmonic")
        return np.concatenate([a0, a, b]), None
    if keys == {"phase", "angle_deg"}:
        phase = _numbers(sec["phase"], f"{field}.phase", refuse)
        angle = _numbers(sec["angle_deg"], f"{field}.angle_deg", refuse)
        if phase.size != angle.size:
            raise refuse(f"{field}.angle_deg", f"has {angle.size} values and phase "
                                               f"{phase.size}; expected as many")
        if np.any(phase < 0) or np.any(phase >= 1) or np.any(np.diff(phase) <= 0):
            raise refuse(f"{field}.phase", "is not strictly increasing in [0, 1); expected "
                                           "the wingbeat phase of each sample")
        if harmonics is None:
            raise refuse("meta.harmonics", "is missing; expected the harmonics of the series "
                                           "fitted to the time series")
        if isinstance(harmonics, bool) or not isinstance(harmonics, int) or not (
                1 <= harmonics <= MAX_HARMONICS):
            raise refuse("meta.harmonics", f"= {harmonics!r}; expected a whole number from 1 "
                                           f"to {MAX_HARMONICS}")
        if phase.size < 2 * harmonics + 1:
            raise refuse(f"{field}.phase", f"has {phase.size} samples; {harmonics} harmonics "
                                           f"need at least {2 * harmonics + 1}")
        c, rms = fit_fourier(phase, angle, harmonics)
        return c, rms if math.isfinite(rms) else 0.0
    raise refuse(field, f"has keys {sorted(keys)}; expected a0_deg, a_deg, b_deg (a series) "
                        "or phase, angle_deg (a time series)")


# ---------------------------------------------------------------------------------------------
# The kinematics family fitted to a measured wingbeat

# generous bounds: the fit describes the measured motion, the preset's limits are not its
# business (a trim or a controller holds those)
_FIT_BOUNDS = {
    "amplitude": (0.0, 2 * math.pi), "offset": (-math.pi, math.pi), "stroke_shape": (0.0, 0.99),
    "aoa_mid": (0.0, math.pi / 2), "rotation_shape": (0.0, 20.0),
    "rotation_phase": (-math.pi / 2, math.pi / 2), "rotation_offset": (-math.pi / 2, math.pi / 2),
    "deviation_amplitude": (0.0, math.pi / 2), "deviation_phase": (-2 * math.pi, 2 * math.pi),
    "deviation_offset": (-math.pi / 2, math.pi / 2),
}


@dataclass(frozen=True)
class FamilyFit:
    """The family's parameters (kinematics_layout order, rad) nearest a measured wingbeat in
    the least-squares sense, the deviation path they need, and the RMS error per wing and
    angle in degrees."""

    kinematics: np.ndarray
    deviation_path: str
    rms_deg: dict[str, float]

    def preset_keys(self) -> list[tuple[str, object]]:
        """The left wing's fit as a preset's [kinematics] keys, (dotted key, value in the
        file's units), the deviation path last."""
        fields = {f.attr: f for f in schema() if f.section == "kinematics"}
        left = kinematics_layout().get(self.kinematics, "left")
        keys = [(f"kinematics.{f.key}", float(v) / f.scale) for f, v in
                zip((fields[PRESET_ATTRIBUTE[n]] for n in WING_PARAMS), left, strict=True)]
        return keys + [("kinematics.deviation_path", self.deviation_path)]

    def to_dict(self) -> dict:
        shapes = ("stroke_shape", "rotation_shape")
        return {"deviation_path": self.deviation_path, "rms_deg": dict(self.rms_deg),
                "kinematics": {n if n.startswith(shapes) else f"{n}_deg":
                               float(v if n.startswith(shapes) else math.degrees(v))
                               for n, v in kinematics_layout().to_dict(self.kinematics).items()}}


def fit_family(measured: MeasuredKinematics, n_samples: int = 256,
               fixed: dict[str, float] | None = None) -> FamilyFit:
    """The ten-parameter family (vifs_sym.kinematics) fitted to each wing of a measured
    wingbeat: least squares over n_samples phases of all three angles (rad), IPOPT from a few
    starts (the deviation's phase and the rotation's timing have several local optima), for the
    oval and the figure-eight deviation; the path with the smaller deviation error is kept,
    the same for both wings (it is one preset key). fixed: family parameters held at a value
    (rad), e.g. {"rotation_offset": 0, "deviation_amplitude": 0, "deviation_offset": 0} for
    the six-parameter family of before."""
    fk = measured.kinematics
    tau = np.arange(n_samples) / n_samples
    lay = fk.layout()
    fixed = dict(fixed or {})
    unknown = sorted(set(fixed) - set(WING_PARAMS))
    if unknown:
        raise ValueError(f"fixed: {unknown[0]!r} is not a family parameter; expected one of "
                         f"{', '.join(WING_PARAMS)}")
    lo = np.array([fixed.get(n, _FIT_BOUNDS[n][0]) for n in WING_PARAMS], float)
    hi = np.array([fixed.get(n, _FIT_BOUNDS[n][1]) for n in WING_PARAMS], float)
    k = ca.SX.sym("k", len(WING_PARAMS))
    target = ca.SX.sym("target", 3, n_samples)
    fits = {}
    for path, n in DEVIATION_PATHS.items():
        q = WING_MOTIONS[n].map(n_samples)(tau[None, :], ca.repmat(k, 1, n_samples))[0]
        solver = ca.nlpsol(f"fit_{n}", "ipopt", {"x": k, "p": ca.vec(target),
                                                 "f": ca.sumsqr(q - target) / n_samples},
                           {"ipopt": {"print_level": 0, "sb": "yes", "max_iter": 500, "tol": 1e-12},
                            "print_time": False})
        wings, error = [], 0.0
        for wing in WINGS:
            c = lay.get(measured.coefficients, wing)
            angles = np.array(fk.function.map(n_samples)(tau[None, :],
                                                         np.tile(c[:, None], (1, n_samples)))[0])
            best = None
            for start in _starts(angles):
                sol = solver(x0=np.clip(start, lo, hi), lbx=lo, ubx=hi, p=angles.ravel("F"))
                if best is None or float(sol["f"]) < best[0]:
                    best = (float(sol["f"]), sol["x"].full().ravel())
            kv = best[1]
            i = WING_PARAMS.index("deviation_phase")  # the same motion, in (-pi, pi]
            kv[i] = math.pi - (math.pi - kv[i]) % (2 * math.pi)
            fitted = np.array(WING_MOTIONS[n].map(n_samples)(
                tau[None, :], np.tile(kv[:, None], (1, n_samples)))[0])
            rms = np.degrees(np.sqrt(np.mean((fitted - angles) ** 2, axis=1)))
            wings.append((kv, rms))
            error += rms[2]
        fits[path] = (error, wings)
    path = min(fits, key=lambda p: fits[p][0])
    wings = fits[path][1]
    return FamilyFit(
        kinematics=np.concatenate([kv for kv, _ in wings]), deviation_path=path,
        rms_deg={f"{wing}.{angle}": float(r) for wing, (_, rms) in zip(WINGS, wings, strict=True)
                 for angle, r in zip(ANGLES, rms, strict=True)})


def _starts(angles: np.ndarray) -> list[np.ndarray]:
    """Initial family parameters from the measured angles' means and ranges, the deviation's
    phase and the rotation's timing spread over their ranges."""
    stroke, rotation, deviation = angles
    base = [np.ptp(stroke), stroke.mean(), 0.3, max(math.pi / 2 - np.ptp(rotation) / 2, 0.1),
            1.0, 0.0, rotation.mean(), np.ptp(deviation) / 2, 0.0, deviation.mean()]
    out = []
    for dev_phase in (-math.pi / 2, 0.0, math.pi / 2, math.pi):
        for rot_phase in (-0.3, 0.3):
            k = np.array(base)
            k[5], k[8] = rot_phase, dev_phase
            out.append(k)
    return out
