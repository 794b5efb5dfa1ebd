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
import math
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from hapticlog.episode import EXPLORATION_FRAMES
from hapticlog.errors import HapticlogError
from hapticlog.sponges import GRID, random_sponge
from hapticlog.study.cells import JOINT_MODELS, POOL_SEED, PRETRAINED, Cell
from hapticlog.study.config import STUDY_LIMITS, split_sponges

GRID_NAMES = list(GRID)
FIXED_LOGVAR = -30.0  # a fixed projection's "posterior": std 3e-7, so sampling z changes nothing


def replicate_seeds(cell: Cell, r: int) -> dict[str, int]:
    seq = np.random.SeedSequence([cell.seed_base, 0x5EED, int(r)])
    names = ("subsets", "lab", "demonstrator", "init", "probe")
    return {n: int(s.generate_state(1)[0]) for n, s in zip(names, seq.spawn(len(names)), strict=True)}


# -- lab data --------------------------------------------------------------------------------------


def _lab_robot(cell: Cell, seed: int):
    from hapticlog.robots import LabIiwa, LabIiwaConfig

    robot = LabIiwa(LabIiwaConfig(seed=seed, sensor=cell.sensor, contact_variability=cell.contact_variability))
    robot.connect()
    return robot


def _demonstrator(cell: Cell, seed: int):
    from hapticlog.record.lab_demonstrator import lab_demonstrator_config

    if cell.demonstrator_variability:
        return lab_demonstrator_config(seed=seed)
    return lab_demonstrator_config(seed=seed, variability=False, force_jitter=0.0)


def lab_data(cell: Cell, robot, seeds: dict[str, int]) -> dict[str, np.ndarray]:
    """The replicate's lab recordings: exploration + demonstration of every grid sponge (its trial
    0), and explorations of `probe_explorations` random sponges with their labels."""
    from hapticlog.record.demonstrator import demonstrate
    from hapticlog.record.exploration import explore

    grid_force, demo_state, demo_force = [], [], []
    for i, name in enumerate(GRID_NAMES):
        robot.set_sponge(GRID[name])
        robot.set_trial(0)
        grid_force.append(explore(robot).force)
        demo = demonstrate(robot, _demonstrator(cell, seeds["demonstrator"] + i))
        demo_state.append(demo.state)
        demo_force.append(demo.force)
    probe_force, probe_labels = [], []
    for j in range(cell.probe_explorations):
        sponge = random_sponge(seeds["probe"], j)
        robot.set_sponge(sponge)
        robot.set_trial(0)
        probe_force.append(explore(robot).force)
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


# -- encoders: step 1 and the frozen controls ------------------------------------------------------


class Encoder:
    """What a frozen encoder gives step 2: (mu, logvar) of raw explorations, and its statistics."""

    def __init__(self, name: str, posterior_fn, force_stats: dict | None) -> None:
        self.name = name
        self._fn = posterior_fn
        self.force_stats = force_stats

    def posterior(self, forces: np.ndarray) -> np.ndarray:
        return np.asarray(self._fn(np.asarray(forces, np.float32)), np.float32)


def _policy_posterior(policy, pre):
    import torch

    def fn(forces):
        with torch.no_grad():
            x = pre({"observation.force": torch.from_numpy(np.ascontiguousarray(forces))})["observation.force"]
            return torch.cat(policy.encode(x.float()), -1).numpy()

    return fn


def policy_config(cell: Cell, **extra):
    import lerobot_policy_haptic_lfd as plugin

    fields = {**plugin.architecture_fields(cell.architecture), "hidden_dim": cell.hidden_dim}
    return plugin.HapticLfdConfig(device="cpu", lfd_epochs=cell.lfd_epochs, **fields, **extra)


def scaled_forces(config, stats: dict, forces: np.ndarray) -> np.ndarray:
    """Explorations through the plugin's own pre-processor (low-pass, min-max to [0, 0.9])."""
    from hapticlog.train.api import scale_batch

    return scale_batch(_pre(config, stats), np.asarray(forces, np.float32))[0].numpy()


