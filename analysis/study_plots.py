"""Figures of studies (vifs sweep, vifs montecarlo) from their table's rows (analysis.study)."""

from __future__ import annotations

import math

import numpy as np
from matplotlib.figure import Figure

from .plots import figure
from .sweep import SUBSYSTEMS

# unit suffixes of the study's keys (preset fields, outputs) as they read on an axis
_UNITS = (("_mg_mm2", "mg mm^2"), ("_mm2", "mm^2"), ("_W_kg", "W/kg"), ("_m_s", "m/s"),
          ("_rad_s", "rad/s"), ("_uNm", "uN m"), ("_Nm", "N m"), ("_N_m", "N m"),
          ("_mm", "mm"), ("_mg", "mg"), ("_deg", "deg"), ("_hz", "Hz"), ("_Hz", "Hz"),
          ("_W", "W"), ("_N", "N"), ("_m", "m"), ("_s", "s"))


def readable(key: str) -> str:
    """'wing.length_mm' -> 'wing length (mm)', 'actuator_power_per_mass_W_kg' -> 'actuator
    power per mass (W/kg)': an axis label from a study's key."""
    name, unit = key, None
    for suffix, shown in _UNITS:
        if key.endswith(suffix):
            name, unit = key[:-len(suffix)], shown
            break
    name = name.replace(".", " ").replace("_", " ")
    return f"{name} ({unit})" if unit else name


def _value(row, key):
    v = row.get(key)
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan


def sweep_figure(rows: list[dict], keys: list[str], output: str, grid: bool) -> Figure:
    """One varied field: the output against it (one line per value of a second field, if any).
    Two on a grid: a heat map of the output (failed points blank). A random sample of two or
    more: the output's colour over the first two fields."""
    ok = [r for r in rows if r["status"] == "ok"]
    fig = figure(4.5, 6.5)
    ax = fig.subplots()
    if len(keys) == 2 and grid:
        xs = sorted({r[keys[0]] for r in rows})
        ys = sorted({r[keys[1]] for r in rows})
        Z = np.full((len(ys), len(xs)), math.nan)
        for r in ok:
            Z[ys.index(r[keys[1]]), xs.index(r[keys[0]])] = _value(r, output)
        mesh = ax.pcolormesh(_edges(xs), _edges(ys), np.ma.masked_invalid(Z), shading="flat",
                             cmap="viridis")
        fig.colorbar(mesh, ax=ax, label=readable(output))
        ax.set_xlabel(readable(keys[0]))
        ax.set_ylabel(readable(keys[1]))
        failed = len(rows) - len(ok)
        ax.set_title(readable(output) + (f"\n{failed} of {len(rows)} points failed (blank)"
                                         if failed else ""), fontsize="medium")
    elif len(keys) >= 2:
        sc = ax.scatter([_value(r, keys[0]) for r in ok], [_value(r, keys[1]) for r in ok],
                        c=[_value(r, output) for r in ok], cmap="viridis", s=18)
        fig.colorbar(sc, ax=ax, label=readable(output))
        ax.set_xlabel(readable(keys[0]))
        ax.set_ylabel(readable(keys[1]))
    else:
        pts = sorted((_value(r, keys[0]), _value(r, output)) for r in ok)
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-")
        ax.set_xlabel(readable(keys[0]))
        ax.set_ylabel(readable(output))
        ax.grid(True, alpha=0.3)
    return fig


def _edges(v: list[float]) -> np.ndarray:
    """Cell edges around grid values (midpoints, the ends extended by half a step)."""
    v = np.asarray(v, float)
    if v.size == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def eigenvalue_loci_figure(rows: list[dict], key: str) -> Figure:
    """The averaged model's eigenvalues of each subsystem in the complex plane, coloured by
    the varied field."""
    ok = [r for r in rows if r["status"] == "ok"]
    fig = figure(4.5, 9.0)
    axes = fig.subplots(1, len(SUBSYSTEMS))
    vals = [_value(r, key) for r in ok]
    for ax, (name, n) in zip(axes, SUBSYSTEMS.items(), strict=True):
        for i in range(1, n + 1):
            sc = ax.scatter([_value(r, f"{name}_eig{i}_re") for r in ok],
                            [_value(r, f"{name}_eig{i}_im") for r in ok], c=vals,
                            cmap="viridis", s=14)
        ax.axvline(0, color="k", lw=0.8)
        ax.set_title(f"{name} (averaged model)")
        ax.set_xlabel("Re lambda (1/s)")
        ax.set_ylabel("Im lambda (rad/s)")
        ax.grid(True, alpha=0.3)
    if ok:
        fig.colorbar(sc, ax=axes, label=readable(key))
    return fig


def montecarlo_figure(rows: list[dict], setup: dict | None = None) -> Figure:
    """Per controller: histograms of the recovery time, the peak torque over the limit and
    the position RMS error of the runs evaluated. setup: the study's (vehicle, feedback) for
    the title."""
    from matplotlib.ticker import MaxNLocator

    controllers = sorted({r["controller"] for r in rows})
    fig = figure(3.8, 11.0)
    axes = fig.subplots(1, 3)
    panels = (("recovery_time_s", "recovery time (ms)", 1e3),
              ("peak_torque_to_limit", "peak commanded torque / limit", 1.0),
              ("position_rms_m", "position RMS error (mm)", 1e3))
    for ax, (key, label, scale) in zip(axes, panels, strict=True):
        data = {c: [scale * _value(r, key) for r in rows
                    if r["controller"] == c and r["status"] == "ok"] for c in controllers}
        data = {c: [x for x in v if math.isfinite(x)] for c, v in data.items()}
        allv = [x for v in data.values() for x in v]
        if allv:
            bins = np.linspace(min(allv), max(allv) + 1e-12, 25)
            for c, v in data.items():
                ax.hist(v, bins=bins, alpha=0.55, label=f"{c.upper()} ({len(v)})")
        if key == "peak_torque_to_limit":
            ax.axvline(1.0, color="k", lw=0.8)  # the limit
        ax.set_xlabel(label)
        ax.set_ylabel("runs")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))  # a count of runs
        ax.legend(fontsize=8)
    fails = {c: sum(1 for r in rows if r["controller"] == c and r["status"] == "ok"
                    and not r["success"]) for c in controllers}
    what = "" if setup is None else (
        f"{setup['species']}" + (" (" + ", ".join("=".join(map(str, kv))
                                                  for kv in setup["sets"]) + ")"
                                 if setup.get("sets") else "")
        + f", feedback {setup['feedback']}, ")
    fig.suptitle(f"Monte Carlo: {what}{len(rows) // max(len(controllers), 1)} runs per "
                 "controller; " + ", ".join(f"{c.upper()} {n} not recovered"
                                            for c, n in fails.items()), fontsize=10)
    return fig
