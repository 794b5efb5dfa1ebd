"""Library progress and notices go through `logging` (hapticlog.log): a library caller gets them as
log records it can route, and the CLI shows them as it always did (progress on stdout, notices on
stderr prefixed "hapticlog: "), also when Typer's CliRunner swaps the streams."""

from __future__ import annotations

import logging
import subprocess
import sys

from test_cli_input_checks import _rolled_back_copy, demo2  # noqa: F401  (the module-scoped fixture)

from hapticlog.dataset.writer import HapticDatasetWriter


def test_a_library_caller_gets_the_writers_recovery_notice_as_a_log_record(demo2, tmp_path, caplog):  # noqa: F811
    root = _rolled_back_copy(demo2, tmp_path)
    with caplog.at_level(logging.INFO, logger="hapticlog"):
        HapticDatasetWriter.open(root, "demo").close()
    notices = [r for r in caplog.records if r.name == "hapticlog.dataset.writer"]
    assert [r.levelno for r in notices] == [logging.WARNING]
    assert notices[0].getMessage().startswith(f"{root}: recovered episode 1,")


_SCRIPT = """
import logging
from hapticlog.log import show_on_console
show_on_console()
show_on_console()  # once per process: a second call adds nothing
logging.getLogger("hapticlog.study.registered.runner").info("[experiment] a progress line")
logging.getLogger("hapticlog.dataset.writer").warning("recovered episode 1, a notice")
logging.getLogger("hapticlog.study").debug("not shown")
logging.getLogger("somebody.else").warning("not ours")
"""


def test_the_cli_shows_progress_on_stdout_and_notices_on_stderr_once():
    done = subprocess.run([sys.executable, "-c", _SCRIPT], capture_output=True, text=True, timeout=120, check=True)
    assert done.stdout.splitlines() == ["[experiment] a progress line"]
    # "not ours" reaches stderr through Python's last-resort handler, unprefixed: not hapticlog's to format
    assert done.stderr.splitlines() == ["hapticlog: recovered episode 1, a notice", "not ours"]


def test_without_the_cli_nothing_is_configured_at_import():
    script = "import hapticlog.cli, logging; print(len(logging.getLogger('hapticlog').handlers))"
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True)
    assert done.stdout.strip() == "0"
