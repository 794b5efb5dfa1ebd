"""`hapticlog` command line: one Typer app, one sub-module per concern under hapticlog.commands.

Command modules import their heavy dependencies (torch, lerobot, pybullet) inside the command
functions, so `hapticlog --help` stays fast.
"""

from __future__ import annotations

import importlib

import click
import typer

app = typer.Typer(
    name="hapticlog",
    help="Few-shot learning of force-based motions from demonstration: record, train, replay, view.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)

# (module under hapticlog.commands, attribute, how it is mounted): a sub-app is mounted as a
# group (`hapticlog record explore`), a function as a single command (`hapticlog view`).
_COMMANDS = [
    ("record", "app", "group:record"),
    ("train", "app", "group:train"),
    ("mcap", "import_app", "group:import"),
    ("mcap", "export_app", "group:export"),
    ("view", "view", "command:view"),
    ("replay", "replay", "command:replay"),
    ("experiment", "experiment", "command:experiment"),
    ("experiment", "demo", "command:demo"),
]


def _mount() -> None:
    for module_name, attr, how in _COMMANDS:
        module = importlib.import_module(f"hapticlog.commands.{module_name}")
        target = getattr(module, attr)
        kind, name = how.split(":")
        if kind == "group":
            app.add_typer(target, name=name)
        else:
            app.command(name=name)(target)


_mount()


def main() -> None:
    """Entry point: user errors print as one line on stderr and exit with status 2, no traceback."""
    import sys

    from hapticlog.errors import HapticlogError

    try:
        # Without standalone mode click returns typer.Exit's code instead of exiting with it.
        code = app(standalone_mode=False)
    except HapticlogError as err:
        print(f"hapticlog: error: {err}", file=sys.stderr)
        sys.exit(2)
    except click.exceptions.Abort:
        print("hapticlog: interrupted", file=sys.stderr)
        sys.exit(130)
    except click.exceptions.ClickException as err:
        err.show()
        sys.exit(err.exit_code)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
