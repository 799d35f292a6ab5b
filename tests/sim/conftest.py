"""Shared fixtures for the simulator tests: small, fast rigs."""

from __future__ import annotations

import pytest

from sim.rig import open_simulated_rig


@pytest.fixture
def make_rig():
    """Factory for a 320x256 simulated rig; keyword options go to open_simulated_rig."""
    def make(**options):
        options.setdefault("camera_width", 320)
        return open_simulated_rig(**options)
    return make


@pytest.fixture
def rig(make_rig):
    return make_rig()
