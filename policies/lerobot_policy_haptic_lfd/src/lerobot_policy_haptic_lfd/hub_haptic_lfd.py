"""Hub-ready haptic_lfd checkpoints: the files LeRobot's push_model_to_hub adds to a saved policy.

PreTrainedPolicy.push_model_to_hub saves the policy (config.json, model.safetensors), then writes
README.md (generate_model_card) and train_config.json (TrainPipelineConfig.save_pretrained) into
the same folder and uploads it. `write_hub_files` writes those two files the same way into a local
checkpoint, so every checkpoint hapticlog saves is already the folder push_to_hub would upload.
The model card is LeRobot's own template plus this policy's section: the paper, what it was
trained on and its metrics. Nothing here touches the network: LeRobot's card.validate() asks
the Hub, so it runs only on the push path (HapticLfdPolicy.generate_model_card).
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from huggingface_hub import ModelCard
    from lerobot.configs.train import TrainPipelineConfig
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from lerobot.policies.pretrained import PreTrainedPolicy

    from .configuration_haptic_lfd import HapticLfdConfig

PAPER = (
    'Aoyama et al., "Few-Shot Learning of Force-Based Motions From Demonstration Through '
    'Pre-training of Haptic Representation"'
)
MODEL_CARD_FILE = "README.md"
TRAIN_CONFIG_FILE = "train_config.json"  # lerobot.configs.train.TRAIN_CONFIG_NAME


def train_config_for(
    config: HapticLfdConfig,
    *,
    steps: int,
    batch_size: int,
    seed: int,
    dataset_repo_id: str = "local/hapticlog",
    dataset_root: str | Path | None = None,
) -> TrainPipelineConfig:
    """The TrainPipelineConfig of a training hapticlog ran itself (lerobot-train writes its own)."""
    from lerobot.configs.default import DatasetConfig
    from lerobot.configs.train import TrainPipelineConfig

    return TrainPipelineConfig(
        dataset=DatasetConfig(repo_id=dataset_repo_id, root=None if dataset_root is None else str(dataset_root)),
        policy=config,
        steps=int(steps),
        batch_size=int(batch_size),
        seed=int(seed),
    )


def _section(config: HapticLfdConfig, training: dict[str, Any] | None, metrics: dict[str, float] | None) -> str:
    intro = (
        f"This policy implements {PAPER}: a haptic VAE encoder pre-trained on unsupervised "
        f"explorations of {config.exploration_frames} frames of {config.force_channels}-axis wrench "
        f"(step 1), and a motion decoder trained from a few kinaesthetic demonstrations to generate a "
        f"{config.motion_frames}-frame end-effector wiping motion (step 2). Written by hapticlog; load it "
        "with `lerobot_policy_haptic_lfd.load_checkpoint`, which verifies the folder and never runs code "
        "from it."
    )
    lines = ["", "## haptic_lfd", "", intro, "", f"- training stage: `{config.stage}`"]
    for key, value in (training or {}).items():
        lines.append(f"- {key.replace('_', ' ')}: {value}")
    if metrics:
        lines += ["", "### Metrics", "", "| metric | value |", "| --- | --- |"]
        lines += [f"| {k} | {v:.6g} |" for k, v in metrics.items()]
    return "\n".join(lines) + "\n"


def model_card(
    policy: PreTrainedPolicy,
    cfg: TrainPipelineConfig,
    dataset_meta: LeRobotDatasetMetadata | None = None,
    training: dict[str, Any] | None = None,
    metrics: dict[str, float] | None = None,
) -> ModelCard:
    """LeRobot's model card (its template and context) with the haptic_lfd section, unvalidated."""
    from huggingface_hub import ModelCard, ModelCardData
    from lerobot.policies.pretrained import _build_card_context

    c = policy.config
    data = ModelCardData(
        license=c.license or "apache-2.0",
        library_name="lerobot",
        pipeline_tag="robotics",
        tags=sorted({*(c.tags or []), "robotics", "lerobot", "haptic_lfd", "force-control"}),
        model_name="haptic_lfd",
        datasets=cfg.dataset.repo_id,
    )
    context = _build_card_context(cfg, dataset_meta, c.input_features, c.output_features)
    context["policy_repo_id"] = c.repo_id
    context["base_model"] = None
    template = files("lerobot.templates").joinpath("lerobot_modelcard_template.md").read_text(encoding="utf-8")
    card: ModelCard = ModelCard.from_template(data, template_str=template, **context)
    card.text += _section(c, training, metrics)
    return card


def write_hub_files(
    policy: PreTrainedPolicy,
    folder: str | Path,
    cfg: TrainPipelineConfig,
    training: dict[str, Any] | None = None,
    metrics: dict[str, float] | None = None,
) -> None:
    """README.md and train_config.json into a saved checkpoint folder, as push_model_to_hub does."""
    folder = Path(folder)
    model_card(policy, cfg, training=training, metrics=metrics).save(str(folder / MODEL_CARD_FILE))
    cfg.save_pretrained(folder)
