"""hapticlog's operators end a lerobot-record episode when their protocol is complete.

lerobot-record (0.6.1) ends an episode only when `--dataset.episode_time_s` of wall time has
passed or when `events["exit_early"]` is set, the flag its keyboard listener sets for the right
arrow key ("save this episode, go on"; lerobot/scripts/lerobot_record.py, record_loop). A
simulated episode's length in frames then depends on how fast the loop ran, and lerobot-train can
draw each sample from an episode's first frame only when every episode has exactly 2400 frames
(lerobot_policy_haptic_lfd.lerobot_train_haptic_lfd). The events dict is created by
`init_keyboard_listener()` inside `record()` and reaches no robot or teleoperator, so
`install_episode_end()` wraps the name lerobot_record calls to keep a reference to it, and
`end_episode()` sets LeRobot's own flag: the loop records the frame being made, then saves the
episode. Outside lerobot-record (lerobot-teleoperate, a Python caller) it does nothing.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from types import ModuleType

Events = dict[str, bool]  # lerobot-record's keyboard flags: exit_early, rerecord_episode, stop_recording

_EVENTS: list[Events] = []  # the events dict of the running lerobot-record, once it made one


def _remembering[**P](original: Callable[P, tuple[object, Events]]) -> Callable[P, tuple[object, Events]]:
    @functools.wraps(original)
    def init_keyboard_listener(*args: P.args, **kwargs: P.kwargs) -> tuple[object, Events]:
        listener, events = original(*args, **kwargs)
        _EVENTS[:] = [events]
        return listener, events

    init_keyboard_listener._hapticlog_episode_end = True  # type: ignore[attr-defined]
    return init_keyboard_listener


def record_modules() -> list[ModuleType]:
    """lerobot-record's module(s), if loaded: its console script imports it before LeRobot imports
    the plugins; `python -m` runs it as __main__. Empty in every other program."""
    modules = (sys.modules.get(name) for name in ("lerobot.scripts.lerobot_record", "__main__"))
    return [m for m in modules if m is not None and callable(getattr(m, "record_loop", None))]


def install_episode_end() -> None:
    """Idempotent: wrap `init_keyboard_listener` in lerobot-record's module, if it is loaded."""
    from hapticlog.lerobot_version import check_lerobot_version, require

    for module in record_modules():
        check_lerobot_version()
        require(module, "init_keyboard_listener")
        current = getattr(module, "init_keyboard_listener", None)
        if current is not None and not getattr(current, "_hapticlog_episode_end", False):
            module.init_keyboard_listener = _remembering(current)  # type: ignore[attr-defined]


def end_episode() -> None:
    """Ask the running lerobot-record loop to save the episode after the current frame."""
    if _EVENTS:
        _EVENTS[0]["exit_early"] = True
