"""The discrete gust as model parameters: the wind it adds is the closed-form "1 - cosine"
profile, and gusts of any speed, direction and timing share one Function (one compile)."""

import math

import numpy as np
import pytest

from vifs_sym import FlightModel
from vifs_sym.environment import DiscreteGust, Environment


@pytest.fixture(scope="module")
def models(blowfly):
    gust = DiscreteGust(speed=0.4, direction=(1.0, 2.0, -0.5), start=0.02, duration=0.03)
    return (FlightModel(blowfly, environment=Environment(gusts=gust)), FlightModel(blowfly),
            gust)


def _state(model):
    x = model.x0.copy()
    x[model.state.index("vx")] = 0.05  # moving through the air: the wind matters
    x[model.state.index("wz")] = 3.0
    return x


@pytest.mark.parametrize("t", [0.021, 0.035, 0.049])
def test_inside_the_gust_the_model_sees_the_closed_form_wind(models, t):
    """The gusty model at t equals the still model with a steady wind of
    speed (1 - cos(2 pi (t - start) / duration)) / 2 along the unit direction."""
    gusty, still, g = models
    d = np.asarray(g.direction) / np.linalg.norm(g.direction)
    wind = g.speed * 0.5 * (1 - math.cos(2 * math.pi * (t - g.start) / g.duration)) * d
    p = still.p0.copy()
    for i, c in enumerate("xyz"):
        p[still.param.index(f"wind_{c}")] += wind[i]
    x = _state(still)
    a = gusty.dynamics(x, gusty.u0, gusty.p0, t).full().ravel()
    b = still.dynamics(x, still.u0, p, t).full().ravel()
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())


@pytest.mark.parametrize("t", [0.0, 0.0199, 0.0501, 0.2])
def test_outside_the_gust_the_air_is_the_presets(models, t):
    gusty, still, _ = models
    x = _state(still)
    np.testing.assert_array_equal(gusty.dynamics(x, gusty.u0, gusty.p0, t).full(),
                                  still.dynamics(x, still.u0, still.p0, t).full())


def test_every_gust_is_the_same_function_with_other_parameters(blowfly, models):
    gusty, _, g = models
    other = FlightModel(blowfly, environment=Environment(gusts=DiscreteGust(speed=-0.1)))
    assert other.function.serialize() == gusty.function.serialize()
    names = list(DiscreteGust.PARAMS)
    np.testing.assert_allclose(other.p0[[other.param.index(n) for n in names]],
                               [-0.1, 0.0, 1.0, 0.0, 0.1, 0.05])
    assert gusty.param.size == other.param.size == FlightModel(blowfly).param.size + 6
