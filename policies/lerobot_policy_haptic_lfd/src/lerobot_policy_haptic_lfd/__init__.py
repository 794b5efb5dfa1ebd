"""LeRobot policy plugin `haptic_lfd` (Aoyama et al., few-shot force-based motions through a
pre-trained haptic representation).

Importing this package registers the config (`haptic_lfd`) with PreTrainedConfig and the
processor steps with ProcessorStepRegistry; LeRobot's register_third_party_plugins() imports it.
"""

from .checkpoint_haptic_lfd import read_config
from .configuration_haptic_lfd import (
    ACTION_KEY,
    ARCHITECTURE_PRESETS,
    FORCE_KEY,
    POSTERIOR_KEY,
    HapticLfdConfig,
    HapticLfdError,
    architecture_fields,
)
from .modeling_haptic_lfd import HapticLfdPolicy, LatentNoise, check_checkpoint_type, load_checkpoint
from .preprocessing_haptic_lfd import check_exploration, check_motion, compute_stats, design_butterworth, filter_wrench
from .processor_haptic_lfd import ALLOWED_STEPS, load_processors, make_haptic_lfd_pre_post_processors

__all__ = [
    "ACTION_KEY",
    "ALLOWED_STEPS",
    "ARCHITECTURE_PRESETS",
    "FORCE_KEY",
    "POSTERIOR_KEY",
    "HapticLfdConfig",
    "HapticLfdError",
    "HapticLfdPolicy",
    "LatentNoise",
    "architecture_fields",
    "check_checkpoint_type",
    "check_exploration",
    "check_motion",
    "compute_stats",
    "design_butterworth",
    "filter_wrench",
    "load_checkpoint",
    "load_processors",
    "make_haptic_lfd_pre_post_processors",
    "read_config",
]
