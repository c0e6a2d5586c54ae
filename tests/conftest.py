"""Shared fixtures. Small frames keep behaviour tests fast where pixels do not matter: the
teachers read the simulator state, and 40x30 keeps the paper's 4:3 field of view."""
from __future__ import annotations

import pytest

import navsuite  # noqa: F401  (registers the ids)
from navsuite.envs.registration import MUJOCO_TASKS, make_env

SMALL = {"width": 40, "height": 30}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Tests marked ``long`` (minutes each) first. ``make test`` runs ``-n 2 --dist loadfile
    --no-loadscope-reorder``, which hands out whole modules in collection order (without the flag
    xdist puts the modules with most tests first): each long module then starts at once on a worker
    of its own and the short ones fill in beside it, instead of one long test being the tail that
    the other worker waits for (that tail took ``make test`` past 10 minutes)."""
    items.sort(key=lambda item: item.get_closest_marker("long") is None)


@pytest.fixture(params=MUJOCO_TASKS)
def mujoco_task(request) -> str:
    return request.param


def small_env(task: str, **kwargs):
    return make_env(task, **{**SMALL, **kwargs})


def _tensorboard_tags(run_dir) -> set[str]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir))
    events.Reload()
    return set(events.Tags()["scalars"])


@pytest.fixture
def tensorboard_tags():
    """``tensorboard_tags(run_dir)``: the scalar tags a run wrote to TensorBoard."""
    return _tensorboard_tags
