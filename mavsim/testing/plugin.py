"""The pytest plugin (entry point ``pytest11``: ``mavsim``): fixtures for agent-behaviour tests.

Loading it costs a pydantic import: the simulator, torch, zenoh and Rerun load only when a
test runs an episode. Disable it with ``pytest -p no:mavsim``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from mavsim.testing import faults as _faults
from mavsim.testing.scenario import Scenario

SHORT_STEPS = 10
SHORT_INTERVAL_S = 1.0


@pytest.fixture
def mavsim_scene() -> Any:
    """The default scene, shortened for tests: ``SHORT_STEPS`` steps, CP interval 1 s (the
    ego decides at step 3)."""
    from mavsim.scene import DEFAULT_SCENE, load_scene

    return load_scene(
        DEFAULT_SCENE, {"episode.steps": SHORT_STEPS, "cp.interval_s": SHORT_INTERVAL_S}
    )


@pytest.fixture
def mavsim_scenario() -> Scenario:
    """A fresh ``Scenario`` over the default scene (``.build()`` it)."""
    return Scenario()


@pytest.fixture
def dead_radio() -> Callable[[str], _faults.RadioFault]:
    """``dead_radio(agent)(scene)``: the agent's radio is dead."""
    return _faults.dead_radio


@pytest.fixture
def forced_drops() -> Callable[..., _faults.RadioFault]:
    """``forced_drops(cause, sender=, receiver=, probability=)(scene)``."""
    return _faults.forced_drops


@pytest.fixture
def extra_delay() -> Callable[..., _faults.RadioFault]:
    """``extra_delay(steps, sender=, receiver=)(scene)``."""
    return _faults.extra_delay


@pytest.fixture(autouse=True)
def _mavsim_record_dir(request: pytest.FixtureRequest) -> Iterator[None]:
    """``run_episode(record=True)`` writes into the running test's ``tmp_path`` (created only
    when a test records)."""
    from mavsim.testing.run import RECORD_DIR

    def tmp() -> Path:
        return request.getfixturevalue("tmp_path")

    token = RECORD_DIR.set(tmp)
    yield
    RECORD_DIR.reset(token)
