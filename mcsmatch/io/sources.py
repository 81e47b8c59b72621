"""Scan sources: one entry point, :func:`open_scans`, for every log format mcsmatch reads.

A *source* turns a string (a path, or ``scheme:rest``) into a run object with a ``.scans`` list of
:class:`~mcsmatch.scan.Scan` (the first stage of ``scan -> features -> matcher -> pose -> place
decision``). Sources register themselves with :func:`register_source`; a new format is one new
module with one decorated opener plus one import line in ``mcsmatch/io/__init__.py``.

Built-in sources (see :func:`source_formats`):

============  ==========================================  =======================================
name          chosen by                                   returns
============  ==========================================  =======================================
``carmen``    ``.log``, ``.gz``, ``.clf``; any other      :class:`~mcsmatch.io.carmen.CarmenLog`
              existing file; ``carmen:PATH``
``rosbag``    ``.bag`` (ROS 1), ``.db3``, ``.mcap``       :class:`~mcsmatch.io.rosbag.BagLog`
              files, a ROS 2 bag directory
              (``metadata.yaml``); ``rosbag:PATH``
``victoria``  a directory holding                         ``VictoriaPark``
              ``victoria_park_ascii.zip``; ``victoria:``  (:mod:`mcsmatch.io.victoria_park`)
``sim``       ``sim`` or ``sim:SEED``                     ``SimulatedRun`` (mcsmatch.simulator)
============  ==========================================  =======================================

Dispatch, in order: a registered ``scheme:`` prefix (unless the whole string names an existing
file); an existing directory claimed by a source's ``detect`` function; the longest registered
suffix (case-insensitive); the fallback source (CARMEN) for any other existing file. A missing
path raises :class:`FileNotFoundError` ("no such log file").

Options common to every source, handled here: ``truth=PATH`` replaces every scan's ground truth by
the pose of a TUM trajectory file (:mod:`mcsmatch.io.trajectory`) at the scan's timestamp;
``truth="none"`` drops it (a raw log, whose own poses are its odometry).
Everything else goes to the source's opener; an option it does not take is a
:class:`SourceError` naming the options it does take, except the hints ``progress`` and
``on_error``, dropped by sources that cannot report progress or have no lines to skip.
"""

from __future__ import annotations

import dataclasses
import inspect
import logging
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import MCSMatchError

__all__ = [
    "SourceError",
    "ScanSource",
    "SOURCES",
    "register_source",
    "open_scans",
    "resolve_source",
    "source_formats",
    "ProgressCallback",
]

logger = logging.getLogger(__name__)

#: ``progress(done, total)``: work units done so far out of ``total`` (bytes for files, messages
#: for bags). Called from the reading loop at most every few thousand lines; never prints.
ProgressCallback = Callable[[int, int], None]


class SourceError(MCSMatchError, ValueError):
    """A source string or option that no registered source can open (the message says why)."""


@dataclass(frozen=True)
class ScanSource:
    """One registered scan source.

    Attributes
    ----------
    name : str
        Registry key (``"carmen"``, ``"rosbag"`` ...).
    opener : callable
        ``opener(target, **options) -> run`` where ``run.scans`` is a list of Scan.
    schemes : tuple of str
        ``scheme:target`` prefixes (``"sim"`` also matches the bare word ``sim``).
    suffixes : tuple of str
        Lower-case file suffixes (``".log.gz"``), matched longest first.
    detect : callable or None
        ``detect(path) -> bool`` for existing paths (directories, mostly).
    fallback : bool
        Opens any existing file no other source claims (CARMEN).
    description : str
        One line for ``--help`` and the README.
    """

    name: str
    opener: Callable[..., Any]
    schemes: tuple[str, ...] = ()
    suffixes: tuple[str, ...] = ()
    detect: Callable[[Path], bool] | None = None
    fallback: bool = False
    description: str = ""


#: The registry: name -> :class:`ScanSource`, in registration order.
SOURCES: dict[str, ScanSource] = {}