def draw_subsets(cell: Cell, r: int, pool_forces: np.ndarray) -> dict[int, np.ndarray]:
    """Replicate r's step-1 sets: for each M, M pool explorations drawn without replacement,
    independently per M (not nested). Only these travel to wherever the replicate runs."""
    rng = np.random.default_rng(replicate_seeds(cell, r)["subsets"])
    return {m: pool_forces[np.sort(rng.choice(len(pool_forces), size=m, replace=False))] for m in cell.m_values}


def build_encoders(
    cell: Cell, subsets: dict[int, np.ndarray], seeds: dict[str, int], workdir: Path
) -> dict[str, Encoder]:
    """pretrained_M for every M (step 1 on the replicate's M explorations), the untrained random
    encoder and PCA-5 (both with the M_max set's statistics). The oracle needs labels, not
    explorations: see `oracle_posterior`."""
    from sklearn.decomposition import PCA

    import lerobot_policy_haptic_lfd as plugin
    from hapticlog.train.api import pretrain_batched
    from hapticlog.train.checkpoints import load_checkpoint
    from hapticlog.train.core import init_policies

    config = policy_config(cell)
    over = {**plugin.architecture_fields(cell.architecture), "hidden_dim": cell.hidden_dim}
    encoders: dict[str, Encoder] = {}
    for j, m in enumerate(cell.m_values):
        path = workdir / f"pretrain_M{m}"
        pretrain_batched(
            [subsets[m]],
            [path],
            [seeds["init"] + j],
            epochs=cell.pretrain_epochs_for(m),
            batch_size=cell.pretrain_batch_size,
            config_overrides=over,
            progress=False,
        )
        policy, pre, _ = load_checkpoint(path)
        stats = plugin.compute_stats(policy.config, forces=subsets[m])  # what `pre` scales with
        encoders[f"{PRETRAINED}_{m}"] = Encoder(f"{PRETRAINED}_{m}", _policy_posterior(policy, pre), stats)
    big = subsets[cell.m_max]
    stats = plugin.compute_stats(config, forces=big)
    pre, _ = plugin.make_haptic_lfd_pre_post_processors(config, dataset_stats=stats)
    untrained = init_policies(config, [seeds["init"] + 101])[0].eval()
    encoders["random_encoder"] = Encoder("random_encoder", _policy_posterior(untrained, pre), stats)
    # whiten: unit-variance components, the scale of a VAE latent under its N(0, I) prior
    pca = PCA(n_components=config.latent_dim, whiten=True, random_state=0).fit(scaled_forces(config, stats, big))

    def pca_posterior(forces):
        mu = pca.transform(scaled_forces(config, stats, forces))
        return np.concatenate([mu, np.full_like(mu, FIXED_LOGVAR)], -1)

    encoders["pca5"] = Encoder("pca5", pca_posterior, stats)
    return encoders


def oracle_posterior(labels: np.ndarray, train_labels: np.ndarray, latent: int) -> np.ndarray:
    """The true (log k, log mu), standardised on the split's training sponges, zero-padded to the
    latent size, as a fixed posterior."""
    mu = (labels - train_labels.mean(0)) / train_labels.std(0)
    mu = np.concatenate([mu, np.zeros((len(mu), latent - mu.shape[1]))], -1)
    return np.concatenate([mu, np.full_like(mu, FIXED_LOGVAR)], -1).astype(np.float32)


# -- step 2 and generation -------------------------------------------------------------------------


