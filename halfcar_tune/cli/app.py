"""The ``halfcar-tune`` command: the top parser built from the command modules, :func:`main`
and :func:`console`.

Each command lives in its own module of :mod:`halfcar_tune.cli` with a ``register``
function; nothing here imports cvxpy, matplotlib, numba, Optuna or pandas: a command
imports what it needs when it runs.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

from halfcar_tune.cli import (
    baseline,
    controller,
    evaluate,
    run,
    scenarios,
    studies,
    verify,
    yardsticks,
)
from halfcar_tune.cli._options import PROG, Commands, Parser
from halfcar_tune.errors import HalfcarError

__all__ = ["COMMANDS", "SIGPIPE_STATUS", "build_parser", "console", "main"]

COMMANDS: tuple[Callable[[Commands], None], ...] = (
    evaluate.register,
    controller.register,
    verify.register,
    baseline.register,
    run.register,
    studies.register_report,
    studies.register_dashboard,
    yardsticks.register_crosscheck,
    yardsticks.register_bound,
    yardsticks.register_direct,
    studies.register_export,
    scenarios.register,
)
"""The register functions of the commands, in the order ``--help`` lists them."""


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``halfcar-tune``, every command of :data:`COMMANDS` added to it."""
    from halfcar_tune import __version__

    parser = Parser(prog=PROG, description="Automated LQR design search for a half-car "
                    "active suspension with passenger seats.")
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}",
                        help="print the version and exit")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser,
                                metavar="COMMAND", help="one of the commands below")
    commands = Commands.of(sub)
    for register in COMMANDS:
        register(commands)
    return parser


SIGPIPE_STATUS = 141
"""Exit status when the reader of standard output has gone (``halfcar-tune evaluate | head
-1``): 128 + SIGPIPE, what a shell reports for a tool the signal ends."""


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit status.

    A closed standard output (the reader of a pipe exited) ends the command quietly with
    status :data:`SIGPIPE_STATUS`: standard output is pointed at ``os.devnull`` so that the
    interpreter's last flush does not fail again (the idiom of the Python documentation,
    "Note on SIGPIPE" in :mod:`signal`).
    """
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        previous = _terminate_as_interrupt()
        try:
            status = int(args.func(args))
        except HalfcarError as exc:
            msg = " ".join(str(exc).split())
            sys.stderr.write(f"{PROG}: error: {msg}\n")
            status = 2
        except Terminated:
            sys.stderr.write(f"{PROG}: stopped by SIGTERM\n")
            status = 130
        except KeyboardInterrupt:
            sys.stderr.write(f"{PROG}: interrupted\n")
            status = 130
        finally:
            _restore_sigterm(previous)
        sys.stdout.flush()  # here, so that a closed pipe is met inside the handler below
        return status
    except BrokenPipeError:
        _detach_stdout()
        return SIGPIPE_STATUS


class Terminated(KeyboardInterrupt):
    """SIGTERM outside the search (whose own handler stops its workers): raised in the main
    thread so that the command ends as after Ctrl-C, status 130 and one line, instead of
    being killed silently (status 143)."""


def _raise_terminated(signum: int, frame: Any) -> None:
    raise Terminated


def _terminate_as_interrupt() -> Any:
    """Make SIGTERM raise :class:`Terminated` (main thread only); the previous handler."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, _raise_terminated)


def _restore_sigterm(previous: Any) -> None:
    import signal

    if previous is not None:
        signal.signal(signal.SIGTERM, previous)


def _detach_stdout() -> None:
    """Point file descriptor 1 at ``os.devnull`` (the pipe's reader has gone)."""
    import os

    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # replaced by a non-file (tests' capture)
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, fd)
    os.close(devnull)


def console() -> NoReturn:
    """The ``halfcar-tune`` command: :func:`main`, then exit with its status.

    Before the interpreter exits, every object is moved to the collector's permanent
    generation (:func:`gc.freeze`): its final collections then skip the some 10^6 objects of
    Optuna, SQLAlchemy, pandas and scipy, which took 0.2 s of every command (a third of the
    start-up of ``run``), while the exit still runs every handler and closes every file.
    """
    import gc

    status = main()
    gc.freeze()
    raise SystemExit(status)

