"""Counts and physical options are refused in one line outside a stated range (issue 22 item 5):
`record explore --episodes` past 10_000_000 recorded until killed, and `--demonstrator-option
max_approach=1e9` (or any other option far outside what a person could do) was accepted."""

from __future__ import annotations

import dataclasses

import pytest
from cli_refusals import refused as _refused
from typer.testing import CliRunner

from hapticlog.cli import app
from hapticlog.errors import HapticlogError
from hapticlog.record.demonstrator import RANGES, DemonstratorConfig
from hapticlog.record.recorder import MAX_EXPLORATION_EPISODES

runner = CliRunner()


@pytest.mark.parametrize("episodes", ["99999999999999999999999", str(MAX_EXPLORATION_EPISODES + 1)])
def test_record_explore_caps_the_episode_count(tmp_path, episodes):
    root = tmp_path / "ex"
    _refused(
        ["record", "explore", "--root", root, "--episodes", episodes],
        f"--episodes must be between 1 and {MAX_EXPLORATION_EPISODES:_}",
        f"got {episodes}",
    )
    assert not root.exists()
    assert f"{MAX_EXPLORATION_EPISODES:_}" in runner.invoke(app, ["record", "explore", "--help"]).output


def test_max_approach_1e9_is_refused_before_anything_is_recorded(tmp_path):
    root = tmp_path / "d"
    _refused(
        ["record", "demo", "--root", root, "--sponges", "k1-f1", "--demonstrator-option", "max_approach=1e9"],
        "demonstrator option max_approach=1000000000.0: expected a number in (0, 0.3] m",
    )
    assert not root.exists()


def test_every_numeric_demonstrator_option_has_a_physical_range():
    numeric = [
        f.name
        for f in dataclasses.fields(DemonstratorConfig)
        if f.type in ("float", float) and f.name not in ("centre",)
    ]
    assert sorted(numeric) == sorted(RANGES), "a new option needs a range in RANGES (and docs/demonstrator.md)"
    from hapticlog.record.lab_demonstrator import lab_demonstrator_config

    lab_demonstrator_config()  # the defaults and the lab demonstrator's values are inside them
    DemonstratorConfig()


@pytest.mark.parametrize("name", sorted(RANGES))
def test_a_demonstrator_option_outside_its_range_is_refused(name):
    ends, lo, hi, _, _ = RANGES[name]
    for value in (hi * 10 + 1, lo - 1 if ends[0] == "[" else lo, 1e9):
        with pytest.raises(HapticlogError, match=rf"demonstrator option {name}=.*: expected a number in \{ends[0]}"):
            DemonstratorConfig(**{name: value})
    if ends[1] == "]":
        DemonstratorConfig(**{name: hi})  # the stated ends are inside
    if ends[0] == "[":
        DemonstratorConfig(**{name: lo})


def test_demonstrator_ranges_are_documented():
    from pathlib import Path

    text = (Path(__file__).parents[1] / "docs/demonstrator.md").read_text()
    for name in RANGES:
        assert f"| `{name}` |" in text, name
