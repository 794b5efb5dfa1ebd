"""Configuration of the `haptic_lfd` policy (Aoyama et al., haptic VAE encoder + motion decoder).

Every hyper-parameter of the paper (Sec. IV-D) is a field here with the paper's value as default;
where the paper is ambiguous the chosen default is documented next to the field and in
docs/policy.md of the hapticlog repository.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.optim import AdamConfig

FORCE_KEY = "observation.force"
# The encoder's (mu, logvar) of an exploration, concatenated: step 2 with a frozen encoder may pass
# it instead of the wrench (HapticLfdPolicy.motion_loss).
POSTERIOR_KEY = "observation.haptic_posterior"
ACTION_KEY = "action"

_ACTIVATIONS = ("relu", "sigmoid", "identity")
_ARCHITECTURES = ("linear", "template")
# The readings of the paper's architecture sentences (docs/policy.md, docs/preregistration.md,
# docs/preregistration2.md), as the config fields each sets: `architecture_fields(name)`.
ARCHITECTURE_PRESETS: dict[str, dict[str, Any]] = {
    # no hidden layer: Linear(2400, 2L); ReLU on the reconstruction; dropout on the latent
    "linear": {"architecture": "linear", "vae_output_activation": "relu", "motion_output_activation": "identity"},
    # the VAE template: a hidden ReLU layer on each side, dropout on the decoders' hidden layer,
    # sigmoid outputs (the data are scaled into [0, 0.9], inside the sigmoid's range)
    "template": {
        "architecture": "template",
        "hidden_dim": 32,
        "vae_output_activation": "sigmoid",
        "motion_output_activation": "sigmoid",
    },
    # registration 2's primary: the template VAE, and the motion decoder as the paper's text has it,
    # "1 fully connected layer with a dropout rate of 0.1": dropout on z, Linear(L, out), no activation
    "literal": {
        "architecture": "template",
        "hidden_dim": 32,
        "vae_output_activation": "sigmoid",
        "motion_decoder": "linear",
        "motion_output_activation": "identity",
    },
}


def architecture_fields(name: str) -> dict[str, Any]:
    """The config fields of a named architecture reading ("linear" or "template")."""
    if name not in ARCHITECTURE_PRESETS:
        raise HapticLfdError(f"architecture {name!r}: use one of {', '.join(ARCHITECTURE_PRESETS)}")
    return dict(ARCHITECTURE_PRESETS[name])


_LATENT_MODES = ("sample", "mean")


class HapticLfdError(ValueError):
    """Bad input to the haptic_lfd policy (shape, NaN, wrong checkpoint), stated in one sentence."""


@PreTrainedConfig.register_subclass("haptic_lfd")
@dataclass
class HapticLfdConfig(PreTrainedConfig):  # type: ignore[misc]  # LeRobot ships no type information
    # --- data layout ------------------------------------------------------------------------
    exploration_frames: int = 400  # 200 press + 200 lateral frames at 100 Hz
    force_channels: int = 6  # fx, fy, fz, tx, ty, tz
    motion_frames: int = 2000  # 20 s wipe at 100 Hz
    motion_channels: int = 3  # end-effector x, y, z

    # --- haptic VAE (step 1) ----------------------------------------------------------------
    latent_dim: int = 5
    # "linear": encoder Linear(2400, 2L), decoders Linear(L, out) (today's reading, the default);
    # "template": encoder Linear(2400, H) + ReLU + Linear(H, 2L), decoders Linear(L, H) + ReLU +
    # dropout + Linear(H, out). Named presets: ARCHITECTURE_PRESETS.
    architecture: str = "linear"
    hidden_dim: int = 32  # H, the template's hidden width (unused by "linear")
    # The paper: "1 fully connected encoder layer, 1 sampling step, and 1 fully connected decoder
    # layer with ReLU as the activation function". With one layer each side the only place a ReLU
    # does not cripple the Gaussian parameters is the reconstruction output (targets are in
    # [0, 0.9], so a non-negative output is natural). "relu" | "sigmoid" | "identity".
    vae_output_activation: str = "relu"
    # Dropout "on the decoder": for "linear" applied to the decoder's input (the sampled latent),
    # the only tensor a single-layer decoder has besides its output; for "template" to its hidden layer.
    vae_decoder_dropout: float = 0.1
    kl_beta: float = 0.06
    # Reconstruction MSE summed over the 2400 inputs of a sample (then averaged over the batch),
    # KL summed over latent dims: the usual VAE scaling. With a per-element mean the beta=0.06 KL
    # term outweighs the whole reconstruction error and the posterior collapses. "sum" | "mean".
    vae_reconstruction_reduction: str = "sum"
    pretrain_lr: float = 1e-4
    pretrain_epochs: int = 200
    # The paper gives no batch size; 32 gives 32 Adam steps per epoch over 1000 explorations.
    pretrain_batch_size: int = 32

    # --- motion decoder (step 2) ------------------------------------------------------------
    # None: the architecture's own ("linear": Linear(L, out); "template": a hidden layer as the VAE's
    # decoder). "linear" or "hidden" sets it apart from the VAE's, e.g. the "literal" preset.
    motion_decoder: str | None = None
    # applied to the decoder's input latent ("linear"), or to its hidden layer ("hidden")
    motion_decoder_dropout: float = 0.1
    motion_output_activation: str = "identity"  # the paper names none; "relu" | "sigmoid" | "identity"
    lfd_lr: float = 1e-3
    lfd_epochs: int = 10000
    lfd_batch_size: int | None = None  # None: full batch (N <= 12 demonstrations)
    # Eq. (2) says z ~ q(z|x) during step 2: sample by default; "mean" uses the posterior mean.
    lfd_train_latent: str = "sample"
    # Sec. III-C: z = E(x) at test time; the posterior mean makes inference deterministic.
    inference_latent: str = "mean"

    # --- pre-processing: Butterworth filter on the wrench -------------------------------------
    # The paper's literal values (r=70000, fp=1000 Hz, fs=100 Hz, 3/40 dB) have the stopband below
    # the passband, which scipy's buttord turns into a high-pass design, and are far above the
    # 50 Hz Nyquist limit of 100 Hz data. Defaults: a real low-pass for 100 Hz data. Setting the
    # paper's numbers here reproduces exactly what buttord/butter make of them (with a warning).
    filter_enabled: bool = True
    filter_sample_rate: float = 100.0
    filter_passband_hz: float = 10.0
    filter_stopband_hz: float = 25.0
    filter_gpass_db: float = 3.0
    filter_gstop_db: float = 40.0

    # --- pre-processing: min-max scaling ----------------------------------------------------
    scale_low: float = 0.0
    scale_high: float = 0.9

    # --- bookkeeping -------------------------------------------------------------------------
    # Which training produced the weights: "untrained", "pretrain" (VAE only: the motion decoder
    # is still random), "lfd" (frozen pre-trained encoder + motion decoder) or "joint" (encoder
    # and motion decoder trained together on demonstrations, the no-pre-training baseline).
    stage: str = "untrained"

    # --- inference ---------------------------------------------------------------------------
    n_action_steps: int = 2000  # select_action serves this many steps of one generated motion

    # --- lerobot-train (docs/lerobot.md) -------------------------------------------------------
    # Step 2 under LeRobot's trainer: the step-1 checkpoint whose encoder (and wrench statistics)
    # are copied in and frozen; only the motion decoder trains. Read when LeRobot builds a policy
    # to train (make_policy with a dataset), never when a trained checkpoint is loaded.
    pretrained_encoder: str | None = None

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "STATE": NormalizationMode.MIN_MAX,
            "ACTION": NormalizationMode.MIN_MAX,
        }
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("vae_output_activation", "motion_output_activation"):
            if getattr(self, name) not in _ACTIVATIONS:
                raise HapticLfdError(f"{name}={getattr(self, name)!r}: use one of {', '.join(_ACTIVATIONS)}")
        if self.architecture not in _ARCHITECTURES:
            raise HapticLfdError(f"architecture={self.architecture!r}: use one of {', '.join(_ARCHITECTURES)}")
        if self.motion_decoder not in (None, "linear", "hidden"):
            raise HapticLfdError(f"motion_decoder={self.motion_decoder!r}: use linear, hidden, or leave it unset")
        for name in ("lfd_train_latent", "inference_latent"):
            if getattr(self, name) not in _LATENT_MODES:
                raise HapticLfdError(f"{name}={getattr(self, name)!r}: use one of {', '.join(_LATENT_MODES)}")
        if self.stage not in ("untrained", "pretrain", "lfd", "joint"):
            raise HapticLfdError(f"stage={self.stage!r}: use untrained, pretrain, lfd or joint")
        if self.vae_reconstruction_reduction not in ("sum", "mean"):
            raise HapticLfdError("vae_reconstruction_reduction must be 'sum' or 'mean'")
        if not 0 < self.n_action_steps <= self.motion_frames:
            raise HapticLfdError(f"n_action_steps must be in [1, motion_frames={self.motion_frames}]")
        for name in (
            "exploration_frames",
            "force_channels",
            "motion_frames",
            "motion_channels",
            "latent_dim",
            "hidden_dim",
            "pretrain_epochs",
            "pretrain_batch_size",
            "lfd_epochs",
        ):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise HapticLfdError(f"{name}={getattr(self, name)!r}: must be a whole number of at least 1")
        for name in ("vae_decoder_dropout", "motion_decoder_dropout"):
            if not 0 <= getattr(self, name) < 1:
                raise HapticLfdError(f"{name}={getattr(self, name)!r}: must lie in [0, 1)")
        for name in ("pretrain_lr", "lfd_lr", "filter_sample_rate", "filter_gpass_db", "filter_gstop_db"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise HapticLfdError(f"{name}={getattr(self, name)!r}: must be a finite number above 0")
        for name in ("kl_beta", "scale_low", "scale_high", "filter_passband_hz", "filter_stopband_hz"):
            if not math.isfinite(getattr(self, name)) or (name == "kl_beta" and self.kl_beta < 0):
                raise HapticLfdError(
                    f"{name}={getattr(self, name)!r}: must be a finite number"
                    + (" of at least 0" if name == "kl_beta" else "")
                )
        # The hub upload of lerobot-train and save_pretrained: only to a named repository.
        # (Inherited fields are annotated where assigned: lerobot ships no type information.)
        self.push_to_hub: bool = bool(self.push_to_hub and self.repo_id)
        if not self.scale_high > self.scale_low:
            raise HapticLfdError("scale_high must be greater than scale_low")
        if not self.input_features:
            self.input_features: dict[str, PolicyFeature] | None = {
                FORCE_KEY: PolicyFeature(type=FeatureType.STATE, shape=(self.force_channels,))
            }
        if not self.output_features:
            self.output_features: dict[str, PolicyFeature] | None = {
                ACTION_KEY: PolicyFeature(type=FeatureType.ACTION, shape=(self.motion_channels,))
            }

    @property
    def exploration_dim(self) -> int:
        return self.exploration_frames * self.force_channels

    @property
    def motion_dim(self) -> int:
        return self.motion_frames * self.motion_channels

    @property
    def motion_hidden_layer(self) -> bool:
        """Whether the motion decoder has a hidden layer (module docstring of modeling_haptic_lfd)."""
        if self.motion_decoder is None:
            return self.architecture == "template"
        return self.motion_decoder == "hidden"

    @property
    def haptic_dropout_width(self) -> int:
        """Width of the tensor the VAE decoder's dropout acts on: the hidden layer, or the latent."""
        return self.hidden_dim if self.architecture == "template" else self.latent_dim

    @property
    def motion_dropout_width(self) -> int:
        """Width of the tensor the motion decoder's dropout acts on: the hidden layer, or the latent."""
        return self.hidden_dim if self.motion_hidden_layer else self.latent_dim

    # The policy maps a whole exploration to a whole motion. hapticlog.train trains it on
    # episode-level arrays; lerobot-train's per-frame sampler draws each episode's first frame only
    # (drop_n_last_frames), and that frame is all a sample asks LeRobot's loader for: no delta
    # indices. The sample's exploration wrench (the observations of frames 0..399) and wipe (the
    # actions of frames 400..2399) are read from the episode's frames, loaded once for the whole
    # dataset, when the pre-processor takes the batch (lerobot_train_haptic_lfd.EpisodeWindows).
    # LeRobot's loader asked for the same 2400 frames per sample takes ~0.2 s a sample
    # (docs/lerobot.md).
    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> None:
        return None

    @property
    def drop_n_last_frames(self) -> int:
        # extra_last_frames: set (not a config field) by prepare_for_lerobot_train for episodes recorded longer
        return self.exploration_frames + self.motion_frames - 1 + getattr(self, "extra_last_frames", 0)

    @property
    def reward_delta_indices(self) -> None:
        return None

    def get_optimizer_preset(self) -> AdamConfig:
        return AdamConfig(lr=self.lfd_lr, weight_decay=0.0)

    def get_scheduler_preset(self) -> None:
        return None

    def validate_features(self) -> None:
        if FORCE_KEY not in (self.input_features or {}):
            raise HapticLfdError(f"haptic_lfd needs the input feature {FORCE_KEY!r}")
        if ACTION_KEY not in (self.output_features or {}):
            raise HapticLfdError(f"haptic_lfd needs the output feature {ACTION_KEY!r}")
