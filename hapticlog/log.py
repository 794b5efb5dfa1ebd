"""Library progress and notices go through the standard `logging` module, under the "hapticlog"
logger tree (`logging.getLogger(__name__)` in each module), so a program that uses hapticlog as a
library routes, filters or silences them as it does any other library's. Nothing here configures
logging at import: only the `hapticlog` CLI calls `show_on_console()`, which keeps its one-line
output as it was: progress (INFO) on stdout as plain lines, notices (WARNING and above) on stderr
prefixed "hapticlog: ". Without it, Python's last-resort handler still prints warnings to stderr;
under LeRobot's scripts (lerobot-record with hapticlog's plugins) LeRobot's own logging setup shows
them."""

from __future__ import annotations

import logging
import sys
from typing import TextIO

ROOT = "hapticlog"


class _CurrentStream(logging.StreamHandler):  # type: ignore[type-arg]  # generic only in typeshed
    """A stream handler that writes to whatever sys.stdout / sys.stderr is when a record arrives:
    test runners and Typer's CliRunner swap those objects after the handler exists."""

    def __init__(self, name: str) -> None:
        super().__init__()
        self._name = name

    @property
    def stream(self) -> TextIO:
        return getattr(sys, self._name)  # type: ignore[no-any-return]

    @stream.setter
    def stream(self, _value: TextIO) -> None:  # logging.StreamHandler.__init__ assigns one; ignored
        pass


class _Below(logging.Filter):
    def __init__(self, level: int) -> None:
        super().__init__()
        self.level = level

    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno < self.level


def show_on_console() -> None:
    """Show hapticlog's progress on stdout and its notices on stderr, as the CLI always has; once per
    process (a forked worker inherits it)."""
    logger = logging.getLogger(ROOT)
    if any(isinstance(h, _CurrentStream) for h in logger.handlers):
        return
    progress = _CurrentStream("stdout")
    progress.setLevel(logging.INFO)
    progress.addFilter(_Below(logging.WARNING))
    progress.setFormatter(logging.Formatter("%(message)s"))
    notices = _CurrentStream("stderr")
    notices.setLevel(logging.WARNING)
    notices.setFormatter(logging.Formatter("hapticlog: %(message)s"))
    logger.addHandler(progress)
    logger.addHandler(notices)
    logger.setLevel(logging.INFO)
