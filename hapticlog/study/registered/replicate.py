"""The pre-registered study (docs/preregistration.md): pre-train in simulation, demonstrate and
test on the lab bench, with controls, one replicate at a time.

A replicate (`run_replicate`) redraws everything random from its number alone:

1. the M explorations of every pretrained_M, drawn without replacement from the sim pool,
   independently per M (not nested);
2. the lab seed (sensor noise and coupling, bench offsets and tilt, friction variation);
3. the demonstrator seeds: each of the 12 grid sponges is explored and demonstrated once on the
   lab bench (trial 0 of that sponge), and 200 random lab sponges are explored for the probe;
4. every model's initialisation seed.

Then step 1 (one VAE per M), the frozen controls (untrained encoder, PCA-5, the true labels), step 2
for every model of every split (frozen encoders in one batched loop, the two joint baselines in
another), generation on each test sponge from its lab exploration, and open-loop playback of every
generated motion on the same lab sponge trial behind `hapticlog replay`'s checks. The replicate's
record (`replicates/rNN.json`) holds every case's endpoints and failure; a finished record is never
recomputed, so an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import json
import logging
import math
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, NotRequired, TypedDict

import numpy as np
import numpy.typing as npt

from hapticlog.episode import EXPLORATION_FRAMES
from hapticlog.errors import HapticlogError
from hapticlog.sponges import GRID, random_sponge
from hapticlog.study.config import STUDY_LIFT_FRAMES, STUDY_LIMITS, STUDY_MAX_RELATIVE_TARGET, split_sponges
from hapticlog.study.registered.cells import JOINT_MODELS, POOL_SEED, Cell
from hapticlog.study.registered.models import GRID_NAMES, LabData, build_encoders, generate_all
from hapticlog.study.registered.records import CaseRecord, Endpoints, ReplicateRecord

if TYPE_CHECKING:
    from hapticlog.record.demonstrator import DemonstratorConfig
    from hapticlog.robots.lab_iiwa import LabIiwa


_log = logging.getLogger(__name__)

F64 = npt.NDArray[np.float64]


class Played(TypedDict):
    """One playback: completed or why not, and the normal force over the wipe frames played."""

    completed: bool
    failure: str | None
    fz: NotRequired[
        npt.NDArray[np.floating[Any]]
    ]  # float32 as recorded; absent when the motion was refused (nothing played)


def replicate_seeds(cell: Cell, r: int) -> dict[str, int]:
    seq = np.random.SeedSequence([cell.seed_base, 0x5EED, int(r)])
    names = ("subsets", "lab", "demonstrator", "init", "probe")
    return {n: int(s.generate_state(1)[0]) for n, s in zip(names, seq.spawn(len(names)), strict=True)}


# -- lab data --------------------------------------------------------------------------------------


def lab_robot(cell: Cell, seed: int) -> LabIiwa:
    from hapticlog.robots.lab_iiwa import LabIiwa, LabIiwaConfig

    config = LabIiwaConfig(
        seed=seed,
        sensor=cell.sensor,
        contact_variability=cell.contact_variability,
        max_relative_target=STUDY_MAX_RELATIVE_TARGET,  # the arm as registered
    )
    robot = LabIiwa(config)
    robot.connect()
    return robot


def _demonstrator(cell: Cell, seed: int) -> DemonstratorConfig:
    from hapticlog.record.lab_demonstrator import lab_demonstrator_config

    if cell.demonstrator_variability:
        return lab_demonstrator_config(seed=seed)
    return lab_demonstrator_config(seed=seed, variability=False, force_jitter=0.0)


def lab_data(cell: Cell, robot: LabIiwa, seeds: dict[str, int]) -> LabData:
    """The replicate's lab recordings: exploration + demonstration of every grid sponge (its trial
    0), and explorations of `probe_explorations` random sponges with their labels."""
    from hapticlog.record.demonstrator import demonstrate
    from hapticlog.record.exploration import explore

    grid_force, demo_state, demo_force = [], [], []
    for i, name in enumerate(GRID_NAMES):
        robot.set_sponge(GRID[name])
        robot.set_trial(0)
        grid_force.append(explore(robot, lift_frames=STUDY_LIFT_FRAMES).force)
        demo = demonstrate(robot, _demonstrator(cell, seeds["demonstrator"] + i))
        demo_state.append(demo.state)
        demo_force.append(demo.force)
    probe_force, probe_labels = [], []
    for j in range(cell.probe_explorations):
        sponge = random_sponge(seeds["probe"], j)
        robot.set_sponge(sponge)
        robot.set_trial(0)
        probe_force.append(explore(robot, lift_frames=STUDY_LIFT_FRAMES).force)
        probe_labels.append([math.log(sponge.stiffness), math.log(sponge.lateral_friction)])
    grid_labels = [[math.log(GRID[n].stiffness), math.log(GRID[n].lateral_friction)] for n in GRID_NAMES]
    return {
        "grid_force": np.asarray(grid_force, np.float32),
        "demo_state": np.asarray(demo_state, np.float64),
        "demo_force": np.asarray(demo_force, np.float64),
        "grid_labels": np.asarray(grid_labels),
        "probe_force": np.asarray(probe_force, np.float32).reshape(-1, EXPLORATION_FRAMES, 6),
        "probe_labels": np.asarray(probe_labels).reshape(-1, 2),
    }


def draw_subsets(cell: Cell, r: int, pool_forces: npt.NDArray[np.float32]) -> dict[int, npt.NDArray[np.float32]]:
    """Replicate r's step-1 sets: for each M, M pool explorations drawn without replacement,
    independently per M (not nested). Only these travel to wherever the replicate runs."""
    rng = np.random.default_rng(replicate_seeds(cell, r)["subsets"])
    return {m: pool_forces[np.sort(rng.choice(len(pool_forces), size=m, replace=False))] for m in cell.m_values}


# -- playback and endpoints ------------------------------------------------------------------------


def play(robot: LabIiwa, sponge_name: str, motion: F64) -> Played:
    """The standard exploration, then `motion` open loop on the sponge's trial 0, behind the replay
    checks; what was measured over the wipe, or why nothing or not everything was played."""
    from hapticlog.record.exploration import explore
    from hapticlog.replay.player import check_motion, default_limits, replay_motion
    from hapticlog.replay.safety import SafetyError

    limits = default_limits(robot, **STUDY_LIMITS)
    try:
        # the motion's own checks first (replay_motion repeats them): a motion refused for itself
        # is refused whatever the exploration does, so it costs no exploration
        check_motion(robot, motion, limits)
        robot.set_sponge(GRID[sponge_name])
        robot.set_trial(0)
        explore(robot, lift_frames=STUDY_LIFT_FRAMES)
        result = replay_motion(robot, motion, limits)
    except SafetyError as err:
        return {"completed": False, "failure": f"refused: {err}"}
    if not result.completed:
        return {"completed": False, "failure": f"stopped: {result.stop}", "fz": result.episode.force[:, 2]}
    return {"completed": True, "failure": None, "fz": result.episode.force[:, 2]}


def _rms(a: F64) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


def endpoints(cell: Cell, motion: F64, demo_state: F64, demo_fz: F64, played: Played) -> Endpoints:
    """Normal-force RMSE (N), z-motion and xyz-motion RMSE (mm) over wipe frames wipe_start..1999;
    None where the case failed (the analysis imputes the worst value)."""
    w = slice(cell.wipe_start, None)
    ok = played["completed"]
    d = motion[w] - demo_state[w]
    return {
        "force_rmse": _rms(played["fz"][w] - demo_fz[w]) if ok else None,
        "z_rmse": 1000 * _rms(d[:, 2]) if ok else None,
        "xyz_rmse": 1000 * float(np.sqrt(np.mean(np.sum(d**2, axis=1)))) if ok else None,
        "failed": not ok,
        "failure": played["failure"],
    }


# -- latent analysis (H5) --------------------------------------------------------------------------


def probe_r2(z: npt.NDArray[np.floating[Any]], labels: F64) -> list[float]:
    """5-fold cross-validated R^2 of a ridge probe (RidgeCV) from latents to log k and to log mu."""
    from sklearn.linear_model import RidgeCV
    from sklearn.model_selection import KFold, cross_val_score

    folds = KFold(5, shuffle=True, random_state=0)
    return [
        float(np.mean(cross_val_score(RidgeCV(alphas=np.logspace(-3, 3, 13)), z, labels[:, j], cv=folds, scoring="r2")))
        for j in range(labels.shape[1])
    ]


# -- one replicate ---------------------------------------------------------------------------------


def run_replicate(
    cell: Cell,
    r: int,
    subsets: dict[int, npt.NDArray[np.float32]],
    keep_profiles: bool = False,
    say: Callable[[str], None] = _log.info,
) -> ReplicateRecord:
    """Everything of replicate r, in memory (it writes nothing, so it can run on any machine): the
    record, and under "_arrays" (with keep_profiles) the force profiles and latents the figures
    draw. The caller saves it with `save_replicate`. All of it runs single-threaded (torch, BLAS,
    OpenMP), whatever the process's defaults: a local run, a pool worker and a Ray worker then
    compute the same numbers on the same machine (a BLAS's kernels still differ between CPU models)."""
    from hapticlog.train.core import torch_threads

    with torch_threads(1):
        return _run_replicate(cell, r, subsets, keep_profiles, say)


def _run_replicate(
    cell: Cell, r: int, subsets: dict[int, npt.NDArray[np.float32]], keep_profiles: bool, say: Callable[[str], None]
) -> ReplicateRecord:
    t0 = time.perf_counter()
    seeds = replicate_seeds(cell, r)
    timing: dict[str, float] = {}

    def stage(name: str) -> None:
        timing[name] = time.perf_counter() - t0 - sum(timing.values())
        say(f"[experiment] replicate {r}: {name} done in {timing[name]:.0f} s")

    robot = lab_robot(cell, seeds["lab"])
    try:
        lab = lab_data(cell, robot, seeds)
        stage("lab_data")
        with tempfile.TemporaryDirectory(prefix="hapticlog-replicate-") as work:
            encoders = build_encoders(cell, subsets, seeds, Path(work))
            stage("step1")
            motions, train_failures, joint_latents = generate_all(cell, encoders, lab, seeds)
            stage("step2")
            latents: dict[str, npt.NDArray[np.floating[Any]]] = {
                name: enc.posterior(np.concatenate([lab["grid_force"], lab["probe_force"]]))[:, :5]
                for name, enc in encoders.items()
            }
        labels = np.concatenate([lab["grid_labels"], lab["probe_labels"]])
        index = {n: i for i, n in enumerate(GRID_NAMES)}
        cases: list[CaseRecord] = []
        profiles: dict[str, npt.NDArray[np.floating[Any]]] = {}
        demo_played: dict[str, Played] = {}  # one playback of a sponge's demonstration serves every split
        for (split, model, sponge), motion in sorted(motions.items()):
            i = index[sponge]
            if model == "demonstration":
                if sponge not in demo_played:
                    demo_played[sponge] = play(robot, sponge, motion)
                played = demo_played[sponge]
            else:
                played = play(robot, sponge, motion)
            ends = endpoints(cell, motion, lab["demo_state"][i], lab["demo_force"][i, :, 2], played)
            cases.append({"split": split, "model": model, "sponge": sponge, **ends})
            if keep_profiles and played.get("fz") is not None and sponge == split_sponges(split)[1][0]:
                profiles[f"{split}/{model}/{sponge}"] = played["fz"]
        for (split, model), reason in train_failures.items():
            for sponge in split_sponges(split)[1]:
                cases.append(
                    {
                        "split": split,
                        "model": model,
                        "sponge": sponge,
                        "force_rmse": None,
                        "z_rmse": None,
                        "xyz_rmse": None,
                        "failed": True,
                        "failure": reason,
                    }
                )
        stage("playback")
    finally:
        robot.disconnect()
    r2 = {name: probe_r2(z, labels) for name, z in latents.items()}
    for model in JOINT_MODELS:  # one encoder per split: their mean R^2
        per_split = [probe_r2(z, labels) for (s, m), z in joint_latents.items() if m == model]
        if per_split:
            r2[model] = np.mean(per_split, axis=0).tolist()
    record: ReplicateRecord = {
        "replicate": r,
        "seeds": seeds,
        "cases": cases,
        "probe_r2": r2,
        "timing_s": {k: round(v, 1) for k, v in timing.items()},
    }
    if keep_profiles:
        for split in cell.splits:
            first = split_sponges(split)[1][0]
            profiles[f"{split}/reference/{first}"] = lab["demo_force"][index[first], :, 2]
        first_split = cell.splits[0]
        latents["baseline"] = joint_latents.get((first_split, "baseline"), np.zeros((len(labels), 5)))
        arrays: dict[str, npt.NDArray[np.floating[Any]]] = {"labels": labels, **profiles}
        arrays.update({f"latent/{k}": v for k, v in latents.items()})
        record["_arrays"] = arrays
    record["timing_s"]["total"] = round(time.perf_counter() - t0, 1)
    return record


def save_replicate(out: Path, record: ReplicateRecord) -> ReplicateRecord:
    """out/replicates/rNN.json (written to a temporary name, then renamed: a file there is a
    finished replicate) and rNN_profiles.npz for the arrays; returns the record without them."""
    rep = out / "replicates"
    rep.mkdir(parents=True, exist_ok=True)
    r = record["replicate"]
    arrays = record.pop("_arrays", None)
    if arrays is not None:
        # numpy's stub cannot tell that no key is its allow_pickle keyword
        np.savez_compressed(rep / f"r{r:02d}_profiles.npz", **arrays)  # type: ignore[arg-type]
    tmp = rep / f"r{r:02d}.json.tmp"
    tmp.write_text(json.dumps(record, indent=1) + "\n")
    os.replace(tmp, rep / f"r{r:02d}.json")
    return record


def load_replicates(out: Path, replicates: int) -> dict[int, ReplicateRecord]:
    rep = out / "replicates"
    found: dict[int, ReplicateRecord] = {}
    for r in range(replicates):
        path = rep / f"r{r:02d}.json"
        if path.is_file():
            damaged = f"{path} is damaged; delete it and run again to redo that replicate"
            try:
                rec = json.loads(path.read_text())
            except json.JSONDecodeError:
                raise HapticlogError(damaged) from None
            problem = _replicate_problem(rec, r)
            if problem:
                raise HapticlogError(f"{damaged} ({problem})")
            found[r] = rec
    return found


def _replicate_problem(rec: object, r: int) -> str | None:
    """What makes a replicate file's record unusable, or None: the parts the driver's progress,
    estimate and report read before the analysis (which checks the values themselves)."""
    if not isinstance(rec, dict):
        return f"it holds a {type(rec).__name__}, not a replicate's record"
    if rec.get("replicate") != r:
        return f"its replicate number is {rec.get('replicate')!r}, not {r}"
    if not isinstance(rec.get("cases"), list):
        return "it has no list of cases"
    timing = rec.get("timing_s")
    total = timing.get("total") if isinstance(timing, dict) else None
    if isinstance(total, bool) or not isinstance(total, int | float) or not math.isfinite(total) or total <= 0:
        return f"timing_s.total is {total!r}, not a positive number of seconds"
    return None


def ensure_pool(cell: Cell, out: Path, workers: int, ray: str | None = None) -> npt.NDArray[np.float32]:
    """The sim pool: `pool_size` explorations on random sponges, recorded once (seed POOL_SEED)
    as a hapticlog exploration dataset at out/data/pool, resumed if an earlier run stopped; on the
    Ray cluster at `ray` when given."""
    from hapticlog.dataset.files import HAPTICLOG_META
    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.record.recorder import record_exploration

    root = out / "data" / "pool"
    where: dict[str, Any] = {"ray": ray, "workers": 1} if ray else {"workers": workers}
    if (root / HAPTICLOG_META).exists():
        ds = HapticDataset.open(root, "exploration")
        if ds.num_episodes < cell.pool_size:
            record_exploration(root, cell.pool_size, POOL_SEED, resume=True, **where)
    else:
        record_exploration(root, cell.pool_size, POOL_SEED, **where)
    return HapticDataset.open(root, "exploration").exploration_forces(max_episodes=cell.pool_size)
