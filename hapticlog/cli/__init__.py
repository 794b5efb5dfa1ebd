"""`hapticlog` command line: one Typer app, one sub-module per command group in this package.

Command modules import their heavy dependencies (torch, lerobot, pybullet) inside the command
functions, so `hapticlog --help` stays fast.

Every way a command can end badly ends in one line on stderr:
- a usage error (missing, unknown, out-of-range or mistyped option or argument):
  `hapticlog record explore: error: Invalid value for '--episodes': ... See '... --help'.`, exit 2;
- a problem with the user's input (HapticlogError): `hapticlog: error: ...`, exit 2;
- a path the system refuses (a read-only or full file system, a name too long, a file where a
  folder should be, no permission: an OSError with one of FILE_ERRNOS): `hapticlog: error: PATH:
  what the system said; what to do`, exit 2 (what was already committed stays as it was);
- Ctrl-C: `hapticlog: interrupted`, exit 130;
- anything else (a bug): one line naming the exception and the file holding its full traceback,
  exit 1. `hapticlog --debug ...` or HAPTICLOG_DEBUG=1 prints the traceback instead.
"""

from __future__ import annotations

import errno
import importlib
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, NoReturn

import typer

from hapticlog.log import show_on_console

if TYPE_CHECKING:
    from typer._click.exceptions import UsageError

