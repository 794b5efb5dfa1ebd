"""Recording demonstration datasets: per sponge, the standard exploration then a kinaesthetic
wiping demonstration (the simulated demonstrator, or a person moving a real arm), one episode per
sponge, appended to a demo dataset recorded with the same settings."""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from hapticlog.dataset.files import a_dataset
from hapticlog.dataset.reader import read_hapticlog_meta
from hapticlog.dataset.writer import HapticDatasetWriter
from hapticlog.episode import LIFT_FRAMES, Episode
from hapticlog.errors import HapticlogError
from hapticlog.record.recorder import RecordSummary, sigterm_as_interrupt
from hapticlog.robots.factory import is_simulated, make_robot_from_spec
from hapticlog.robots.options import config_from_options
from hapticlog.robots.protocol import KinaestheticRobot, SimulatedRobot, is_a
from hapticlog.sponges import Sponge

if TYPE_CHECKING:
    from hapticlog.robots.pacing import JitterReport


def demo_seed(seed: int, episode_index: int) -> int:
    """The demonstrator's variability seed for one episode: depends on (seed, episode index)."""
    import numpy as np

    return int(np.random.SeedSequence([seed, episode_index]).generate_state(1)[0])


def _check_same_demo_settings(
    root: Path, prior: dict[str, Any], recording: dict[str, Any], config: dict[str, Any], episodes: list[dict[str, Any]]
) -> None:
    """Refuse to add to a demo dataset episodes recorded with another seed, robot, table or
    demonstrator: they would not be the demonstrations the dataset describes."""
    for key in ("seed", "robot", "table_height"):
        if key in prior and prior[key] != recording[key]:
            flag = {"seed": "--seed", "robot": "--robot"}.get(key, key)
            raise HapticlogError(
                f"{root} was recorded with {flag} {prior[key]!r}, not {recording[key]!r}; adding to it would mix "
                "two recordings (use the same settings, or another --root)"
            )
    for extra in episodes:
        earlier = {k: v for k, v in extra.get("demonstrator", {}).items() if k != "seed"}
        for key, value in earlier.items():
            now = config.get(key)
            if (list(now) if isinstance(now, tuple) else now) != value:
                raise HapticlogError(
                    f"{root} was recorded with --demonstrator-option {key}={json.dumps(value)}, not {json.dumps(now)}; "
                    "adding to it would mix two demonstrators (use the same options, or another --root)"
                )


