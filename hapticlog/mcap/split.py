"""Splitting the resampled frames into an episode (`split_frames`).

The exploration (200 press + 200 lateral frames) starts at `explore_start` (seconds from t0) if
given, else at the first `press` among the phase marks (the phase topic's, or those the bag's own
hapticlog metadata puts there: `export mcap --no-phase`), else at the first frame whose |fz|
exceeds `contact_threshold` (N; the sensor must be tared). A demonstration adds 2000 wipe frames
starting at `demo_start` if given, else at the first `wipe` mark, else right after the
exploration. Kind "auto" means the dataset's kind, else demo when the bag is long enough for one
(or names a wipe start), exploration otherwise; a kind chosen so that the recording contradicts
(4 s or more beyond an exploration, a wipe, the metadata's kind) is refused, naming the options,
not cut (`_refuse_unsaid_kind`). The whole import of a bag is hapticlog.mcap.convert."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
import numpy.typing as npt

from hapticlog.episode import (
    DEMO_FRAMES,
    EXPLORATION_FRAMES,
    FPS,
    PHASES,
    WIPE_FRAMES,
    Episode,
    exploration_phases,
)
from hapticlog.errors import HapticlogError
from hapticlog.mcap.messages import FRAME_NS, KINDS, MAX_UNSAID_TAIL_FRAMES
from hapticlog.mcap.resample import Resampled
from hapticlog.mcap.ros_topics import DEFAULT_CONTACT_THRESHOLD_N


def _frame_at(seconds: float, flag: str, n: int) -> int:
    if not np.isfinite(seconds) or seconds < 0:
        raise HapticlogError(f"{flag} must be a non-negative number of seconds, got {seconds}")
    k = round(seconds * FPS)
    if k >= n:
        raise HapticlogError(f"{flag}={seconds:g} s is past the end of the recording ({n / FPS:.2f} s of overlap)")
    return k


AFTER_EXPLORATION = "right after the exploration"  # the wipe start rule when nothing names one


def _demo_fits(n: int) -> str:
    """Where a demonstration fits in `n` frames, said in the option that puts it there."""
    if n > DEMO_FRAMES:
        return f"a demonstration fits with --explore-start from 0 to {(n - DEMO_FRAMES) / FPS:.2f}"
    if n == DEMO_FRAMES:
        return "a demonstration fits only with --explore-start 0"
    return f"the whole recording ({n} frames, {n / FPS:.2f} s) is too short for a demonstration ({DEMO_FRAMES})"


def _refuse_unsaid_kind(
    kind: str,
    n: int,
    e: int,
    how: str,
    names_a_wipe: bool,
    dataset_kind: str | None,
    bag_layout: tuple[str, int] | None,
) -> None:
    """Refuse a kind hapticlog chose (auto, or the dataset's at --root) that the recording
    contradicts, rather than cut it: the bag's metadata names another kind; or an exploration
    from a recording that names a wipe, or holds MAX_UNSAID_TAIL_FRAMES (4 s) or more after the
    exploration. One line: what was found, then the options that say what it is."""
    have, tail = n - e, n - e - EXPLORATION_FRAMES
    chose = f"the kind of the dataset at --root ({dataset_kind})" if dataset_kind else "--kind auto"
    found = f"{have} frames ({have / FPS:.2f} s) from the exploration start ({how}, {e / FPS:.2f} s)"
    fits = _demo_fits(n)
    starts = "--explore-start S [--demo-start S] (seconds from the start of the overlap)"
    keep = f"--kind exploration to keep only the {EXPLORATION_FRAMES} exploration frames"
    if dataset_kind is None:
        options = f"pass {keep}, or --kind demo with {starts}; {fits}"
    elif dataset_kind == "exploration":
        options = f"pass {keep} in this dataset, or import it into a demo dataset's --root"
    else:
        options = f"pass --kind demo with {starts} to import it into this dataset ({fits}), or import it into an exploration dataset's --root"
    if bag_layout is not None and bag_layout[0] != kind:
        said, frames = bag_layout
        raise HapticlogError(
            f"the bag's hapticlog metadata says it is a {said} episode of {frames} frames, but it holds {found}, "
            f"and {chose} makes it {'an' if kind == 'exploration' else 'a'} {kind}; hapticlog does not guess "
            f"which is right: {options}"
        )
    if kind != "exploration":
        return
    if names_a_wipe:
        raise HapticlogError(
            f"the recording names a wipe (it is a demonstration), but {chose} makes it an exploration, which "
            f"would cut it to its first {EXPLORATION_FRAMES} frames; {options}"
        )
    if tail >= MAX_UNSAID_TAIL_FRAMES:
        raise HapticlogError(
            f"the recording holds {found}: {tail} frames ({tail / FPS:.2f} s) more than an exploration "
            f"({EXPLORATION_FRAMES} frames), so it is not one, and {chose} makes it an exploration, which would "
            f"cut them off; say what it is: {options}"
        )


def split_frames(
    res: Resampled,
    *,
    kind: str = "auto",
    explore_start: float | None = None,
    demo_start: float | None = None,
    contact_threshold: float = DEFAULT_CONTACT_THRESHOLD_N,
    phase_marks: Iterable[tuple[int, str]] = (),
    marks_from: str = "phase topic",
    dataset_kind: str | None = None,
    bag_layout: tuple[str, int] | None = None,
) -> tuple[Episode, str, dict[str, Any], list[str]]:
    """Cut the resampled frames into an exploration (400) or demonstration (2400) episode.

    Returns (episode, kind, split description, notes). `explore_start`/`demo_start` are seconds
    from the first grid frame. `marks_from` names where `phase_marks` came from, for messages.
    `dataset_kind`: the kind of the dataset the episode goes into, which `kind="auto"` takes.
    `bag_layout`: (kind, frames) the bag's hapticlog metadata names. A kind chosen here (auto or
    the dataset's) that the recording's length or metadata contradicts is refused, naming the
    options that say what it is (`_refuse_unsaid_kind`); a kind given is followed.
    """
    if kind not in KINDS:
        raise HapticlogError(f"unknown kind {kind!r}; expected one of {', '.join(KINDS)}")
    n = len(res)
    notes: list[str] = []
    marks = list(phase_marks)

    def mark_frame(name: str) -> int | None:
        for t, p in marks:
            if p == name:
                return round((t - res.t0_ns) / FRAME_NS)
        return None

    if explore_start is not None:
        e, how = _frame_at(explore_start, "--explore-start", n), "explore_start"
    elif (press := mark_frame("press")) is not None:
        e, how = press, marks_from
        if not 0 <= e < n:
            raise HapticlogError(f"the {marks_from} starts the press at frame {e}, outside the {n} recorded frames")
    else:
        if not (np.isfinite(contact_threshold) and contact_threshold > 0):
            raise HapticlogError(f"the contact threshold must be a positive force in N, got {contact_threshold}")
        over = np.flatnonzero(np.abs(res.force[:, 2]) > contact_threshold)
        if len(over) == 0:
            raise HapticlogError(
                f"no contact found: |fz| never exceeds {contact_threshold:g} N (max {np.abs(res.force[:, 2]).max():.3g} N); "
                "pass --explore-start or a lower --contact-threshold"
            )
        e, how = int(over[0]), f"first contact (|fz| > {contact_threshold:g} N)"

    chosen = kind == "auto"  # the kind is hapticlog's choice, not the user's
    if chosen and dataset_kind is not None:
        kind = dataset_kind
    if kind == "exploration" and demo_start is not None:
        raise HapticlogError("--demo-start was given for an exploration, which has no wipe; drop it or use --kind demo")
    d: int | None = None
    if demo_start is not None:
        d, dhow = _frame_at(demo_start, "--demo-start", n), "demo_start"
    elif mark_frame("wipe") is not None:
        d, dhow = mark_frame("wipe"), marks_from
    if kind == "auto":
        kind = "demo" if d is not None or n - e >= DEMO_FRAMES else "exploration"

    have = n - e
    if have < EXPLORATION_FRAMES:
        raise HapticlogError(
            f"the recording is too short: {have} frames ({have / FPS:.2f} s) from the exploration start "
            f"({how}, {e / FPS:.2f} s), an exploration needs {EXPLORATION_FRAMES} ({EXPLORATION_FRAMES / FPS:g} s)"
        )
    if chosen:
        _refuse_unsaid_kind(kind, n, e, how, d is not None and kind == "exploration", dataset_kind, bag_layout)
    if kind == "demo" and d is None:
        d, dhow = e + EXPLORATION_FRAMES, AFTER_EXPLORATION
    parts = [(e, e + EXPLORATION_FRAMES)]
    phases = [exploration_phases()]
    split = {"explore_start_frame": e, "explore_start_rule": how}
    if kind == "demo":
        assert d is not None
        if d < e + EXPLORATION_FRAMES:
            raise HapticlogError(
                f"the wipe start ({dhow}, {d / FPS:.2f} s) is before the exploration ends ({(e + EXPLORATION_FRAMES) / FPS:.2f} s)"
            )
        if n - d < WIPE_FRAMES:
            raise HapticlogError(
                f"the recording is too short for a demonstration: {max(n - d, 0)} wipe frames "
                f"({max(n - d, 0) / FPS:.2f} s) from {d / FPS:.2f} s, a demonstration needs {WIPE_FRAMES} "
                f"({WIPE_FRAMES / FPS:g} s); use --kind exploration to import only the exploration"
                + (f" ({_demo_fits(n)})" if dhow == AFTER_EXPLORATION and how != "explore_start" else "")
            )
        parts.append((d, d + WIPE_FRAMES))
        phases.append(np.full(WIPE_FRAMES, PHASES.index("wipe")))
        split.update(wipe_start_frame=d, wipe_start_rule=dhow)
        if d > e + EXPLORATION_FRAMES:
            notes.append(f"dropped {d - e - EXPLORATION_FRAMES} frames between the exploration and the wipe")
    end = parts[-1][1]
    if e > 0:
        notes.append(f"dropped {e} frames ({e / FPS:.2f} s) before the exploration start ({how})")
    if n > end:
        notes.append(f"dropped {n - end} frames ({(n - end) / FPS:.2f} s) after the {kind} episode")

    def cut(a: npt.NDArray[Any]) -> npt.NDArray[Any]:
        return np.concatenate([a[s:t] for s, t in parts])

    state = cut(res.state)
    if res.action is not None:
        action = cut(res.action)
    else:
        # no command topic: the command of frame t is taken as the position measured at t+1
        nxt = np.minimum(np.arange(n) + 1, n - 1)
        action = cut(res.state[nxt])
        notes.append("no command topic: action[t] is the measured position of frame t+1")
    episode = Episode(cut(res.force), state, action, np.concatenate(phases))
    return episode, kind, split, notes
