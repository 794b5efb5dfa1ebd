"""One helper the CLI tests share: run hapticlog's Typer app in-process and assert that it refused
with one HapticlogError line holding every needle."""

from __future__ import annotations

from typer.testing import CliRunner

from hapticlog.cli import app
from hapticlog.errors import HapticlogError

runner = CliRunner()


def refused(args, *needles: str) -> str:
    """Run the CLI; assert it refused with one HapticlogError line containing every needle."""
    result = runner.invoke(app, [str(a) for a in args])
    assert isinstance(result.exception, HapticlogError), (args, result.output, result.exception)
    message = str(result.exception)
    assert "\n" not in message
    for needle in needles:
        assert needle in message, message
    return message
