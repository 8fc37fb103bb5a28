"""Fixtures shared by the test modules: the default vehicle, its hover trim and its periodic
hover orbit, computed once per session (the orbit takes a few seconds)."""

from __future__ import annotations

import signal

import pytest

import vifs_sym as vs
from ocp.trim import hover_trim, periodic_orbit

# A test run started as a background job (`cmd &` in a script, as CI may start it) has SIGINT
# ignored, and every process it starts inherits that, so vifs, which keeps an ignored signal
# ignored (nohup), would never see the tests' Ctrl-C. Give it back its default, as a terminal
# has it; the tests of an ignored signal ignore it themselves.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope="session")
def blowfly():
    return vs.Insect.preset("blowfly_mfi")


@pytest.fixture(scope="session")
def trim(blowfly):
    return hover_trim(blowfly)


@pytest.fixture(scope="session")
def orbit(blowfly, trim):
    return periodic_orbit(blowfly, trim)
