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
