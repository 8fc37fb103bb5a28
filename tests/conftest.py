"""Fixtures shared by the test modules: the default vehicle, its hover trim and its periodic
hover orbit, computed once per session (the orbit takes a few seconds)."""

from __future__ import annotations

import pytest

import vifs_sym as vs
from ocp.trim import hover_trim, periodic_orbit


@pytest.fixture(scope="session")
def blowfly():
    return vs.Insect.preset("blowfly_mfi")


@pytest.fixture(scope="session")
def trim(blowfly):
    return hover_trim(blowfly)


@pytest.fixture(scope="session")
def orbit(blowfly, trim):
    return periodic_orbit(blowfly, trim)