def register_source(name: str, *, schemes: tuple[str, ...] = (), suffixes: tuple[str, ...] = (),
                    detect: Callable[[Path], bool] | None = None, fallback: bool = False,
                    description: str = "") -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorator registering ``opener(target, **options)`` as the scan source ``name``.

    Re-registering a name replaces it (so a module can be reloaded). The opener's keyword
    parameters are the options :func:`open_scans` accepts for it.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> @register_source("empty-doc", schemes=("empty-doc",))
    ... def _open_empty(target, **options):
    ...     return SimpleNamespace(scans=[])
    >>> open_scans("empty-doc:").scans
    []
    >>> del SOURCES["empty-doc"]
    """
    if not name or not isinstance(name, str):
        raise ValueError(f"a source needs a non-empty name, got {name!r}")

    def decorate(opener: Callable[..., Any]) -> Callable[..., Any]:
        SOURCES[name] = ScanSource(
            name=name, opener=opener, schemes=tuple(schemes),
            suffixes=tuple(s.lower() for s in suffixes), detect=detect, fallback=fallback,
            description=description or (opener.__doc__ or "").strip().split("\n")[0])
        return opener

    return decorate


def source_formats() -> list[tuple[str, str]]:
    """``(name, description)`` of every registered source, in registration order."""
    return [(s.name, s.description) for s in SOURCES.values()]


def resolve_source(source: str | os.PathLike) -> tuple[ScanSource, str]:
    """Which registered source opens ``source``, and the target string handed to its opener.

    Raises
    ------
    FileNotFoundError
        ``source`` is neither a registered ``scheme:`` nor an existing path.
    SourceError
        An existing path that no source claims (only when no fallback source is registered).
    """
    text = os.fspath(source)
    if not isinstance(text, str):
        raise SourceError(f"a scan source is a path or 'scheme:...' string, got {source!r}")
    path = Path(text)
    exists = path.exists()
    if not (exists and path.is_file()):
        head, sep, rest = text.partition(":")
        for spec in SOURCES.values():
            if head in spec.schemes and (sep or not exists):
                return spec, rest
    if not exists:
        raise FileNotFoundError(f"no such log file: {text}")
    for spec in SOURCES.values():
        if spec.detect is not None and spec.detect(path):
            return spec, text
    name = path.name.lower()
    by_suffix = sorted(((suf, spec) for spec in SOURCES.values() for suf in spec.suffixes),
                       key=lambda item: -len(item[0]))
    if path.is_file():
        for suf, spec in by_suffix:
            if name.endswith(suf):
                return spec, text
        for spec in SOURCES.values():
            if spec.fallback:
                return spec, text
    known = ", ".join(f"{s.name} ({' '.join(s.suffixes) or 'scheme ' + ' '.join(s.schemes)})"
                      for s in SOURCES.values())
    what = "directory" if path.is_dir() else "file"
    raise SourceError(f"{text}: no scan source reads this {what} (known: {known})")


#: Options dropped, not refused, by a source that does not take them.
_HINTS = ("progress", "on_error")


def _accepted(opener: Callable[..., Any]) -> tuple[set[str], bool]:
    params = inspect.signature(opener).parameters.values()
    names = {p.name for p in params if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)}
    return names - {"target"}, any(p.kind is p.VAR_KEYWORD for p in params)


def open_scans(source: str | os.PathLike, **options: Any) -> Any:
    """Open any registered scan source: a run object whose ``.scans`` is a list of Scan.

    Parameters
    ----------
    source : str or os.PathLike
        A path (dispatched by suffix or content, see the module notes) or ``scheme:target``
        (``sim``, ``sim:3``, ``carmen:run.txt``, ``rosbag:run.bag``, ``victoria:DIR``).
    **options
        ``truth=PATH``: ground truth from a TUM trajectory file (any source; a ROS bag also
        takes ``truth=/topic``); ``truth="none"``: no ground truth (every ``true_pose``
        None). ``progress=callable(done, total)``: progress of the load (a hint). Anything
        else goes to the source's opener (e.g. ``on_error="warn"``, ``topic=``).

    Returns
    -------
    object
        What the source's reader returns (CarmenLog, BagLog, VictoriaPark, SimulatedRun): it
        has ``.scans``, a list of :class:`~mcsmatch.scan.Scan` in time order.

    Raises
    ------
    FileNotFoundError
        No such file, and no scheme matched.
    SourceError
        No source claims the path, or an option the source does not take.
    LogFormatError
        The file is not a readable log of its format.

    Notes
    -----
    Dispatch is O(number of registered sources); the cost is the reader's.

    Examples
    --------
    >>> run = open_scans("sim:1", max_scans=3)
    >>> len(run.scans), run.scans[0].true_pose is not None
    (3, True)
    """
    spec, target = resolve_source(source)
    options = {k: v for k, v in options.items() if v is not None}
    truth = options.pop("truth", None)
    accepted, var_kw = _accepted(spec.opener)
    no_truth = truth == "none" and "truth" not in accepted and not Path("none").is_file()
    if no_truth:
        truth = None
        if "ground_truth" in accepted:  # a CARMEN log: do not read its poses as truth at all
            options.setdefault("ground_truth", "none")
    if truth is not None and "truth" in accepted and not Path(os.fspath(truth)).is_file():
        options["truth"] = truth  # a topic name or "none": the source's own business (bags)
        truth = None
    for hint in _HINTS:  # options a source without the notion may ignore
        if hint in options and not var_kw and hint not in accepted:
            del options[hint]
    unknown = sorted(set(options) - accepted) if not var_kw else []
    if unknown:
        takes = ", ".join(sorted(accepted - set(_HINTS))) or "no options"
        raise SourceError(f"the {spec.name} source does not take option(s) {', '.join(unknown)} "
                          f"(it takes: {takes})")
    run = spec.opener(target, **options)
    if truth is not None:
        from .trajectory import apply_truth

        run = _with_scans(run, apply_truth(run.scans, truth))
    if no_truth:
        from .trajectory import without_truth

        run = _with_scans(run, without_truth(run.scans))
    logger.debug("%s: %d scans from the %s source", source, len(run.scans), spec.name)
    return run


def _with_scans(run: Any, scans: list) -> Any:
    if dataclasses.is_dataclass(run) and not isinstance(run, type):
        return dataclasses.replace(run, scans=scans)
    run.scans = scans
    return run


# ----------------------------------------------------------------------------------------------
# the simulator and Victoria Park (the CARMEN and ROS bag sources live in their own modules)
# ----------------------------------------------------------------------------------------------
@register_source("sim", schemes=("sim",),
                 description="simulated corridor run: 'sim' or 'sim:SEED' (mcsmatch.simulator)")
def open_sim(target: str, *, max_scans: int | None = None) -> Any:
    """The simulated corridor (two laps, 701 scans) with seed ``target`` (default 0)."""
    from ..simulator import simulate_run

    text = target or "0"
    if not text.isdigit():
        raise SourceError(f"sim:{target}: sim:SEED needs a non-negative integer seed")
    if max_scans is not None and (not isinstance(max_scans, int) or max_scans < 1):
        raise SourceError(f"max_scans must be a positive int, got {max_scans!r}")
    return simulate_run(seed=int(text), n_scans=max_scans)


def _is_victoria_park(path: Path) -> bool:
    return path.is_dir() and (path / "victoria_park_ascii.zip").is_file()


@register_source("victoria", schemes=("victoria",), detect=_is_victoria_park,
                 description="ACFR Victoria Park: the directory holding victoria_park_ascii.zip")
def open_victoria_park(target: str, *, max_scans: int | None = None, start: int = 0) -> Any:
    """The Victoria Park run read from its directory (scans with dead-reckoning odometry)."""
    from .victoria_park import read_victoria_park

    return read_victoria_park(target, max_scans=max_scans, start=start)
