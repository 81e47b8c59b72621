"""``mcsmatch convert SOURCE OUT``: any scan source to a CARMEN log or a ROS bag.

The output format follows ``--to``, or OUT's name: ``*.bag`` a ROS 1 bag; ``*.log``, ``*.gz``,
``*.clf``, ``*.txt`` a CARMEN log (ODOM and ROBOTLASER1 lines, RAWLASER1 when the source has
no poses; :func:`mcsmatch.io.write_carmen`); ``*.mcap`` a ROS 2 bag directory with MCAP
storage; a name without a suffix a ROS 2 bag directory (sqlite3). Any other suffix is refused
unless ``--to`` names the format (a typo must not become a bag). OUT is never overwritten.
"""

from __future__ import annotations

import argparse
import os

from ._common import add_max_scans_argument, add_source_arguments, check_max_scans

_FORMATS = ("carmen", "ros1", "ros2", "mcap")
_CARMEN_SUFFIXES = (".log", ".gz", ".clf", ".txt")


def register(sub) -> None:
    p = sub.add_parser("convert", help="convert a scan source (ROS bag, log, sim) to CARMEN or "
                       "a bag", description=__doc__.split("\n\n")[1].replace("\n", " "))
    p.add_argument("log", metavar="SOURCE", help="what to read: a ROS bag, a CARMEN log, "
                   "'sim[:SEED]', ...")
    p.add_argument("out", metavar="OUT", help="the file (or ROS 2 bag directory) to write")
    add_source_arguments(p)
    p.add_argument("--to", choices=_FORMATS, help="output format (default: from OUT's name)")
    add_max_scans_argument(p)  # cut a long bag down
    p.set_defaults(run=run)


def output_format(out: str, to: str | None) -> str:
    """The format ``convert`` writes to ``out`` (``--to`` wins, else OUT's suffix).

    Raises
    ------
    ValueError
        OUT has a suffix that names no format and ``--to`` is not given.
    """
    if to is not None:
        return to
    name = os.path.basename(out.lower().rstrip("/"))
    if name.endswith(".bag"):
        return "ros1"
    if name.endswith(_CARMEN_SUFFIXES):
        return "carmen"
    if name.endswith(".mcap"):
        return "mcap"
    suffix = os.path.splitext(name)[1]
    if suffix:
        raise ValueError(
            f"cannot tell the output format from {out!r} ({suffix!r} names none): give --to "
            f"{{{','.join(_FORMATS)}}}, or name OUT *.bag (ROS 1), *.log/.gz/.clf/.txt "
            "(CARMEN), *.mcap (ROS 2, MCAP) or without a suffix (ROS 2 bag directory)")
    return "ros2"


def run(args: argparse.Namespace) -> int:
    from ..errors import LogFormatError
    from ..io import write_bag, write_carmen
    from ._common import load_scans_from_args

    check_max_scans(args)  # before the output is looked at
    fmt = output_format(args.out, args.to)
    if os.path.exists(args.out):
        raise LogFormatError("exists already; a bag is never overwritten" if fmt != "carmen"
                             else "exists already; convert never overwrites", path=args.out)
    scans = load_scans_from_args(args)  # no scans: refused there, said why
    if fmt == "carmen":
        n = write_carmen(args.out, scans)
    else:
        n = write_bag(scans, args.out, version=1 if fmt == "ros1" else 2,
                      storage="mcap" if fmt == "mcap" else "sqlite3")
    print(f"{args.log}: wrote {n} scans to {args.out} ({fmt})")
    return 0
