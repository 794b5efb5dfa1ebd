"""Wall time of step 2 under LeRobot's own `lerobot-train --policy.type=haptic_lfd` beside
`hapticlog train lfd`, on the same demonstrations and the same pre-trained encoder, as a user types
both (subprocesses), and their ratio (docs/lerobot.md, "lerobot-train (step 2)").

    .venv/bin/python scripts/bench_lerobot_train.py [--steps 10000] [--work DIR] [--num-workers N]

The data are what tests/test_lerobot_cli.py trains on: 40 explorations (encoder: 30 epochs of
`hapticlog.train.api.pretrain`) and demonstrations on 5 sponges recorded by `hapticlog record demo`
(record_demos, seed 0); both trainers take the first 4 (episodes 0-3, full batch of 4) for --steps
steps/epochs. --work keeps the recorded data between runs (recorded once, then reused).
Wall time includes each command's start-up (imports, dataset and checkpoint loading) and its
checkpoint writing: it is what the user waits for. On a shared machine run it with nothing else
running; the two trainers run one after the other, not side by side.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

BIN = Path(sys.executable).parent
TRAIN = ["k1-f1", "k2-f2", "k3-f3", "k4-f1"]
HELD_OUT = "k2-f3"


def prepare(work: Path) -> tuple[Path, Path]:
    """The encoder and demonstrations of tests/test_lerobot_cli.py's step2_inputs, made once."""
    enc, demos = work / "enc", work / "demos"
    if (enc / "model.safetensors").is_file() and (demos / "meta" / "info.json").is_file():
        return enc, demos
    from hapticlog.dataset.reader import HapticDataset
    from hapticlog.record.demos import record_demos
    from hapticlog.record.recorder import record_exploration
    from hapticlog.sponges import GRID
    from hapticlog.train.api import pretrain

    record_exploration(work / "explore", 40, seed=0)
    pretrain(HapticDataset.open(work / "explore").exploration_forces(), enc, epochs=30, progress=False)
    record_demos(demos, [GRID[s] for s in [*TRAIN, HELD_OUT]], seed=0)
    return enc, demos


def run(cmd: list[str], cwd: Path) -> float:
    env = {**os.environ, "HF_LEROBOT_HOME": str(cwd / "hf_lerobot")}
    t = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, check=False)
    dt = time.perf_counter() - t
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--work", type=Path, default=None, help="folder for the data (kept); default: a temporary one")
    ap.add_argument(
        "--num-workers", type=int, default=None, help="lerobot-train --num_workers (default: LeRobot's own, 4)"
    )
    ap.add_argument("--prepare-only", action="store_true")
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        enc, demos = prepare(work)
        if args.prepare_only:
            return
        out = Path(tempfile.mkdtemp(dir=work))
        lerobot = [
            str(BIN / "lerobot-train"),
            "--policy.type=haptic_lfd",
            f"--policy.pretrained_encoder={enc}",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            "--dataset.repo_id=local/demos",
            f"--dataset.root={demos}",
            "--dataset.episodes=[0,1,2,3]",
            "--batch_size=4",
            f"--steps={args.steps}",
            f"--save_freq={args.steps}",
            "--wandb.enable=false",
            f"--log_freq={max(1, args.steps // 10)}",
            f"--output_dir={out / 'lerobot_out'}",
            *([] if args.num_workers is None else [f"--num_workers={args.num_workers}"]),
        ]
        hapticlog = [
            str(BIN / "hapticlog"),
            "train",
            "lfd",
            "--demos",
            str(demos),
            "--train-sponges",
            ",".join(TRAIN),
            "--encoder",
            str(enc),
            "--epochs",
            str(args.steps),
            "--out",
            str(out / "hl_lfd"),
        ]
        t_hl = run(hapticlog, out)
        t_lr = run(lerobot, out)
        print(f"steps: {args.steps} (batch 4 = the 4 training demonstrations, full batch)")
        print(f"hapticlog train lfd:                       {t_hl:8.1f} s")
        workers = "4, the default" if args.num_workers is None else args.num_workers
        print(f"lerobot-train --policy.type=haptic_lfd:    {t_lr:8.1f} s  (--num_workers={workers})")
        print(f"ratio lerobot-train / hapticlog train lfd: {t_lr / t_hl:8.2f}")


if __name__ == "__main__":
    main()
