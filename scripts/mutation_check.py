"""A small mutation run over the formulas the results rest on (issue 24, item 2): each mutation is a
one-line bug put into a copy of the package, then the test modules that pin that formula are run;
the mutation is caught when at least one test *fails* (an error while setting up a fixture does
not count: that is a crash, not an assertion about the formula).

    .venv/bin/python scripts/mutation_check.py [--only SUBSTRING ...] [--list] [--markdown]

The copy (hapticlog/, the policy and the two plugins' src/, tests/, pyproject.toml) goes into a
temporary folder, and the tests run there with PYTHONPATH pointing at it, one process (-n 0), no
bytecode written; the checkout itself is never modified. Before the mutations the unmutated copy
must pass the same tests. Prints a table (mutation, caught, tests failed, seconds); exits 1 if any
mutation survives or the unmutated copy fails. The score is recorded in docs/testing.md.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
POLICY = "policies/lerobot_policy_haptic_lfd/src"
PLUGINS = ("plugins/lerobot_robot_hapticlog/src", "plugins/lerobot_teleoperator_hapticlog/src")
MODELING = f"{POLICY}/lerobot_policy_haptic_lfd/modeling_haptic_lfd.py"

REPLAY = ("tests/test_formulas_replay.py",)
STATS = ("tests/test_formulas_statistics.py",)
LOSSES = (
    "tests/test_formulas_losses.py",
    "tests/test_training.py::test_first_epoch_losses_are_the_formulas_at_the_initial_weights",
)


@dataclass(frozen=True)
class Mutation:
    name: str
    file: str
    original: str  # must occur exactly once in the file
    mutated: str
    tests: tuple[str, ...]
    issue: bool = False  # one of the mutations issue 24 found surviving the earlier tests


SAFETY, METRICS, STATISTICS = (
    "hapticlog/replay/safety.py",
    "hapticlog/replay/metrics.py",
    "hapticlog/study/registered/statistics.py",
)
LAB, RULE2 = "hapticlog/study/registered/replicate.py", "hapticlog/study/registered/failure_rule.py"

MUTATIONS = [
    # -- the safety checks (hapticlog/replay/safety.py)
    Mutation(
        "box: the lower bound lets 5 mm through",
        SAFETY,
        "below = np.flatnonzero(traj[:, axis] < lo[axis])",
        "below = np.flatnonzero(traj[:, axis] < lo[axis] - 0.005)",
        REPLAY,
        issue=True,
    ),
    Mutation(
        "box: the upper bound lets 5 mm through",
        SAFETY,
        "above = np.flatnonzero(traj[:, axis] > hi[axis])",
        "above = np.flatnonzero(traj[:, axis] > hi[axis] + 0.005)",
        REPLAY,
    ),
    Mutation(
        "speed: the largest axis instead of the 3-vector's norm",
        SAFETY,
        "speed = np.linalg.norm(np.diff(traj, axis=0), axis=1) / _DT",
        "speed = np.abs(np.diff(traj, axis=0)).max(axis=1) / _DT",
        REPLAY,
    ),
    Mutation(
        "speed: 5 % over the limit let through",
        SAFETY,
        "if speed[i] > limits.max_speed:",
        "if speed[i] > 1.05 * limits.max_speed:",
        REPLAY,
    ),
    Mutation(
        "acceleration: divided by dt, not dt^2",
        SAFETY,
        "acc = np.linalg.norm(np.diff(traj, n=2, axis=0), axis=1) / _DT**2",
        "acc = np.linalg.norm(np.diff(traj, n=2, axis=0), axis=1) / _DT",
        REPLAY,
    ),
    Mutation(
        "start: the first frame prepended instead of the current position",
        SAFETY,
        "traj = cast(F64, np.concatenate([start[None], traj]))",
        "traj = cast(F64, np.concatenate([traj[:1], traj]))",
        REPLAY,
    ),
    Mutation(
        "force monitor: the normal force read on fx",
        SAFETY,
        "normal = abs(f[2])",
        "normal = abs(f[0])",
        REPLAY,
    ),
    Mutation(
        "force monitor: |f| over all six channels, torques included",
        SAFETY,
        "total = float(np.linalg.norm(f[:3]))",
        "total = float(np.linalg.norm(f))",
        REPLAY,
    ),
    Mutation(
        "approach: minimum jerk's peak speed 1.875 D/T taken as D/T",
        SAFETY,
        "t_v = 1.875 * dist / (fraction * limits.max_speed)",
        "t_v = dist / (fraction * limits.max_speed)",
        REPLAY,
    ),
    # -- the RMS differences (hapticlog/replay/metrics.py, hapticlog/study/registered/replicate.py)
    Mutation(
        "metrics: the normal-force RMSE on fy",
        METRICS,
        '"normal_force_rmse_n": rmse(played.force[:, 2:3], reference.force[:, 2:3]),',
        '"normal_force_rmse_n": rmse(played.force[:, 1:2], reference.force[:, 1:2]),',
        REPLAY,
        issue=True,
    ),
    Mutation(
        "metrics: RMSE per element, not per frame's vector",
        METRICS,
        "return float(np.sqrt(np.mean(np.sum(d.reshape(n, -1) ** 2, axis=1))))",
        "return float(np.sqrt(np.mean(d.reshape(n, -1) ** 2)))",
        REPLAY,
    ),
    Mutation(
        "metrics: the wrench RMSE not per channel",
        METRICS,
        '"wrench_rmse": float(rmse(played.force, reference.force) / np.sqrt(6.0)),',
        '"wrench_rmse": float(rmse(played.force, reference.force)),',
        REPLAY,
    ),
    Mutation(
        "study endpoints: the z-motion RMSE on y",
        LAB,
        '"z_rmse": 1000 * _rms(d[:, 2]) if ok else None,',
        '"z_rmse": 1000 * _rms(d[:, 1]) if ok else None,',
        REPLAY,
    ),
    Mutation(
        "study endpoints: the frames before wipe_start counted",
        LAB,
        "w = slice(cell.wipe_start, None)",
        "w = slice(None)",
        REPLAY,
    ),
    # -- the statistics (hapticlog/study/registered/statistics.py, failure_rule.py)
    Mutation(
        "bootstrap: the last replicate never drawn",
        STATISTICS,
        "idx = rng.integers(0, len(d), size=(N_BOOT, len(d)))",
        "idx = rng.integers(0, len(d) - 1, size=(N_BOOT, len(d)))",
        STATS,
        issue=True,
    ),
    Mutation(
        "bootstrap: the interval's quantiles at alpha, not alpha / 2",
        STATISTICS,
        "lo, hi = np.quantile(boot, [alpha / 2, 1 - alpha / 2])",
        "lo, hi = np.quantile(boot, [alpha, 1 - alpha])",
        STATS,
    ),
    Mutation(
        "bootstrap: a one-sided p",
        STATISTICS,
        "p = min(1.0, 2 * min(float(np.mean(boot <= 0)), float(np.mean(boot >= 0))))",
        "p = min(1.0, min(float(np.mean(boot <= 0)), float(np.mean(boot >= 0))))",
        STATS,
    ),
    Mutation(
        "Holm: no running maximum (not step-down)",
        STATISTICS,
        "running = max(running, (m - rank) * ps[i])",
        "running = (m - rank) * ps[i]",
        STATS,
    ),
    Mutation(
        "Holm levels: Bonferroni's alpha / m for every test",
        STATISTICS,
        "out[i] = alpha / (len(ps) - rank)",
        "out[i] = alpha / len(ps)",
        STATS,
    ),
    Mutation(
        "Hedges' g: the SD with ddof 0",
        STATISTICS,
        "return float(np.mean(d) / np.std(d, ddof=1) * (1 - 3 / (4 * (R - 1) - 1)))",
        "return float(np.mean(d) / np.std(d) * (1 - 3 / (4 * (R - 1) - 1)))",
        STATS,
    ),
    Mutation(
        "Hedges' g: the correction with R for R - 1",
        STATISTICS,
        "return float(np.mean(d) / np.std(d, ddof=1) * (1 - 3 / (4 * (R - 1) - 1)))",
        "return float(np.mean(d) / np.std(d, ddof=1) * (1 - 3 / (4 * R - 1)))",
        STATS,
    ),
    Mutation(
        "paired difference: A - B instead of B - A",
        STATISTICS,
        'd = values[(endpoint, split, b)].mean(1) - values[(endpoint, split, a)].mean(1)\n        rows[split] = {"d": d}',
        'd = values[(endpoint, split, a)].mean(1) - values[(endpoint, split, b)].mean(1)\n        rows[split] = {"d": d}',
        STATS,
    ),
    Mutation(
        "H4: the slope against ln M, not log10 M",
        STATISTICS,
        "logm = np.log10(np.asarray(cell.m_values, dtype=float))",
        "logm = np.log(np.asarray(cell.m_values, dtype=float))",
        STATS,
    ),
    Mutation(
        "H4 (registration 2): cases complete at some M, not every M",
        RULE2,
        "all_ok = ~np.isnan(v).any(axis=2)",
        "all_ok = ~np.isnan(v).all(axis=2)",
        STATS,
    ),
    # -- the losses (the policy's modeling_haptic_lfd.py)
    Mutation(
        "VAE: KL averaged over the latent dimensions, not summed",
        MODELING,
        "return -0.5 * torch.sum(1 + logvar - mu.pow(2) - logvar.exp(), dim=-1)",
        "return -0.5 * torch.mean(1 + logvar - mu.pow(2) - logvar.exp(), dim=-1)",
        LOSSES,
        issue=True,
    ),
    Mutation(
        "VAE: beta on the reconstruction instead of the KL",
        MODELING,
        "return self.config.kl_beta * kl + mse, mse, kl",
        "return kl + self.config.kl_beta * mse, mse, kl",
        LOSSES,
    ),
    Mutation(
        "VAE: the reconstruction error always averaged over the inputs",
        MODELING,
        'mse = err.sum(-1) if self.config.vae_reconstruction_reduction == "sum" else err.mean(-1)',
        "mse = err.mean(-1)",
        LOSSES,
    ),
    Mutation(
        "VAE: the sample's SD taken as exp(logvar)",
        MODELING,
        "return mu + torch.exp(0.5 * logvar) * (torch.randn_like(mu) if eps is None else eps)",
        "return mu + torch.exp(logvar) * (torch.randn_like(mu) if eps is None else eps)",
        LOSSES,
    ),
    Mutation(
        "dropout: kept entries not scaled by 1 / (1 - p)",
        MODELING,
        "return (u >= p).to(like.dtype) / (1.0 - p)",
        "return (u >= p).to(like.dtype)",
        LOSSES,
    ),
    Mutation(
        "motion loss (plain path): squared error summed, not averaged",
        MODELING,
        "return (pred - target).pow(2).mean(-1)",
        "return (pred - target).pow(2).sum(-1)",
        LOSSES,
    ),
    Mutation(
        "motion loss (fused linear): squared error summed, not averaged",
        MODELING,
        "return torch.linalg.vector_norm(diff, dim=-1).square_().div_(diff.shape[-1]), diff",
        "return torch.linalg.vector_norm(diff, dim=-1).square_(), diff",
        LOSSES,
    ),
    Mutation(
        "motion loss (fused sigmoid): squared error summed, not averaged",
        MODELING,
        "loss = torch.linalg.vector_norm(diff, dim=-1).square_().div_(diff.shape[-1])",
        "loss = torch.linalg.vector_norm(diff, dim=-1).square_()",
        LOSSES,
    ),
    Mutation(
        "inference: a sampled latent instead of the posterior mean",
        MODELING,
        "z = self.latent(mu, logvar, self.config.inference_latent)",
        'z = self.latent(mu, logvar, "sample")',
        LOSSES,
    ),
]


def make_copy(dest: Path) -> None:
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", ".pytest_cache")
    for rel in ("hapticlog", POLICY, *PLUGINS, "tests"):
        shutil.copytree(ROOT / rel, dest / rel, ignore=ignore)
    shutil.copy2(ROOT / "pyproject.toml", dest / "pyproject.toml")


def environment(copy: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(str(copy / p) for p in (".", POLICY, *PLUGINS))
    env["PYTHONDONTWRITEBYTECODE"] = "1"  # never a stale .pyc of another mutation
    env.setdefault("HF_HUB_OFFLINE", "1")
    return env


def check_imports_from(copy: Path, env: dict[str, str]) -> None:
    """The copy, not the checkout or an installed package, must be what the tests import."""
    code = "import hapticlog, lerobot_policy_haptic_lfd as p; print(hapticlog.__file__); print(p.__file__)"
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=copy, capture_output=True, text=True, check=True)
    for line in out.stdout.split():
        if not Path(line).resolve().is_relative_to(copy.resolve()):
            sys.exit(f"the tests would import {line}, not the copy in {copy}")


def run_tests(copy: Path, env: dict[str, str], tests: tuple[str, ...]) -> tuple[int, int, int, float]:
    """(pytest's exit code, tests failed, tests errored, seconds)."""
    report = copy / "report.xml"
    report.unlink(missing_ok=True)
    cmd = [sys.executable, "-m", "pytest", "-q", "-n", "0", "-p", "no:cacheprovider", f"--junitxml={report}"]
    t0 = time.perf_counter()
    proc = subprocess.run([*cmd, *tests], env=env, cwd=copy, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    failed = errored = 0
    if report.exists():
        for case in ET.parse(report).getroot().iter("testcase"):
            failed += case.find("failure") is not None
            errored += case.find("error") is not None
    return proc.returncode, failed, errored, seconds


def apply(path: Path, m: Mutation) -> str:
    text = path.read_text()
    if text.count(m.original) != 1:
        sys.exit(f"{m.name}: the original snippet occurs {text.count(m.original)} times in {m.file}, not once")
    path.write_text(text.replace(m.original, m.mutated))
    return text


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", nargs="*", default=None, help="run the mutations whose name contains one of these")
    parser.add_argument("--list", action="store_true", help="list the mutations and their test modules, run nothing")
    parser.add_argument("--markdown", action="store_true", help="print the table as Markdown (docs/testing.md)")
    args = parser.parse_args()
    chosen = [m for m in MUTATIONS if args.only is None or any(s.lower() in m.name.lower() for s in args.only)]
    if args.list:
        for m in chosen:
            print(f"{m.name}  [{m.file}]  -> {' '.join(m.tests)}")
        return
    with tempfile.TemporaryDirectory(prefix="hapticlog-mutation-") as tmp:
        copy = Path(tmp)
        make_copy(copy)
        env = environment(copy)
        check_imports_from(copy, env)
        # every snippet must be found before anything runs (a refactor makes a mutation stale)
        for m in chosen:
            if (copy / m.file).read_text().count(m.original) != 1:
                sys.exit(f"{m.name}: the original snippet is not found exactly once in {m.file}")
        baseline = sorted({t for m in chosen for t in m.tests})
        code, failed, errored, seconds = run_tests(copy, env, tuple(baseline))
        if code != 0:
            sys.exit(f"the unmutated copy fails its tests ({failed} failed, {errored} errors): fix that first")
        print(f"unmutated: {' '.join(baseline)} pass ({seconds:.0f} s)", flush=True)
        rows = []
        for m in chosen:
            path = copy / m.file
            original = apply(path, m)
            try:
                code, failed, errored, seconds = run_tests(copy, env, m.tests)
            finally:
                path.write_text(original)
            caught = failed > 0
            verdict = "yes" if caught else ("no (errors only)" if errored else "no")
            rows.append((m, verdict, failed, seconds))
            print(f"{'CAUGHT  ' if caught else 'SURVIVED'} {m.name} ({failed} failed, {seconds:.0f} s)", flush=True)
    caught = sum(r[1] == "yes" for r in rows)
    print()
    if args.markdown:
        print("| mutation | file | caught | tests failed |")
        print("|---|---|---|---|")
        for m, verdict, failed, _ in rows:
            star = " (issue 24)" if m.issue else ""
            name = m.name.replace("|", "\\|")  # a table cell: |f| must not split it
            print(f"| {name}{star} | `{m.file.rsplit('/', 1)[-1]}` | {verdict} | {failed} |")
    else:
        width = max(len(m.name) for m in chosen) + 12
        for m, verdict, failed, seconds in rows:
            star = " (issue 24)" if m.issue else ""
            print(f"{(m.name + star):<{width}} caught: {verdict:<17} {failed:3d} failed {seconds:5.0f} s")
    print(f"\nscore: {caught} of {len(rows)} mutations caught")
    sys.exit(0 if caught == len(rows) else 1)


if __name__ == "__main__":
    main()