app = typer.Typer(
    name="hapticlog",
    help="Few-shot learning of force-based motions from demonstration: record, train, replay, view.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)

DEBUG_ENV = "HAPTICLOG_DEBUG"
_debug = False


@app.callback()
def _global_options(
    debug: Annotated[
        bool, typer.Option("--debug", help=f"Print the full traceback of an internal error (or set {DEBUG_ENV}=1).")
    ] = False,
) -> None:
    global _debug
    _debug = debug
    show_on_console()  # library progress and notices (hapticlog.log), shown as they always were


# (module under hapticlog.cli, attribute, how it is mounted): a sub-app is mounted as a
# group (`hapticlog record explore`), a function as a single command (`hapticlog view`).
_COMMANDS = [
    ("record", "app", "group:record"),
    ("train", "app", "group:train"),
    ("mcap", "import_app", "group:import"),
    ("mcap", "export_app", "group:export"),
    ("dataset", "app", "group:dataset"),
    ("view", "view", "command:view"),
    ("replay", "replay", "command:replay"),
    ("experiment", "experiment", "command:experiment"),
    ("experiment", "demo", "command:demo"),
]


def _mount() -> None:
    for module_name, attr, how in _COMMANDS:
        module = importlib.import_module(f"hapticlog.cli.{module_name}")
        target = getattr(module, attr)
        kind, name = how.split(":")
        if kind == "group":
            app.add_typer(target, name=name)
        else:
            app.command(name=name)(target)


_mount()


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def usage_error_line(err: UsageError) -> str:
    """`<command path>: error: <what is wrong>. See '<command path> --help'.` for a Click/Typer
    UsageError (BadParameter, MissingParameter, NoSuchOption, ...)."""
    command = err.ctx.command_path if err.ctx is not None else "hapticlog"
    message = _one_line(err.format_message()).rstrip(".")
    # Typer validates values with pydantic, whose message states the rule but not the value given.
    cause = err.__cause__
    errors = cause.errors() if cause is not None and hasattr(cause, "errors") else None
    if errors and "input" in errors[0]:
        message += f", got {_one_line(repr(errors[0]['input']))}"
    return f"{command}: error: {message}. See '{command} --help'."


def _internal_error(err: BaseException) -> NoReturn:
    """A bug: one line naming the exception and the file holding its traceback, exit 1 (with
    --debug or HAPTICLOG_DEBUG=1, the traceback itself)."""
    if _debug or os.environ.get(DEBUG_ENV, "") not in ("", "0"):
        raise err
    where = _write_traceback(err)
    kept = f"full traceback in {where}" if where else "the traceback could not be saved"
    print(
        f"hapticlog: internal error: {err.__class__.__name__}: {_one_line(err)} "
        f"({kept}; rerun with --debug to print it)",
        file=sys.stderr,
    )
    sys.exit(1)


def crash_report_dir() -> Path:
    """Where internal-error tracebacks go: $XDG_STATE_HOME/hapticlog (default ~/.local/state)."""
    state = os.environ.get("XDG_STATE_HOME") or os.path.join(os.path.expanduser("~"), ".local", "state")
    return Path(state) / "hapticlog"


def _write_traceback(err: BaseException) -> Path | None:
    import datetime
    import tempfile
    import traceback

    text = f"hapticlog {' '.join(sys.argv[1:])}\n\n" + "".join(traceback.format_exception(err))
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    for directory in (crash_report_dir(), Path(tempfile.gettempdir())):
        try:
            directory.mkdir(parents=True, exist_ok=True)
            fd, name = tempfile.mkstemp(prefix=f"crash-{stamp}-", suffix=".txt", dir=directory)
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(text)
            return Path(name)
        except OSError:
            continue
    return None


# OSErrors that say something about the user's paths or machine, not about hapticlog: each is one
# line naming the path, exit 2, with what to do. Any other OSError is an internal error.
FILE_ERRNOS = {
    errno.ENOSPC: "free some space and run the command again",
    errno.EDQUOT: "free some space (a disk quota is full) and run the command again",
    errno.EROFS: "choose a path on a writable file system",
    errno.EACCES: "choose a path you may write to",
    errno.EPERM: "choose another path",
    errno.ENAMETOOLONG: "a file name may have at most 255 bytes: choose a shorter one",
    errno.ENOTDIR: "a part of the path is a file, not a folder",
    errno.EEXIST: "it exists and is not a folder",
    errno.EISDIR: "it is a folder, not a file",
    errno.ENOENT: "no such file or folder there",
    errno.ELOOP: "too many symbolic links on the path",
    errno.EIO: "the device reported an input/output error",
}


def os_error_line(err: OSError) -> str | None:
    """`PATH: <the system's words>; <what to do>` for an OSError in FILE_ERRNOS, else None."""
    if err.errno not in FILE_ERRNOS:
        return None
    path = err.filename if err.filename is not None else "a file"
    if err.filename2 is not None:
        path = f"{path} -> {err.filename2}"
    said = err.strerror or os.strerror(err.errno)
    return _one_line(f"{path}: {said} ({errno.errorcode[err.errno]}); {FILE_ERRNOS[err.errno]}")


def main() -> None:
    """Entry point: every failure prints one line on stderr (see the module docstring)."""
    from typer._click.exceptions import NoArgsIsHelpError, UsageError  # Typer vendors Click here

    from hapticlog.errors import HapticlogError

    try:
        # Without standalone mode click returns typer.Exit's code instead of exiting with it, and
        # raises usage errors here instead of printing Click's multi-line usage block.
        code = app(standalone_mode=False)
    except NoArgsIsHelpError as err:  # `hapticlog record` alone: the help text is the answer
        err.show()
        sys.exit(2)
    except UsageError as err:
        print(usage_error_line(err), file=sys.stderr)
        sys.exit(2)
    except HapticlogError as err:
        print(f"hapticlog: error: {err}", file=sys.stderr)
        sys.exit(2)
    except (typer.Abort, KeyboardInterrupt):
        print("hapticlog: interrupted", file=sys.stderr)
        sys.exit(130)
    except OSError as err:
        line = os_error_line(err)
        if line is None or _debug or os.environ.get(DEBUG_ENV, "") not in ("", "0"):
            _internal_error(err)
        print(f"hapticlog: error: {line}", file=sys.stderr)
        sys.exit(2)
    except typer.TyperException as err:  # Click's other exceptions (e.g. FileError)
        print(f"hapticlog: error: {_one_line(err.format_message())}", file=sys.stderr)
        sys.exit(err.exit_code)
    except Exception as err:
        _internal_error(err)
    if code == 130:  # Typer turns Ctrl-C into Exit(130) itself, so the handler above never sees it
        print("hapticlog: interrupted", file=sys.stderr)
    sys.exit(code if isinstance(code, int) else 0)
