"""Step 2 (the motion decoder) trained by LeRobot's own `lerobot-train`, docs/lerobot.md of hapticlog:

    lerobot-train --policy.type=haptic_lfd --policy.pretrained_encoder=ENC \\
        --dataset.repo_id=local/demos --dataset.root=DEMOS --batch_size=N --steps=E

What hapticlog.train's `train_lfd` does, through LeRobot's pieces: LeRobot's sampler draws each
sample from an episode's first frame only (drop_n_last_frames) and its loader hands over that one
frame (the config asks for no delta indices); the pre-processor then takes each sample's
exploration wrench (the observations of frames 0..399) and wipe (the actions of frames 400..2399)
from the episode's frames, read once for the whole dataset (`EpisodeWindows`): the same 2400 frames
LeRobot's loader returns for those delta indices, in one indexed read per batch instead of ~0.2 s
of LeRobot's per-frame queries per sample. `prepare_for_lerobot_train` copies the pre-trained
encoder into the new policy and freezes it (get_optim_params leaves it out); the pre-processor
scales the wrench with the encoder's own statistics (`encoder_stats`), the motion with the
dataset's. Step 1 and the no-pre-training baseline stay with `hapticlog train`.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import numpy.typing as npt
import pyarrow.parquet as pq
import torch
from torch import nn

from .configuration_haptic_lfd import ACTION_KEY, FORCE_KEY, HapticLfdError
from .processor_haptic_lfd import encoder_stats

if TYPE_CHECKING:
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

    from .configuration_haptic_lfd import HapticLfdConfig


class HapticPolicyLike(Protocol):
    """What this module uses of a HapticLfdPolicy (modeling_haptic_lfd imports this module, so its
    class is not imported back)."""

    config: HapticLfdConfig
    encoder: nn.Module
    haptic_decoder: nn.Module


# the dataset kind in the sponge label's info (hapticlog.dataset.labels): written by hapticlog's
# writer (under label.sponge; observation.sponge in datasets written before, and appends to them)
# and, since both recorders write one mark, by its lerobot-record plugins (label.sponge too;
# observation.sponge in recordings made before);
# recordings made before that carry _OLD_RECORDED_KIND_KEY (hapticlog.dataset.lerobot_recorded)
_SPONGE_KEYS = ("label.sponge", "observation.sponge")
# the lift a demonstration records between its exploration and its wipe (hapticlog.episode.LIFT_FRAMES,
# phase `transit`: frames 400..439, so the wipe is 440..2439); recordings made before have none
_LIFT_FRAMES = 40
_KIND_KEY = "hapticlog_kind"
_OLD_RECORDED_KIND_KEY = "hapticlog_lerobot_record_kind"

# Fields the encoder and its wrench scaling depend on: the new policy must share them.
_ENCODER_FIELDS = (
    "exploration_frames",
    "force_channels",
    "latent_dim",
    "filter_enabled",
    "filter_sample_rate",
    "filter_passband_hz",
    "filter_stopband_hz",
    "filter_gpass_db",
    "filter_gstop_db",
    "scale_low",
    "scale_high",
)


def _encoder(policy_class: Any, path: str) -> HapticPolicyLike:
    """The pre-trained encoder at `path`, loaded as `policy_class` (HapticLfdPolicy, whose __init__
    calls prepare_for_lerobot_train) and verified with its processors as load_checkpoint verifies
    a checkpoint: never runs code from the folder. Loaded once per lerobot-train (make_policy);
    its wrench statistics stay cached for the pre-processor's factory (encoder_stats)."""
    policy: HapticPolicyLike = policy_class.from_pretrained(path)
    encoder_stats(path)  # its processor files verified, and its stage: a pre-trained encoder
    return policy


