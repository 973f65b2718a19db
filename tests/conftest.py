"""Shared fixtures."""

from __future__ import annotations

import pytest

from heli_sitl.model.params import Vehicle, load_vehicle


def pytest_sessionstart(session: pytest.Session) -> None:
    """The kernels of the SITL, the autopilot and the model built once before the tests
    (heli_sitl.warmup; nothing on a warm cache): on a cold one, every test that starts a SITL or
    an autopilot would compile them in its own processes, several at once, within its timeouts."""
    from heli_sitl import warmup

    capture = session.config.pluginmanager.getplugin("capturemanager")
    with capture.global_and_fixture_disabled():
        warmup.ensure(("sitl", "autopilot", "model"), "tests")


@pytest.fixture(scope="session")
def helion() -> Vehicle:
    return load_vehicle()


@pytest.fixture(scope="session")
def hover_trim(helion):
    from heli_sitl.model.trim import trim

    return trim(helion)
