"""How a ``ros2`` command stops early: a CliError (one line on stderr, non-zero exit), or Ctrl-C.

Ctrl-C and SIGTERM only set a flag; the command's waiting loops call :func:`pause` or
:func:`check_interrupt`, which raise KeyboardInterrupt there. (An exception raised at an arbitrary
point, e.g. while rclpy's C++ code returns, comes out as a garbled TypeError.)
"""

from __future__ import annotations

import signal
import threading

_interrupted = threading.Event()


class CliError(Exception):
    """A user-facing error: bad arguments, bad YAML, unknown type or field, absent service..."""


def catch_interrupts() -> None:
    """Make SIGINT (Ctrl-C) and SIGTERM set the flag that :func:`check_interrupt` reads."""
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: _interrupted.set())


def check_interrupt() -> None:
    """Raise KeyboardInterrupt once if Ctrl-C or SIGTERM came (the next one is caught anew)."""
    if _interrupted.is_set():
        _interrupted.clear()
        raise KeyboardInterrupt


def pause(seconds: float) -> None:
    """Sleep ``seconds``, or less when interrupted (then raise KeyboardInterrupt)."""
    _interrupted.wait(max(0.0, seconds))
    check_interrupt()