def _train(config, jobs: list[dict], joint: bool) -> tuple[list, set[int]]:
    """Train the jobs' motion decoders in one batched loop (each job: x (N, 2400) scaled
    explorations or posterior (N, 2L), y (N, 6000) scaled motions, seed). A model whose loss becomes
    non-finite is a failure: it is dropped and the rest retrained without it."""
    import torch

    from hapticlog.train.core import DivergedError, init_policies, lfd_core

    failed: set[int] = set()
    while True:
        live = [i for i in range(len(jobs)) if i not in failed]
        if not live:
            return [None] * len(jobs), failed
        n = max(len(jobs[i]["y"]) for i in live)
        K = len(live)
        width = config.exploration_dim if joint else 2 * config.latent_dim
        x = torch.zeros(K, n, width)
        y = torch.zeros(K, n, config.motion_dim)
        w = torch.zeros(K, n)
        for k, i in enumerate(live):
            rows = len(jobs[i]["y"])
            x[k, :rows] = torch.from_numpy(jobs[i]["x"])
            y[k, :rows] = torch.from_numpy(jobs[i]["y"])
            w[k, :rows] = 1.0
        seeds = [jobs[i]["seed"] for i in live]
        policies = init_policies(config, seeds)
        try:
            lfd_core(
                config,
                policies,
                x,
                y,
                w,
                seeds,
                config.lfd_epochs,
                config.lfd_lr,
                joint,
                False,
                posteriors=None if joint else x,
            )
        except DivergedError as err:
            failed.add(live[err.model_index])
            continue
        out: list = [None] * len(jobs)
        for k, i in enumerate(live):
            out[i] = policies[k].eval()
        return out, failed


def _scaled_motion(config, stats: dict, forces: np.ndarray, motion: np.ndarray) -> np.ndarray:
    """Motions (N, 2000, 3) in metres scaled by the plugin's pre-processor, as step 2 sees them."""
    from hapticlog.train.api import scale_batch

    f32 = np.float32
    return scale_batch(_pre(config, stats), np.asarray(forces, f32), np.asarray(motion, f32))[1].numpy()


def _decode(config, policy, stats: dict, z: np.ndarray) -> np.ndarray:
    """Motions in metres (B, 2000, 3) from latent means z (B, L): the model's motion decoder, then
    the plugin's post-processor with the model's motion statistics."""
    import torch

    import lerobot_policy_haptic_lfd as plugin

    _, post = plugin.make_haptic_lfd_pre_post_processors(config, dataset_stats=stats)
    with torch.no_grad():
        scaled = policy.decode_motion(torch.from_numpy(np.ascontiguousarray(z, np.float32)), dropout=False)
        return post(scaled).numpy().astype(np.float64)


