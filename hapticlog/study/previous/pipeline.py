"""The paper's study end to end (Table I splits, Fig. 4, Table II, Figs. 5-7) in simulation.

Stages, each timed:
1. data: M_max exploration episodes on random sponges and one demonstration per grid sponge
   (reused from --explore/--demos or an earlier run in the output folder), plus a held-out
   labelled probe set of explorations for the latent-space probe;
2. pre-training: a VAE per (M, seed) on the first M explorations (all seeds of one M in one
   batched loop), plus encoders on pressing only and on lateral motion only (Fig. 7);
3. step 2: every (split, method, M, seed) motion decoder, all pre-trained ones in one batched loop
   and all baselines (joint encoder + decoder on demonstrations only) in another;
4. playback: on every test sponge of every split, the generated motion is played open loop in
   simulation, after the standard exploration, exactly as `hapticlog replay` does, and the
   demonstration's own motion is played back the same way as the force reference (the paper's
   Table II compares the force profiles of playing back demonstrated and generated motions);
5. analysis: RMSEs, significance tests, t-SNE, linear probes, figures and tables.

Exploring a test sponge again would give the demonstration's exploration bit for bit (the
simulation is deterministic from `reset_to_home`), so the demonstrations' explorations are the
test-time explorations.
"""

from __future__ import annotations

import json
import logging
import time
from contextlib import AbstractContextManager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from hapticlog.episode import EXPLORATION_FRAMES, PRESS_FRAMES
from hapticlog.errors import HapticlogError
from hapticlog.sponges import GRID
from hapticlog.study.config import STUDY_LIMITS, ExperimentConfig, split_sponges
from hapticlog.study.previous.analysis import analyse, latent_analysis
from hapticlog.study.previous.playback import play_all
from hapticlog.study.previous.records import Case, Playback, Run

if TYPE_CHECKING:
    from hapticlog.dataset.reader import HapticDataset


_log = logging.getLogger(__name__)


class Timer:
    def __init__(self) -> None:
        self.stages: dict[str, float] = {}

    def stage(self, name: str) -> AbstractContextManager[None]:
        timer = self

        class _Stage:
            def __enter__(self) -> None:
                self.t0 = time.perf_counter()
                _log.info("[experiment] %s ...", name)

            def __exit__(self, *exc: object) -> None:
                timer.stages[name] = round(time.perf_counter() - self.t0, 2)
                _log.info("[experiment] %s: %.1f s", name, timer.stages[name])

        return _Stage()


# -- stage 1: data ---------------------------------------------------------------------------


def _ensure_exploration(
    root: Path, episodes: int, seed: int, workers: int, *, may_extend: bool = True
) -> HapticDataset:
    from hapticlog.dataset.files import HAPTICLOG_META
    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.record.recorder import record_exploration

    if (root / HAPTICLOG_META).exists():
        ds = HapticDataset.open(root, "exploration")
        if ds.num_episodes >= episodes:
            return ds
        if not may_extend:
            raise HapticlogError(
                f"--explore {root} holds {ds.num_episodes} episodes, fewer than the {episodes} needed; "
                "record more with `hapticlog record explore --resume` or lower --episodes"
            )
        record_exploration(root, episodes, ds.meta["recording"].get("seed", seed), workers=workers, resume=True)
    else:
        record_exploration(root, episodes, seed, workers=workers)
    return HapticDataset.open(root, "exploration")


def _ensure_demos(root: Path, seed: int) -> HapticDataset:
    from hapticlog.dataset.files import HAPTICLOG_META
    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.record.demos import record_demos

    if not (root / HAPTICLOG_META).exists():
        from hapticlog.robots.pybullet_iiwa import PyBulletIiwa, PyBulletIiwaConfig
        from hapticlog.study.config import STUDY_LIFT_FRAMES, STUDY_MAX_RELATIVE_TARGET

        robot = PyBulletIiwa(PyBulletIiwaConfig(max_relative_target=STUDY_MAX_RELATIVE_TARGET))  # as it ran
        record_demos(root, list(GRID.values()), seed, robot=robot, lift_frames=STUDY_LIFT_FRAMES)
    ds = HapticDataset.open(root, "demo")
    missing = [n for n in GRID if not ds.episodes_of_sponge(n)]
    if missing:
        raise HapticlogError(
            f"{root} has no demonstration of {', '.join(missing)}; the study needs all 12 grid sponges"
        )
    return ds


