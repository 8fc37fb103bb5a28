"""Every number in the JSON of the CLI says its unit in its key (`--help`: "each number's key
ends in its unit"): a walk over the whole document, each numeric leaf's key (or the key of the
object or array holding it, e.g. final_velocity_deviation_m_s: {vx, vy, vz}) ends with a unit,
or is one of the few plain numbers listed here (counts, seeds, ratios)."""

from __future__ import annotations

import json
import re

import pytest

from analysis.cli import main

# how a key ends when it carries its unit (SI, or the preset's own mg, mm, deg, Hz) or says
# that the number is a ratio of like quantities
UNIT_SUFFIX = re.compile(
    r"_(m|mm|s|ms|rad|deg|m_s|cm_s|rad_s|m_s2|rad_s2|N|Nm|N_m|W|mW|W_kg|Hz|hz|kg|mg|beats|"
    r"to_weight|to_limit|ratio|share|relative|si)$")
# plain numbers: counts, a seed, dimensionless factors and shapes
UNITLESS = {"beats", "seed", "steps_per_beat", "noise_scale", "clipped_commands",
            "mpc_iterations_median", "real_time_factor", "direction", "input_weight",
            "controller_spectral_radius_on_design", "nmpc_jacobian_nodes",
            "nmpc_qp_failures", "n_phases", "stroke_shape", "rotation_shape"}


def unitless_leaves(record) -> list[str]:
    """The paths of numeric leaves whose key says no unit."""
    bad = []

    def walk(node, path, carried):
        if isinstance(node, dict):
            for k, v in node.items():
                walk(v, [*path, k], carried or bool(path and UNIT_SUFFIX.search(path[-1])))
        elif isinstance(node, list):
            for v in node:
                walk(v, path, carried)
        elif isinstance(node, (int, float)) and not isinstance(node, bool):
            key = path[-1]
            if not (carried or UNIT_SUFFIX.search(key) or key in UNITLESS):
                bad.append(".".join(path))

    walk(record, [], False)
    return sorted(set(bad))


def test_the_walk_catches_a_key_without_its_unit():
    assert unitless_leaves({"start": {"roll": 0.26}, "t_s": [0.0, 1.0], "beats": 3}) == [
        "start.roll"]
    assert unitless_leaves({"start_m": {"x": 0.001}, "v": {"vx_m_s": 1.0}}) == []


def _json(capsys, *argv) -> dict:
    assert main([*argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_every_number_of_fly_json_names_its_unit(capsys):
    """An onboard LQR flight (the estimator's errors are in it), 15 wingbeats."""
    rec = _json(capsys, "fly", "--controller", "lqr", "--start", "roll=5,pitch=5,x=2",
                "--duration", "0.1")
    assert rec["scenario"]["start"]["roll_rad"] == pytest.approx(0.08726646259971647)
    assert rec["scenario"]["start"]["x_m"] == pytest.approx(0.002)
    assert set(rec["summary"]["estimation_rms"]) >= {"roll_rad", "vz_m_s", "wx_rad_s"}
    assert unitless_leaves(rec) == []


@pytest.mark.parametrize("argv", [("forces",), ("simulate", "--beats", "2")])
def test_every_number_of_forces_and_simulate_json_names_its_unit(capsys, argv):
    assert unitless_leaves(_json(capsys, *argv)) == []
