"""The ``mcsmatch`` command: ``main(argv) -> int``, one subcommand per job.

Each subcommand is thin: it parses arguments, calls a library function and prints. Known errors
(:class:`~mcsmatch.errors.MCSMatchError`, missing files) print one clear line and exit 1. Heavy
imports happen inside the subcommands, so ``mcsmatch --version`` is instant.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence

from .. import __version__
from ..errors import MCSMatchError

__all__ = ["main", "build_parser"]

# subcommand modules: each has register(subparsers) and run(args) -> int
_SUBCOMMANDS = ("demo", "match", "features", "evaluate", "bench", "devices", "convert", "loops",
               "recognise")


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
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    level = (logging.WARNING, logging.INFO, logging.DEBUG)[min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    run: Callable[[argparse.Namespace], int] = args.run
    try:
        return int(run(args) or 0)
    except (MCSMatchError, OSError, ValueError) as exc:
        # known errors: bad input, bad files, devices; one clear line (-vv shows the traceback)
        if args.verbose >= 2:
            raise
        print(f"mcsmatch {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"mcsmatch {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
