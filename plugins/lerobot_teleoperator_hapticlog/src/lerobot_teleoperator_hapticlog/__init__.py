"""LeRobot teleoperator plugin for hapticlog (docs/lerobot.md): the simulated kinaesthetic
demonstrator (`--teleop.type=hapticlog_demonstrator`) and a trained haptic_lfd policy run the way
`hapticlog replay --policy` runs it (`--teleop.type=hapticlog_policy`).

Imported by LeRobot's register_third_party_plugins() (its distribution is `lerobot_teleoperator_*`).
In lerobot-record each ends its episode when its protocol is complete (episode_end): a
demonstration after frame 2399, a policy run after frame 2400.
"""

from .demonstrator import HapticlogDemonstrator, HapticlogDemonstratorConfig
from .episode_end import install_episode_end
from .policy_operator import HapticlogPolicy, HapticlogPolicyConfig

install_episode_end()  # lerobot-record: each operator ends its episode when its protocol is complete

__all__ = ["HapticlogDemonstrator", "HapticlogDemonstratorConfig", "HapticlogPolicy", "HapticlogPolicyConfig"]