def generate_all(cell: Cell, encoders: dict[str, Encoder], lab: dict, seeds: dict[str, int]) -> tuple[dict, dict, dict]:
    """Every model's generated motion on every test sponge of every split, the failures of
    training, and the trained joint encoders' latent means of the lab explorations (grid, then
    probe): ({(split, model, sponge): motion (2000, 3)}, {(split, model): reason},
    {(split, model): z})."""
    import lerobot_policy_haptic_lfd as plugin

    config = policy_config(cell)
    L = config.latent_dim
    motions: dict[tuple[str, str, str], np.ndarray] = {}
    failures: dict[tuple[str, str], str] = {}
    joint_latents: dict[tuple[str, str], np.ndarray] = {}
    all_lab = np.concatenate([lab["grid_force"], lab["probe_force"]])
    index = {n: i for i, n in enumerate(GRID_NAMES)}
    frozen_jobs, joint_jobs = [], []
    for s_i, split in enumerate(cell.splits):
        train, test = split_sponges(split)
        tr, te = [index[n] for n in train], [index[n] for n in test]
        demo_stats = plugin.compute_stats(config, forces=lab["grid_force"][tr], motion=lab["demo_state"][tr])
        mstats = {k: v for k, v in demo_stats.items() if k != "observation.force"}
        y = _scaled_motion(config, demo_stats, lab["grid_force"][tr], lab["demo_state"][tr])
        for e_i, (name, enc) in enumerate(encoders.items()):
            post = enc.posterior(lab["grid_force"])
            frozen_jobs.append(
                {
                    "split": split,
                    "model": name,
                    "x": post[tr],
                    "y": y,
                    "z_test": post[te, :L],
                    "test": test,
                    "stats": mstats,
                    "seed": seeds["init"] + 1000 * (s_i + 1) + e_i,
                }
            )
        oracle = oracle_posterior(lab["grid_labels"], lab["grid_labels"][tr], L)
        frozen_jobs.append(
            {
                "split": split,
                "model": "oracle",
                "x": oracle[tr],
                "y": y,
                "z_test": oracle[te, :L],
                "test": test,
                "stats": mstats,
                "seed": seeds["init"] + 1000 * (s_i + 1) + 99,
            }
        )
        pool_stats = encoders[f"{PRETRAINED}_{cell.m_max}"].force_stats or {}
        pool_force = {"observation.force": pool_stats["observation.force"]}
        for j_i, (name, stats) in enumerate(
            (("baseline", demo_stats), ("baseline_pool_norm", {**pool_force, **mstats}))
        ):
            joint_jobs.append(
                {
                    "split": split,
                    "model": name,
                    "x": scaled_forces(config, stats, lab["grid_force"][tr]),
                    "y": y,
                    "x_test": lab["grid_force"][te],
                    "test": test,
                    "stats": stats,
                    "seed": seeds["init"] + 1000 * (s_i + 1) + 50 + j_i,
                }
            )
        mean = lab["demo_state"][tr].mean(0)
        for n in test:
            motions[(split, "mean_demo", n)] = mean
            motions[(split, "demonstration", n)] = lab["demo_state"][index[n]]
    for jobs, joint in ((frozen_jobs, False), (joint_jobs, True)):
        policies, failed = _train(config, jobs, joint)
        for i, job in enumerate(jobs):
            if i in failed:
                failures[(job["split"], job["model"])] = "training diverged (non-finite loss)"
                continue
            policy = policies[i]
            if joint:
                encode = _policy_posterior(policy, _pre(config, job["stats"]))
                z = encode(np.asarray(job["x_test"], np.float32))[:, :L]
                joint_latents[(job["split"], job["model"])] = encode(all_lab)[:, :L]
            else:
                z = job["z_test"]
            for n, motion in zip(job["test"], _decode(config, policy, job["stats"], z), strict=True):
                motions[(job["split"], job["model"], n)] = motion
    return motions, failures, joint_latents


def _pre(config, stats):
    import lerobot_policy_haptic_lfd as plugin

    return plugin.make_haptic_lfd_pre_post_processors(config, dataset_stats=stats)[0]


# -- playback and endpoints ------------------------------------------------------------------------


def play(robot, sponge_name: str, motion: np.ndarray) -> dict:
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
        explore(robot)
        result = replay_motion(robot, motion, limits)
    except SafetyError as err:
        return {"completed": False, "failure": f"refused: {err}"}
    if not result.completed:
        return {"completed": False, "failure": f"stopped: {result.stop}", "fz": result.episode.force[:, 2]}
    return {"completed": True, "failure": None, "fz": result.episode.force[:, 2]}


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


def endpoints(cell: Cell, motion: np.ndarray, demo_state: np.ndarray, demo_fz: np.ndarray, played: dict) -> dict:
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


def probe_r2(z: np.ndarray, labels: np.ndarray) -> list[float]:
    """5-fold cross-validated R^2 of a ridge probe (RidgeCV) from latents to log k and to log mu."""
    from sklearn.linear_model import RidgeCV
    from sklearn.model_selection import KFold, cross_val_score

    folds = KFold(5, shuffle=True, random_state=0)
    return [
        float(np.mean(cross_val_score(RidgeCV(alphas=np.logspace(-3, 3, 13)), z, labels[:, j], cv=folds, scoring="r2")))
        for j in range(labels.shape[1])
    ]


# -- one replicate ---------------------------------------------------------------------------------


def run_replicate(cell: Cell, r: int, subsets: dict[int, np.ndarray], keep_profiles: bool = False, say=print) -> dict:
    """Everything of replicate r, in memory (it writes nothing, so it can run on any machine): the
    record, and under "_arrays" (with keep_profiles) the force profiles and latents the figures
    draw. The caller saves it with `save_replicate`. All of it runs single-threaded (torch, BLAS,
    OpenMP), whatever the process's defaults: a local run, a pool worker and a Ray worker then
    compute the same numbers on the same machine (a BLAS's kernels still differ between CPU models)."""
    from hapticlog.train.core import torch_threads

    with torch_threads(1):
        return _run_replicate(cell, r, subsets, keep_profiles, say)


