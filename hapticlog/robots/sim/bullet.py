"""PyBullet, imported without its banner: the C extension printf()s `pybullet build time: ...` when
it loads, so every simulator command printed that line before its own output (at the end of it,
when stdout is a pipe and C's stdio buffers it until exit). Import pybullet from here."""

from __future__ import annotations

import os
import sys
from types import ModuleType
from typing import cast


def _flush_c_stdio() -> None:
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # no C library to flush (not glibc/musl): nothing buffered there
        pass


def _import_quietly() -> ModuleType:
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    sys.stdout.flush()
    sys.stderr.flush()
    _flush_c_stdio()  # nobody else's buffered C output is thrown away below
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        import pybullet

        _flush_c_stdio()  # the banner, still in C's stdout buffer when stdout is not a terminal
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)
    return cast(ModuleType, pybullet)  # pybullet ships no type information


pybullet = _import_quietly()
