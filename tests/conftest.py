"""Shared test setup: one JAX CPU device per core (jaxqnav.use_cpu_cores), set before JAX starts."""

import os
import sys

import pytest

import jaxqnav

jaxqnav.use_cpu_cores()  # before any test runs JAX

sys.path.insert(0, os.path.dirname(__file__))


@pytest.fixture(scope="session")
def teleport():
    return jaxqnav.make("TeleportGrid-10x10")


@pytest.fixture(scope="session")
def static20():
    return jaxqnav.make("StaticGrid-20x20")


@pytest.fixture(autouse=True)
def _close_figures():
    """Close the figures a test opened (plot tests return live figures)."""
    yield
    if "matplotlib.pyplot" in sys.modules:
        sys.modules["matplotlib.pyplot"].close("all")