def record_demos(
    root: str | Path,
    sponges: list[Sponge],
    seed: int = 0,
    *,
    robot: KinaestheticRobot | None = None,
    demonstrator: dict[str, Any] | None = None,
    realtime: bool = False,
    resume: bool = False,
    on_episode: Callable[[int, Episode, object], None] | None = None,
    prompt: Callable[[str], None] | None = None,
    lift_frames: int = LIFT_FRAMES,
) -> RecordSummary:
    """For each sponge, one episode: the standard exploration (frames 0-399), the lift clear of the
    sponge (`LIFT_FRAMES` frames, phase `transit`, recorded so that the actions are the arm's whole
    command history), then a kinaesthetic demonstration (2000 frames, `wipe`): 2440 frames, read back
    as the protocol's 2400. Appends to an existing demo dataset. `lift_frames` other than
    hapticlog.episode.LIFT_FRAMES is the previous study's (hapticlog.study.config.STUDY_LIFT_FRAMES).

    A dataset holds one demonstration per sponge: a sponge it already holds is refused, unless
    `resume`, which skips those and records the rest (the way to finish an interrupted run).
    Adding to a dataset recorded with another seed, robot, table height or demonstrator options
    is refused either way. On the simulator the demonstrator model (hapticlog.record.demonstrator) moves
    the compliant arm; on a real arm a person does, `prompt(message)` is called before each
    sponge (mount it, then go), and the loop is always paced to 100 Hz.
    """
    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.record.demonstrator import DemonstratorConfig, check_wipe, demonstrate, record_kinaesthetic
    from hapticlog.record.exploration import explore
    from hapticlog.robots.pacing import PacedRobot
    from hapticlog.sponges import names
    from hapticlog.workspace import DEFAULT_TABLE_HEIGHT

    root = Path(root)
    # check the options before anything connects or moves
    options = dict(demonstrator or {})
    if "seed" in options:
        raise HapticlogError("--demonstrator-option seed: each episode's seed derives from --seed; use --seed")
    config = config_from_options(DemonstratorConfig, options, "--demonstrator-option", "the demonstrator")
    if resume:  # what is at root, said as it is: no folder, not a LeRobot dataset, another tool's...
        kind = read_hapticlog_meta(root)["kind"]  # (meta/hapticlog.json dropped by LeRobot's tools is fine)
        if kind != "demo":
            raise HapticlogError(f"--resume: {root} is {a_dataset(kind)}, not a demo dataset to continue")
    robot = make_robot_from_spec("sim") if robot is None else robot
    robot_name = getattr(robot, "name", type(robot).__name__)
    if not is_a(robot, KinaestheticRobot):
        raise HapticlogError(
            f"robot {robot_name!r} has no kinaesthetic (gravity-compensation) mode, so no demonstration can be "
            "recorded on it; see docs/robots.md"
        )
    connected_here = not robot.is_connected
    if connected_here:
        try:
            robot.connect()
        except ValueError as err:  # a config value the driver refuses (e.g. the sim's physics rate)
            raise HapticlogError(f"--robot-option: robot {robot_name!r}: {err}") from None
    recorded = 0
    interrupted = False
    jitter: list[tuple[int, JitterReport]] = []
    skipped: list[Sponge] = []
    try:
        simulated = is_simulated(robot)
        if simulated:
            from hapticlog.robots.sim.model import SPONGE_SIZE

            obs = robot.get_observation()  # the hand takes the arm where the exploration leaves it
            check_wipe(config, (obs["x"], obs["y"]), (SPONGE_SIZE[0] / 2, SPONGE_SIZE[1] / 2))
        table_height = getattr(robot, "table_height", DEFAULT_TABLE_HEIGHT)
        recording = {"seed": seed, "robot": robot_name, "table_height": table_height}
        writer = HapticDatasetWriter.open_or_create(root, "demo", recording=recording, commit_every=1)
        self_paced = realtime or not simulated
        with writer, sigterm_as_interrupt():
            if writer.num_episodes:
                held = HapticDataset.open(root, "demo")
                _check_same_demo_settings(
                    root,
                    writer.hl_meta.get("recording", {}),
                    recording,
                    dataclasses.asdict(config),
                    held.sponge_records,
                )
                # the same values (whatever the name) or the same name: a sponge already demonstrated
                done = {k for s in held.sponges for k in (s.values, s.name) if k is not None}
                skipped = [s for s in sponges if {s.values, s.name} & done]
                if skipped and not resume:
                    raise HapticlogError(
                        f"{root} already holds a demonstration of {', '.join(names(skipped))}; pass --resume to "
                        "record only the sponges it lacks, or choose another --root"
                    )
                sponges = [s for s in sponges if s not in skipped]
            t0 = time.perf_counter()
            try:
                for sponge in sponges:
                    index = writer.num_episodes
                    if simulated:
                        cast(SimulatedRobot, robot).set_sponge(sponge)  # is_simulated looks through proxies
                    elif prompt is not None:
                        prompt(f"mount sponge {sponge.name or sponge}, then press Enter")
                    exploration = explore(
                        PacedRobot(robot) if self_paced else robot,
                        record_lift=True,
                        lift_frames=lift_frames,
                    )
                    if not simulated and prompt is not None:
                        prompt("press Enter, then wipe the table in circles for 20 s (the arm goes compliant)")
                    # a fresh pacer for the demonstration, so the prompt's pause is not a "period"
                    paced = PacedRobot(robot) if self_paced else robot
                    if simulated:
                        episode_config = dataclasses.replace(config, seed=demo_seed(seed, index))
                        wipe = demonstrate(paced, episode_config)
                        extra: dict[str, Any] = {"demonstrator": dataclasses.asdict(episode_config)}
                    else:
                        wipe = record_kinaesthetic(paced)
                        extra = {}
                    episode = Episode.concat([exploration, wipe])
                    if self_paced:
                        report = cast(PacedRobot, paced).pacer.report()  # self_paced: made above
                        extra["pacing"] = report.to_json() if report else None
                        if report:
                            jitter.append((index, report))
                    writer.add_episode(episode, sponge, extra)
                    recorded += 1
                    if on_episode is not None:
                        on_episode(index, episode, sponge)
            except KeyboardInterrupt:
                interrupted = True
    finally:
        if connected_here:
            robot.disconnect()
    return RecordSummary(
        root,
        recorded,
        writer.num_episodes,
        time.perf_counter() - t0,
        interrupted,
        jitter,
        names(skipped) if resume else [],
    )
