"""The ``mcsmatch`` command: ``main(argv) -> int``, one subcommand per job.

Each subcommand is thin: it parses arguments, calls a library function and prints. Known errors
(:class:`~mcsmatch.errors.MCSMatchError`, missing files) print one clear line and exit 1. Heavy
imports happen inside the subcommands, so ``mcsmatch --version`` is instant.

Exit codes: 0 success; 1 a known error (one line on stderr) or a bad option; 2 no subcommand
given (the usage is printed on stderr); 130 interrupted (Ctrl-C); 141 (128 + SIGPIPE) when the
reader of standard output went away, as in ``mcsmatch evaluate ... | head``: the command stops
quietly, as ``yes | head`` does, with no "Broken pipe" message.

Time limits: every command but ``capture`` reads the matchers' time limits on the **CPU clock**
(:func:`mcsmatch.deadline_clock` ``("cpu")``, its worker processes too), so that a run gives the
same answers on a busy machine as on a quiet one: a match cut by its limit is cut by the work it
did, not by the time it waited for a core. ``capture`` (a live laser, where a scan's time is
real time) keeps the wall clock, as the library does by default.
"""

from __future__ import annotations

import argparse
import logging
import os
import select
import sys
import warnings
from collections.abc import Callable, Sequence

from .. import __version__
from .._deadline import deadline_clock
from ..errors import MCSMatchError

__all__ = ["main", "build_parser", "EXIT_USAGE", "EXIT_BROKEN_PIPE", "WALL_CLOCK_COMMANDS"]

EXIT_USAGE = 2
"""Exit code when no subcommand is given (argparse's and most Unix tools' usage error)."""

EXIT_BROKEN_PIPE = 128 + 13
"""Exit code when standard output is a pipe whose reader has gone (128 + SIGPIPE, the status a
shell reports for a Unix tool killed by SIGPIPE)."""

#: The commands whose matchers' time limits are read on the wall clock (real time: a live laser);
#: the others use the CPU clock (the module docstring).
WALL_CLOCK_COMMANDS = frozenset({"capture"})

# subcommand modules: each has register(subparsers) and run(args) -> int
_SUBCOMMANDS = ("demo", "match", "features", "evaluate", "bench", "devices", "convert", "loops",
               "recognise", "localise", "detect")


class _Parser(argparse.ArgumentParser):
    """argparse with the package's error convention: one line on stderr, exit code 1."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(1, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="mcsmatch",
        description="Distinctive place recognition in 2D laser scans (triad and MCS matchers).",
    )
    parser.add_argument("--version", action="version", version=f"mcsmatch {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="log more (-v info, -vv debug) to stderr")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    parser.subcommands = sub  # type: ignore[attr-defined]  # _main names one in its errors
    import importlib

    for name in _SUBCOMMANDS:
        try:
            module = importlib.import_module(f"{__name__}.{name}")
        except ImportError as exc:  # a broken install: say so rather than hide the command
            print(f"mcsmatch: warning: the {name} command is unavailable ({exc})",
                  file=sys.stderr)
            continue
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``mcsmatch`` command with ``argv`` (default ``sys.argv[1:]``); return the exit code.

    A closed standard output (``mcsmatch ... | head``) ends every command the same way, here and
    not in each subcommand: no traceback, no error line, exit code :data:`EXIT_BROKEN_PIPE`.
    """
    try:
        try:
            return _main(argv)
        finally:  # also after argparse's --help/--version exit: a late EPIPE surfaces here
            sys.stdout.flush()
    except SystemExit as exc:
        # argparse's --help and --version swallow a failed write and exit 0: same code as above
        if exc.code in (0, None) and _stdout_broken():
            _silence_stdout()
            return EXIT_BROKEN_PIPE
        raise
    except BrokenPipeError:
        if not _stdout_broken():  # another pipe (a device socket): a real error, -vv shows it
            raise
        _silence_stdout()
        return EXIT_BROKEN_PIPE


def _stdout_broken() -> bool:
    """Whether standard output is a pipe or socket whose reader has gone.

    A ``BrokenPipeError`` may also come from a device connection (``socket://``) or a worker's
    pipe; only a broken standard output is the quiet ``| head`` case. ``poll`` reports POLLERR on
    the write end of a pipe without readers (Linux, macOS); where ``poll`` is missing, the error is
    taken to be standard output's, as Python's own recipe does.
    """
    try:
        fd = sys.stdout.fileno()
    except (OSError, ValueError, AttributeError):  # replaced (pytest's capture) or closed
        return False
    if not hasattr(select, "poll"):  # pragma: no cover - Windows
        return True
    try:
        poller = select.poll()
        poller.register(fd, select.POLLOUT)
        events = poller.poll(0)
    except (OSError, ValueError):
        return False
    return any(ev & (select.POLLERR | select.POLLHUP) for _, ev in events)


def _silence_stdout() -> None:
    """Point file descriptor 1 at /dev/null, so that Python's flush at exit cannot fail again
    (the recipe of the Python docs, "Note on SIGPIPE", in the ``signal`` module)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):  # stdout replaced (tests) or already closed
        pass


def _warning_line(command: str):
    """A ``warnings.showwarning`` printing each warning once, as one line on stderr: a user
    of the command line wants the message, not the library's source line that raised it."""
    seen: set[str] = set()

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        text = str(message)
        if text not in seen:
            seen.add(text)
            print(f"mcsmatch {command}: warning: {text}", file=sys.stderr, flush=True)

    return show


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args, unknown = parser.parse_known_args(argv)
    if unknown:  # name the subcommand, whose --help lists what it takes (argparse names the top)
        owner = parser.subcommands.choices.get(args.command, parser) if args.command else parser
        owner.error(f"unrecognized arguments: {' '.join(unknown)}")
    if args.command is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    level = (logging.WARNING, logging.INFO, logging.DEBUG)[min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    run: Callable[[argparse.Namespace], int] = args.run
    try:
        from ._common import check_outputs

        check_outputs(args)
        clock = "wall" if args.command in WALL_CLOCK_COMMANDS else "cpu"
        with warnings.catch_warnings(), deadline_clock(clock):
            warnings.showwarning = _warning_line(args.command)
            return int(run(args) or 0)
    except (MCSMatchError, OSError, ValueError) as exc:
        # known errors: bad input, bad files, devices; one clear line (-vv shows the traceback)
        if args.verbose >= 2 or (isinstance(exc, BrokenPipeError) and _stdout_broken()):
            raise  # a closed standard output is not the command's error: main() ends quietly
        print(f"mcsmatch {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"mcsmatch {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