def _run_replicate(cell: Cell, r: int, subsets: dict[int, np.ndarray], keep_profiles: bool, say) -> dict:
    t0 = time.perf_counter()
    seeds = replicate_seeds(cell, r)
    timing: dict[str, float] = {}

    def stage(name: str) -> None:
        timing[name] = time.perf_counter() - t0 - sum(timing.values())
        say(f"[experiment] replicate {r}: {name} done in {timing[name]:.0f} s")

    robot = _lab_robot(cell, seeds["lab"])
    try:
        lab = lab_data(cell, robot, seeds)
        stage("lab_data")
        with tempfile.TemporaryDirectory(prefix="hapticlog-replicate-") as work:
            encoders = build_encoders(cell, subsets, seeds, Path(work))
            stage("step1")
            motions, train_failures, joint_latents = generate_all(cell, encoders, lab, seeds)
            stage("step2")
            latents = {
                name: enc.posterior(np.concatenate([lab["grid_force"], lab["probe_force"]]))[:, :5]
                for name, enc in encoders.items()
            }
        labels = np.concatenate([lab["grid_labels"], lab["probe_labels"]])
        index = {n: i for i, n in enumerate(GRID_NAMES)}
        cases, profiles = [], {}
        demo_played: dict[str, dict] = {}  # one playback of a sponge's demonstration serves every split
        for (split, model, sponge), motion in sorted(motions.items()):
            i = index[sponge]
            if model == "demonstration":
                if sponge not in demo_played:
                    demo_played[sponge] = play(robot, sponge, motion)
                played = demo_played[sponge]
            else:
                played = play(robot, sponge, motion)
            rec = {"split": split, "model": model, "sponge": sponge, "_played": played}
            rec.update(endpoints(cell, motion, lab["demo_state"][i], lab["demo_force"][i, :, 2], played))
            cases.append(rec)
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
    record: dict[str, Any] = {
        "replicate": r,
        "seeds": seeds,
        "cases": [{k: v for k, v in c.items() if k != "_played"} for c in cases],
        "probe_r2": r2,
        "timing_s": {k: round(v, 1) for k, v in timing.items()},
    }
    if keep_profiles:
        for split in cell.splits:
            first = split_sponges(split)[1][0]
            profiles[f"{split}/reference/{first}"] = lab["demo_force"][index[first], :, 2]
        first_split = cell.splits[0]
        latents["baseline"] = joint_latents.get((first_split, "baseline"), np.zeros((len(labels), 5)))
        arrays: dict[str, np.ndarray] = {"labels": labels, **profiles}
        arrays.update({f"latent/{k}": v for k, v in latents.items()})
        record["_arrays"] = arrays
    record["timing_s"]["total"] = round(time.perf_counter() - t0, 1)
    return record


def save_replicate(out: Path, record: dict) -> dict:
    """out/replicates/rNN.json (written to a temporary name, then renamed: a file there is a
    finished replicate) and rNN_profiles.npz for the arrays; returns the record without them."""
    rep = out / "replicates"
    rep.mkdir(parents=True, exist_ok=True)
    r = record["replicate"]
    arrays = record.pop("_arrays", None)
    if arrays is not None:
        np.savez_compressed(rep / f"r{r:02d}_profiles.npz", **arrays)
    tmp = rep / f"r{r:02d}.json.tmp"
    tmp.write_text(json.dumps(record, indent=1) + "\n")
    os.replace(tmp, rep / f"r{r:02d}.json")
    return record


def load_replicates(out: Path, replicates: int) -> dict[int, dict]:
    rep = out / "replicates"
    found = {}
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


def _replicate_problem(rec, r: int) -> str | None:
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


def ensure_pool(cell: Cell, out: Path, workers: int, ray: str | None = None) -> np.ndarray:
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
