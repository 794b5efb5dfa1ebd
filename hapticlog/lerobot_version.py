"""The LeRobot release hapticlog's LeRobot plugins patch, checked when they patch it.

The plugins wrap a few LeRobot functions at import (the porting surface, docs/lerobot.md): each
wrapper was written against LeRobot's internals of LEROBOT_PATCHED (their names, arguments and the
order lerobot-record calls them in), which another release may change without notice. So before
patching, `check_lerobot_version` compares the installed release: a different one is reported in
one warning line naming both versions and the doc table to port, once per process. A warning, not
an error: every lerobot-* command imports the plugins, and an error would stop LeRobot's own robots
and policies too, which the patches fall through for; a name the wrappers need that is missing is
an error where the patch is installed (`require`).
"""

from __future__ import annotations

import warnings
from types import ModuleType

from hapticlog.errors import HapticlogError

LEROBOT_PATCHED = "0.6.1"
PORTING_DOC = "docs/lerobot.md, 'The porting surface for the next LeRobot release'"
_WARNED: list[str] = []


class LeRobotVersionWarning(UserWarning):
    """The installed LeRobot is not the release hapticlog's plugins were written for."""


def installed_lerobot() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("lerobot")
    except PackageNotFoundError:
        return "unknown"


def version_problem(installed: str) -> str | None:
    if installed == LEROBOT_PATCHED:
        return None
    return (
        f"hapticlog's LeRobot plugins patch LeRobot {LEROBOT_PATCHED} internals, but LeRobot {installed} is "
        f"installed: hapticlog's robot and teleoperator types may record wrongly until the patches are ported "
        f"({PORTING_DOC}); install lerobot=={LEROBOT_PATCHED} to use them as tested"
    )


def check_lerobot_version(installed: str | None = None) -> str | None:
    """Warn once (LeRobotVersionWarning) if the installed LeRobot is not LEROBOT_PATCHED; the message, or None."""
    problem = version_problem(installed_lerobot() if installed is None else installed)
    if problem is not None and problem not in _WARNED:
        _WARNED.append(problem)
        warnings.warn(problem, LeRobotVersionWarning, stacklevel=2)
    return problem


def require(module: ModuleType, name: str) -> None:
    """The LeRobot name a patch wraps exists, or one error naming it and the release it was written for."""
    if not callable(getattr(module, name, None)):
        raise HapticlogError(
            f"{module.__name__}.{name} is not in LeRobot {installed_lerobot()}: hapticlog's plugins patch it as "
            f"LeRobot {LEROBOT_PATCHED} has it ({PORTING_DOC})"
        )
