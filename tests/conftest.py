"""Shared fixtures: one connected simulated arm per test module."""

from __future__ import annotations

import pytest

import hapticlog  # noqa: F401  (quiets torchcodec's FFmpeg traceback before lerobot is imported)


@pytest.fixture(scope="module")
def robot():
    from hapticlog.robots import PyBulletIiwa, PyBulletIiwaConfig

    r = PyBulletIiwa(PyBulletIiwaConfig())
    r.connect()
    yield r
    r.disconnect()


def pytest_collection_modifyitems(items):
    """Modules with slow or Ray tests first (stable: each module keeps its order): `./hl test` hands
    whole modules to two xdist workers in this order, so the long ones start early and the two
    workers finish together instead of one waiting on a long module collected last. The longest
    (test_ray_cluster: a quarter of the suite's test time on CI's machine) leads."""
    heavy = {item.module for item in items if item.get_closest_marker("slow") or item.get_closest_marker("ray")}
    items.sort(key=lambda item: (item.module not in heavy, item.module.__name__ != "test_ray_cluster"))