# -- the study ----------------------------------------------------------------------------------


def run_experiment(cfg: ExperimentConfig) -> dict[str, Any]:
    from hapticlog.outputs import check_run_folder
    from hapticlog.train.api import pretrain_batched, train_lfd_batched
    from lerobot_policy_haptic_lfd import HapticLfdConfig

    out = cfg.out
    own = {"data", "models", "results"} | ({cfg.rrd.name} if cfg.rrd is not None and cfg.rrd.parent == out else set())
    check_run_folder(out, own)  # before anything is made: not inside a dataset, nothing of another run's
    out.mkdir(parents=True, exist_ok=True)
    timer = Timer()
    t_start = time.perf_counter()

    with timer.stage("data"):
        explore_root = cfg.explore_root or out / "data/explore"
        demo_root = cfg.demo_root or out / "data/demos"
        explore_ds = _ensure_exploration(
            Path(explore_root), cfg.explore_episodes, cfg.data_seed, cfg.workers, may_extend=cfg.explore_root is None
        )
        demo_ds = _ensure_demos(Path(demo_root), cfg.data_seed)
        probe_ds = (
            _ensure_exploration(out / "data/probe", cfg.probe_episodes, cfg.data_seed + 1, cfg.workers)
            if cfg.probe_episodes
            else None
        )
        explore_forces = explore_ds.exploration_forces(max_episodes=max(cfg.m_values))
        grid_index = {n: demo_ds.episodes_of_sponge(n)[0] for n in GRID}
        grid_names = list(GRID)
        grid_forces = demo_ds.exploration_forces(indices=[grid_index[n] for n in grid_names])
        grid_motion = demo_ds.wipe_motion(indices=[grid_index[n] for n in grid_names])
        by_name = {n: i for i, n in enumerate(grid_names)}

    models = out / "models"
    with timer.stage("pretrain"):
        enc_dirs: dict[tuple[int, int], Path] = {}
        for m in cfg.m_values:
            dirs = [models / f"pretrain_M{m}_s{s}" for s in cfg.seeds]
            pretrain_batched(
                [explore_forces[:m]] * len(cfg.seeds),
                dirs,
                list(cfg.seeds),
                epochs=cfg.pretrain_epochs,
                progress=cfg.progress,
            )
            enc_dirs.update({(m, s): d for s, d in zip(cfg.seeds, dirs, strict=True)})
        action_dirs: dict[str, Path] = {}
        if cfg.exploratory_actions:
            m = max(cfg.m_values)
            for name, sl in (
                ("pressing", slice(0, PRESS_FRAMES)),
                ("lateral", slice(PRESS_FRAMES, EXPLORATION_FRAMES)),
            ):
                action_dirs[name] = models / f"pretrain_{name}_only_M{m}_s0"
                pretrain_batched(
                    [explore_forces[:m, sl]],
                    [action_dirs[name]],
                    [0],
                    epochs=cfg.pretrain_epochs,
                    config_overrides={"exploration_frames": sl.stop - sl.start},
                    progress=cfg.progress,
                )

    with timer.stage("lfd"):
        runs: list[Run] = []
        for split in cfg.splits:
            for s in cfg.seeds:
                runs.append(Run(split, "baseline", None, s, models / f"lfd_{split}_baseline_s{s}"))
                for m in cfg.m_values:
                    runs.append(Run(split, "pretrained", m, s, models / f"lfd_{split}_M{m}_s{s}"))
        for method in ("pretrained", "baseline"):
            sel = [r for r in runs if r.method == method]
            idx = [[by_name[n] for n in split_sponges(r.split)[0]] for r in sel]
            train_lfd_batched(
                [enc_dirs[(r.m, r.seed)] if r.m is not None else None for r in sel],  # baselines have no M
                [grid_forces[i] for i in idx],
                [grid_motion[i] for i in idx],
                [r.model_dir for r in sel],
                [r.seed for r in sel],
                epochs=cfg.lfd_epochs,
                progress=cfg.progress,
            )

    with timer.stage("generate"):
        from hapticlog.train.inference import generate_motion

        generated: dict[Case, npt.NDArray[np.float64]] = {}
        for run in runs:
            _, test = split_sponges(run.split)
            motions = generate_motion(run.model_dir, grid_forces[[by_name[n] for n in test]])
            for n, motion in zip(test, motions, strict=True):
                generated[run.case(n)] = np.asarray(motion, dtype=np.float64)

    with timer.stage("playback"):
        tasks = [
            (Case.demonstration(n), GRID[n].to_json(), grid_motion[by_name[n]].astype(np.float64)) for n in grid_names
        ]
        tasks += [(case, GRID[case.sponge].to_json(), motion) for case, motion in generated.items()]
        played = play_all(tasks, cfg.workers)

    with timer.stage("analysis"):
        results = analyse(cfg, runs, generated, played, grid_names, grid_motion, by_name)
        results["latent"] = latent_analysis(cfg, enc_dirs, action_dirs, runs, grid_names, grid_forces, probe_ds)
    results["timing_s"] = {**timer.stages, "total": round(time.perf_counter() - t_start, 1)}
    results["config"] = {
        "explore_episodes": cfg.explore_episodes,
        "m_values": list(cfg.m_values),
        "seeds": list(cfg.seeds),
        "splits": list(cfg.splits),
        "pretrain_epochs": cfg.pretrain_epochs or HapticLfdConfig.pretrain_epochs,
        "lfd_epochs": cfg.lfd_epochs or HapticLfdConfig.lfd_epochs,
        "explore_root": str(explore_root),
        "demo_root": str(demo_root),
        "study_limits": STUDY_LIMITS,
    }
    results_dir = out / "results"
    results_dir.mkdir(parents=True, exist_ok=True)
    (results_dir / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    from hapticlog.study.previous import report

    report.write_all(results, results_dir, played=played, generated=generated)
    if cfg.rrd is not None:
        _write_comparison_rrd(cfg, played, generated, grid_forces, by_name)
    return results


def _write_comparison_rrd(
    cfg: ExperimentConfig,
    played: dict[Case, Playback],
    generated: dict[Case, npt.NDArray[np.float64]],
    grid_forces: npt.NDArray[np.floating[Any]],
    by_name: dict[str, int],
) -> None:
    """Generated (pre-trained M_max and baseline, first seed) vs the demonstration playback on the
    first test sponge of the first split."""
    import rerun as rr

    from hapticlog.episode import PHASES, Episode
    from hapticlog.viz.blueprints import comparison_blueprint
    from hapticlog.viz.comparison import log_comparison
    from hapticlog.viz.episode_log import log_episode
    from hapticlog.viz.stream import finish, make_recording

    split = cfg.splits[0]
    _, test = split_sponges(split)
    n, s, m = test[0], cfg.seeds[0], max(cfg.m_values)
    wipe = PHASES.index("wipe")

    def ep(r: Playback) -> Episode:
        if r.force is None or r.state is None:
            raise HapticlogError(f"the playback of {r.key} has no frames to show ({r.refused})")
        return Episode(r.force, r.state, r.state, np.full(len(r.force), wipe))

    rec = make_recording("hapticlog_experiment", rrd_path=cfg.rrd, blueprint=comparison_blueprint("pretrained"))
    ref = ep(played[Case.demonstration(n)])
    log_episode(rec, ref, GRID[n], prefix="demonstration_playback")
    for method, mm in (("pretrained", m), ("baseline", None)):
        r = played[Case(split, method, mm, s, n)]
        if not r.played:  # nothing was played: say so where the comparison would be
            rec.log(f"{method}/refused", rr.TextDocument(f"playback refused: {r.refused}"), static=True)
        else:
            log_comparison(rec, ep(r), ref, prefix=method, sponge=GRID[n])
    finish(rec)
