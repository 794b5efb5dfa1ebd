"""What lerobot-record's configuration must say when one of hapticlog's operators records, checked
when the command line is parsed, before any dataset folder is made or the arm connected.

* One episode per run. lerobot-record (0.6.1) calls the same teleoperator for every episode with
  no per-episode hook (lerobot/scripts/lerobot_record.py, record(): `teleop.connect()` once, then
  `record_loop` per episode), and the robot keeps the one `--robot.sponge` and is not brought back
  to the contact start: a second episode would hold the arm still where the first ended. So
  `--dataset.num_episodes` other than 1 is refused; the next sponge is `--resume=true`.
* The kind. The operator is known here, not in the dataset LeRobot writes, so the kind is written
  into `observation.sponge`'s `info` (hapticlog.dataset.lerobot_recorded.RECORDED_KIND_KEY): a policy
  run is read as a `replay` dataset, a demonstration as a `demo` one. lerobot-record builds the
  features with `combine_feature_dicts`, which keeps only dtype, names and shape of a vector, so
  the name lerobot_record calls is wrapped to add it to the result (as episode_end wraps
  init_keyboard_listener).
"""

from __future__ import annotations

import functools

from hapticlog.dataset.labels import SPONGE_KEY
from hapticlog.dataset.lerobot_recorded import RECORDED_KIND_KEY
from hapticlog.errors import HapticlogError

from .episode_end import record_modules

_KINDS = {"hapticlog_demonstrator": "demo", "hapticlog_policy": "replay"}
_KIND: list[str] = []  # the kind of this lerobot-record run, once its configuration is checked


def check_record_config(cfg) -> None:
    kind = _KINDS.get(getattr(cfg.teleop, "type", None))
    if kind is None:
        return
    if cfg.dataset.num_episodes != 1:
        raise HapticlogError(
            f"--teleop.type={cfg.teleop.type} records one episode per run (lerobot-record does not reset the arm or "
            f"the operator between episodes), not --dataset.num_episodes={cfg.dataset.num_episodes}: pass "
            "--dataset.num_episodes=1 and add the next episode with --resume=true"
        )
    _KIND[:] = [kind]


def _marking(original):
    @functools.wraps(original)
    def combine_feature_dicts(*dicts):
        out = original(*dicts)
        if _KIND and SPONGE_KEY in out:
            out[SPONGE_KEY]["info"] = {RECORDED_KIND_KEY: _KIND[0]}
        return out

    combine_feature_dicts._hapticlog_kind = True  # type: ignore[attr-defined]
    return combine_feature_dicts


def install_record_checks() -> None:
    """Idempotent: run check_record_config after RecordConfig's own __post_init__, and mark the kind
    in the features lerobot-record combines."""
    for module in record_modules():
        if not getattr(module.combine_feature_dicts, "_hapticlog_kind", False):
            module.combine_feature_dicts = _marking(module.combine_feature_dicts)
        config = module.RecordConfig
        original = config.__post_init__
        if getattr(original, "_hapticlog_checks", False):
            continue

        @functools.wraps(original)
        def post_init(self, _original=original):
            _original(self)
            check_record_config(self)

        post_init._hapticlog_checks = True  # type: ignore[attr-defined]
        config.__post_init__ = post_init
