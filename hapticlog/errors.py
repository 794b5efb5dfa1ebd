"""The one exception type hapticlog raises for bad user input; the CLI prints its message alone."""

from __future__ import annotations

from collections.abc import Callable
from types import TracebackType
from typing import Any

ExceptHook = Callable[[type[BaseException], BaseException, TracebackType | None], Any]  # sys.excepthook


class HapticlogError(Exception):
    """A problem with the user's input (a dataset, a file, an argument), stated in one sentence."""


def _is_refusal(exc: BaseException) -> bool:
    if isinstance(exc, HapticlogError):
        return True
    # the haptic_lfd policy plugin's refusals (it does not depend on hapticlog); looked up, not imported
    import sys

    policy = sys.modules.get("lerobot_policy_haptic_lfd")
    refusal = getattr(policy, "HapticLfdError", None)
    return refusal is not None and isinstance(exc, refusal)


def _one_line_hook(original: ExceptHook) -> ExceptHook:
    def excepthook(kind: type[BaseException], exc: BaseException, tb: TracebackType | None) -> Any:
        if not _is_refusal(exc):
            return original(kind, exc, tb)
        import logging
        import os
        import sys

        print(f"hapticlog: error: {exc}", file=sys.stderr)
        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
        # An uncaught exception always exits 1 and sys.exit cannot run inside the hook; the command's own
        # finally blocks (dataset.finalize, robot.disconnect) have already run when it is called.
        os._exit(2)

    excepthook._hapticlog = True  # type: ignore[attr-defined]  # a mark on the function, read by getattr
    return excepthook


def install_one_line_refusals() -> None:
    """In a LeRobot command (installed by hapticlog's LeRobot plugins, which every lerobot-* command
    imports): a hapticlog refusal that reaches the top prints one line, `hapticlog: error: ...`, and
    exits 2, as the hapticlog CLI does; LeRobot's scripts have no handler of their own, so Python
    would print the whole traceback. Every other exception keeps Python's traceback."""
    import sys

    if not getattr(sys.excepthook, "_hapticlog", False):
        sys.excepthook = _one_line_hook(sys.excepthook)
