"""The four model classes satisfy the declared Model protocol (vifs_sym/protocol.py), and all but
the fitted one ModelWithOutputs, what the integrators take.

isinstance against a runtime_checkable Protocol only asks that the names exist; here each
member is also checked for its kind and type (a property where the protocol has a property,
an instance of the annotated type otherwise) and the dynamics Function for the signature the
integrators call it with: (x, u, p, t) -> xdot of sizes (nx, nu, param.size, 1) -> nx.
"""

from __future__ import annotations

import inspect
import typing

import numpy as np
import pytest

import vifs_sym as vs
from vifs_sym.averaging import AveragedModel
from vifs_sym.controls import ControlMap
from vifs_sym.fitted import FitBox, FittedAveragedModel
from vifs_sym.generator import CommandedModel
from vifs_sym.protocol import Model, ModelWithOutputs


@pytest.fixture(scope="module")
def models(blowfly, trim, tmp_path_factory):
    cmap = ControlMap(trim.u)
    box = FitBox.around(0.1, 5.0, np.radians([5.0, 3.0, 5.0, 5.0] * 2))
    with pytest.MonkeyPatch.context() as mp:  # the fit's cache: a fresh one, not the user's
        mp.setenv("VIFS_CACHE_DIR", str(tmp_path_factory.mktemp("cache")))
        fitted = FittedAveragedModel(blowfly, cmap, box, degree=2, n_fit=128, seed=3)
    return {
        "FlightModel prescribed": vs.FlightModel(blowfly, drive="prescribed"),
        "FlightModel actuator": vs.FlightModel(blowfly, drive="actuator"),
        "AveragedModel": AveragedModel(blowfly, 8, cmap),
        "AveragedModel located": AveragedModel(blowfly, 16, cmap, quadrature="located"),
        "FittedAveragedModel": fitted,
        "CommandedModel": CommandedModel(blowfly, cmap.u_base),
    }


MEMBERS = ["state", "input", "param", "x0", "u0", "p0", "drive", "dynamics", "nx", "nu"]


def test_the_protocol_is_the_surface_declared():
    """The members checked below are the protocol's, no more, no fewer."""
    declared = set(typing.get_type_hints(Model)) | {
        n for n, v in vars(Model).items() if isinstance(v, property)}
    assert declared == set(MEMBERS)


@pytest.mark.parametrize("name", ["FlightModel prescribed", "FlightModel actuator",
                                  "AveragedModel", "AveragedModel located",
                                  "FittedAveragedModel", "CommandedModel"])
def test_each_model_class_satisfies_the_protocol(models, name):
    m = models[name]
    assert isinstance(m, Model)
    for member, kind in typing.get_type_hints(Model).items():
        assert isinstance(getattr(m, member), kind), f"{name}.{member}: not a {kind.__name__}"
    for member in ("nx", "nu"):
        assert isinstance(inspect.getattr_static(type(m), member), property), member
    assert (m.nx, m.nu) == (m.state.size, m.input.size)
    assert m.x0.shape == (m.nx,) and m.u0.shape == (m.nu,) and m.p0.shape == (m.param.size,)
    f = m.dynamics
    assert f.name_in()[:4] == ["x", "u", "p", "t"] and f.name_out() == ["xdot"]
    assert [f.size_in(i) for i in range(4)] == [(m.nx, 1), (m.nu, 1), (m.param.size, 1), (1, 1)]
    assert f.size_out(0) == (m.nx, 1)


def test_something_without_dynamics_is_not_a_model(models):
    """The isinstance check above is not vacuous: drop one member and it fails."""

    class Partial:
        def __init__(self, m):
            for n in MEMBERS:
                if n not in ("dynamics", "nx", "nu"):
                    setattr(self, n, getattr(m, n))
            self.nx, self.nu = m.nx, m.nu

    assert not isinstance(Partial(models["FlightModel prescribed"]), Model)


@pytest.mark.parametrize("name", ["FlightModel prescribed", "FlightModel actuator",
                                  "AveragedModel", "AveragedModel located", "CommandedModel"])
def test_the_models_with_outputs_satisfy_what_the_integrators_take(models, name):
    m = models[name]
    assert isinstance(m, ModelWithOutputs)
    assert isinstance(m.output, vs.Layout) and isinstance(m.y_function, type(m.dynamics))
    f = m.y_function
    assert f.name_in()[:4] == ["x", "u", "p", "t"] and f.name_out() == ["y"]
    assert [f.size_in(i) for i in range(4)] == [(m.nx, 1), (m.nu, 1), (m.param.size, 1), (1, 1)]
    assert f.size_out(0) == (m.output.size, 1)


def test_the_fitted_model_has_no_outputs(models):
    """It is a Model, not one with outputs: nothing simulates it through the integrators."""
    assert not isinstance(models["FittedAveragedModel"], ModelWithOutputs)