class EpisodeWindows:
    """Every frame's wrench and action of a LeRobot dataset, read once, and the batch-to-windows map
    lerobot-train's pre-processor applies first (make_haptic_lfd_pre_post_processors): a batch of
    single frames (what LeRobot's loader returns without delta indices) gets, per sample, the
    observations of frames i..i+399 and the actions of frames i+400+T..i+2399+T, i the sample's
    absolute frame `index` and T the transit frames (the recorded lift) between exploration and
    wipe: what the loader returns for observation_delta_indices 0..399 and action_delta_indices
    400+T..2399+T from a start frame at least 2400+T frames before its episode's end
    (tests/test_lerobot_cli.py compares the two)."""

    def __init__(
        self,
        force: npt.NDArray[np.float32],
        action: npt.NDArray[np.float32],
        episode: npt.NDArray[np.int64],
        config: HapticLfdConfig,
    ) -> None:
        self.force, self.action, self.episode = force, action, episode  # indexed by absolute frame index
        self.exploration_frames, self.motion_frames = config.exploration_frames, config.motion_frames
        self.transit_frames = int(getattr(config, "transit_frames", 0))  # set by prepare_for_lerobot_train

    @classmethod
    def read(cls, ds_meta: LeRobotDatasetMetadata, config: HapticLfdConfig) -> EpisodeWindows:
        """The wrench, action and episode of each frame of the dataset at ds_meta.root, from its data
        files (only those three columns and `index`)."""
        n = int(ds_meta.total_frames)
        force = np.full((n, config.force_channels), np.nan, dtype=np.float32)
        action = np.full((n, config.motion_channels), np.nan, dtype=np.float32)
        episode = np.full(n, -1, dtype=np.int64)
        files = sorted({ds_meta.get_data_file_path(e) for e in range(int(ds_meta.total_episodes))})
        for rel in files:
            table = pq.read_table(Path(ds_meta.root) / rel, columns=["index", "episode_index", FORCE_KEY, ACTION_KEY])
            index = table.column("index").to_numpy()
            episode[index] = table.column("episode_index").to_numpy()
            for out, key in ((force, FORCE_KEY), (action, ACTION_KEY)):
                values = table.column(key).combine_chunks().flatten().to_numpy(zero_copy_only=False)
                out[index] = values.reshape(len(index), out.shape[1])
        return cls(force, action, episode, config)

    def __call__(self, batch: dict[str, Any]) -> dict[str, Any]:
        """`batch` with each sample's exploration (B, 400, C) and wipe (B, 2000, 3) in place of its
        single frame; a batch that already holds windows (ndim 3) or has no `index` is returned as is."""
        force, index = batch.get(FORCE_KEY), batch.get("index")
        if index is None or not isinstance(force, torch.Tensor) or force.ndim != 2:
            return batch
        start = np.asarray(index, dtype=np.int64).reshape(-1)
        e, m, t = self.exploration_frames, self.motion_frames, self.transit_frames
        last = start + e + t + m - 1
        bad = (start < 0) | (last >= len(self.episode))
        bad[~bad] = self.episode[start[~bad]] != self.episode[last[~bad]]
        if bad.any():  # never from LeRobot's sampler with drop_n_last_frames: a wrong index column
            b = int(np.flatnonzero(bad)[0])
            raise HapticLfdError(f"frame {int(start[b])}: the {e + t + m} frames from it do not lie in one episode")
        out = dict(batch)
        out[FORCE_KEY] = torch.from_numpy(self.force[start[:, None] + np.arange(e)])
        out[ACTION_KEY] = torch.from_numpy(self.action[start[:, None] + np.arange(e + t, e + t + m)])
        return out


def prepare_for_lerobot_train(policy: HapticPolicyLike, ds_meta: LeRobotDatasetMetadata) -> None:
    """Refuse what lerobot-train cannot train, then copy in and freeze the pre-trained encoder."""
    c = policy.config
    if not c.pretrained_encoder:
        raise HapticLfdError(
            "lerobot-train trains step 2 of haptic_lfd: pass --policy.pretrained_encoder=DIR (a checkpoint of "
            "`hapticlog train pretrain`); step 1 and the baseline are `hapticlog train pretrain` and "
            "`hapticlog train lfd --no-pretrain`"
        )
    need = c.exploration_frames + c.motion_frames
    label = next((k for k in _SPONGE_KEYS if k in ds_meta.features), None)
    info = (ds_meta.features.get(label) or {}).get("info") or {} if label else {}
    old_mark = info.get(_OLD_RECORDED_KIND_KEY)
    kind = old_mark or info.get(_KIND_KEY)
    if kind == "replay":
        raise HapticLfdError(
            "the dataset is a policy run (lerobot-record --teleop.type=hapticlog_policy, hapticlog replay), not "
            "demonstrations: train on demonstrations (--teleop.type=hapticlog_demonstrator, hapticlog record demo)"
        )
    lengths = list(ds_meta.episodes["length"])
    # hapticlog_demonstrator in lerobot-record records one frame more (its last observation is the one
    # after the wipe's last action); demonstrations since issue 25 record the lift between exploration
    # and wipe (_LIFT_FRAMES). The sampler still starts only at each episode's first frame.
    layouts = {need: (0, 0), need + 1: (0, 1), need + _LIFT_FRAMES: (_LIFT_FRAMES, 0)}
    layouts[need + _LIFT_FRAMES + 1] = (_LIFT_FRAMES, 1)
    if old_mark == "demo":
        layouts = {need + 1: (0, 1)}
    first = lengths[0] if lengths else need
    transit, extra = layouts.get(first, (0, 0)) if kind in (None, "demo") else (0, 0)
    need += transit + extra
    c.transit_frames, c.extra_last_frames = transit, transit + extra
    bad = [i for i, n in enumerate(lengths) if n != need]
    if bad:
        raise HapticLfdError(
            f"episode {bad[0]} of the dataset has {lengths[bad[0]]} frames; lerobot-train can draw each sample "
            f"from an episode's first frame only when every episode has exactly {need} frames (drop_n_last_frames="
            f"{need - 1}), as episode 0 has; one recorder makes one length (`lerobot-record "
            "--teleop.type=hapticlog_demonstrator` 2441, `hapticlog record demo` 2440): merge the source datasets "
            "with `hapticlog dataset merge`, whose output has hapticlog's 2440, or train with `hapticlog train lfd`, "
            "which reads each episode's protocol frames"
        )
    encoder = _encoder(type(policy), str(Path(c.pretrained_encoder)))
    for name in _ENCODER_FIELDS:
        if getattr(encoder.config, name) != getattr(c, name):
            raise HapticLfdError(
                f"--policy.{name}={getattr(c, name)!r} differs from the pre-trained encoder's "
                f"{getattr(encoder.config, name)!r}; leave it unset"
            )
    with torch.no_grad():
        for layer in ("encoder", "haptic_decoder"):
            getattr(policy, layer).load_state_dict(getattr(encoder, layer).state_dict())
            getattr(policy, layer).requires_grad_(False)
    c.stage = "lfd"
    # read by make_haptic_lfd_pre_post_processors (not a config field: never saved)
    c.episode_windows = EpisodeWindows.read(ds_meta, c)
