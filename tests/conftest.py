"""Shared fixtures."""

from __future__ import annotations

import pytest

from heli_sitl.model.params import Vehicle, load_vehicle


@pytest.fixture(scope="session")
def helion() -> Vehicle:
    return load_vehicle()


@pytest.fixture(scope="session")
def hover_trim(helion):
    from heli_sitl.model.trim import trim

    return trim(helion)
