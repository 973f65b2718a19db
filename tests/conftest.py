"""Shared fixtures."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from heli_sitl.model.params import Vehicle, load_vehicle


def pytest_sessionstart(session: pytest.Session) -> None:
    """Every compiled part (the SITL, the autopilot, the model, the diagnosis) built once before
    the tests (heli_sitl.warmup; nothing on a warm cache): on a cold one, every test that starts a
    SITL or an autopilot would compile them in its own processes, several at once, within its
    timeouts, and a command's one-line answer would follow its compile announcement."""
    from heli_sitl import warmup

    capture = session.config.pluginmanager.getplugin("capturemanager")
    with capture.global_and_fixture_disabled():
        warmup.ensure(tuple(warmup.PARTS), "tests")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Test workers (pytest-xdist, ``--dist loadgroup``) take whole modules, so that a module's
    fixtures (a flight, a running vehicle) are made once; the modules that use `heli-sitl run`'s
    well-known ports share one group (their ``pytestmark``) and so never run at the same time; a
    test marked with a group of its own goes there (a long module's independent part)."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))


@pytest.fixture(scope="session")
def helion() -> Vehicle:
    return load_vehicle()


@pytest.fixture(scope="session")
def hover_trim(helion):
    from heli_sitl.model.trim import trim

    return trim(helion)


@pytest.fixture(scope="session")
def delay_flight(tmp_path_factory):
    """The SITL and the autopilot fly with a concealed 40 ms servo delay (tests/_delay_flight.py):
    its link log, a ground station's log and the SITL's ground truth at every frame."""
    sys.path.insert(0, str(Path(__file__).parent))
    from _delay_flight import fly

    return fly(tmp_path_factory.mktemp("delay_flight"))
