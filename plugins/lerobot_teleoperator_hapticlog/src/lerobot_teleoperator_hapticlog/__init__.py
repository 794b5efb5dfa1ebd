"""LeRobot teleoperator plugin for hapticlog (docs/lerobot.md): the simulated kinaesthetic
demonstrator (`--teleop.type=hapticlog_demonstrator`) and a trained haptic_lfd policy run the way
`hapticlog replay --policy` runs it (`--teleop.type=hapticlog_policy`).

Imported by LeRobot's register_third_party_plugins() (its distribution is `lerobot_teleoperator_*`).
In lerobot-record each ends its episode when its protocol is complete (episode_end): a
demonstration or a policy run after frame 2400 (2401 frames: hapticlog's reader pairs LeRobot's
observation k+1 with action k, hapticlog.dataset.lerobot_recorded). With one of them,
lerobot-record refuses at parse time what they cannot record (record_checks).
"""

from hapticlog.errors import install_one_line_refusals

from .demonstrator import HapticlogDemonstrator, HapticlogDemonstratorConfig
from .episode_end import install_episode_end
from .policy_operator import HapticlogPolicy, HapticlogPolicyConfig
from .record_checks import install_record_checks

install_episode_end()  # lerobot-record: each operator ends its episode when its protocol is complete
install_record_checks()  # lerobot-record: the options checked at parse time, the kind marked, no folder left by a refusal
install_one_line_refusals()  # a refusal prints one line, not a traceback

__all__ = ["HapticlogDemonstrator", "HapticlogDemonstratorConfig", "HapticlogPolicy", "HapticlogPolicyConfig"]
