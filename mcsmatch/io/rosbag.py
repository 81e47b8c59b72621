"""ROS 1 bags, ROS 2 bags (sqlite3 or MCAP storage) and MCAP files: read and write laser scans.

Read and written through the pure-Python `rosbags` package, so no ROS installation is needed.
:func:`read_bag` turns ``sensor_msgs/LaserScan`` messages into :class:`~mcsmatch.scan.Scan`
objects with their odometry (``nav_msgs/Odometry`` or ``tf``) and, when the bag has one, ground
truth (a second odometry topic); :func:`write_bag` writes scans back as such messages, so a CARMEN
log or a simulated run becomes a bag (``mcsmatch convert`` does the opposite).

Message layout (what :func:`write_bag` writes, and what :func:`read_bag` reads by default)
------------------------------------------------------------------------------------------
=================  ==========================  ================================================
topic              type                        content, per scan, stamped with the scan's time
=================  ==========================  ================================================
``/scan``          ``sensor_msgs/LaserScan``   ``frame_id`` ``laser``; ``angle_min``,
                                               ``angle_increment``, ``angle_max`` of the beams;
                                               ``range_min`` / ``range_max`` the scan's
                                               ``min_range`` / ``max_range``; ``ranges`` the raw
                                               readings (no-return readings keep their code,
                                               which is ``>= range_max``, as REP 117 allows)
``/odom``          ``nav_msgs/Odometry``       ``odom`` -> ``base_link``: the scan's odometry;
                                               NaN pose when it has none ("unknown")
``/ground_truth``  ``nav_msgs/Odometry``       ``map`` -> ``base_link``: the scan's true pose
                                               (NaN when unknown); only when some scan has one
``/tf``            ``tf2_msgs/TFMessage``      ``odom`` -> ``base_link`` (with ``tf=True``)
=================  ==========================  ================================================

Headers carry the scan's timestamp; the bag's record time is the same, except that it is made
strictly increasing (1 ns after the previous scan's) where the scans' stamps go backwards or
repeat (the Intel log's do, 8 times; Belgioioso's are constant), so the bag keeps the scans'
order and a reader that sorts by bag time gets it too.

Conventions of the reader
-------------------------
* **Which laser.** The one ``LaserScan`` topic of the bag, or ``topic=``; a bag with several and
  no ``topic`` is an error listing them.
* **Odometry** (``odom=``): a ``nav_msgs/Odometry`` topic name, ``"tf"`` (the ``odom`` ->
  ``base_link`` transform of ``/tf``; ``"tf:PARENT:CHILD"`` for other frames), or ``"none"``.
  Default: the bag's only Odometry topic that is not the ground truth (``/odom`` when there are
  several), else ``tf`` when the bag has ``/tf`` messages, else no odometry. The pose at a scan
  is taken as in :func:`~mcsmatch.io.trajectory.poses_at` (exact stamp, else interpolated
  across at most ``max_gap`` seconds); when the topic has exactly one message per scan with the
  scans' own stamps, message k goes with scan k (so logs with constant stamps survive a round
  trip).
* **Ground truth** (``truth=``): an Odometry, ``PoseStamped`` or ``PoseWithCovarianceStamped``
  topic; default: an Odometry topic whose last name part is ``ground_truth``, ``groundtruth``,
  ``truth`` or ``gt``, else none. (A TUM file is handled by
  :func:`~mcsmatch.io.sources.open_scans` for every source.)
* **Numbers.** A bag stores ranges and angles as float32. They are widened to float64 through the
  simplest value that float32 holds: ranges through their shortest decimal (what ``ros2 topic
  echo`` prints: 1.234, not 1.2339999675750732), beam angles through the simplest rational
  multiple of pi within the float32's rounding interval (-pi/2 and pi/180 come back exactly),
  else their shortest decimal. So a CARMEN log (millimetre ranges, beams at multiples of pi/180)
  reads back from a bag bit for bit; other data reads within float32 precision. Headings go
  through :func:`~mcsmatch.io.trajectory.quaternion_from_yaw` (lossless); stamps through integer
  nanoseconds (lossless to 1 ns).
* **Maximum range** is each message's ``range_max`` (issue 12.1: declared, never inferred from
  the data); readings at or above it are no-returns, counted in :attr:`BagLog.n_no_return`.
* **Errors.** A bag that cannot be opened, or a topic that is missing or of the wrong type, raises
  :class:`~mcsmatch.errors.LogFormatError` naming the bag and the topics it has. A message that
  makes no valid scan (non-positive ``angle_increment``, negative range, bad ``range_max``)
  raises with ``on_error="raise"``; with ``"warn"`` it is skipped, listed in
  :attr:`BagLog.skipped` and counted in one ``UserWarning``.
"""

from __future__ import annotations

import functools
import logging
import math
import os
import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import LogFormatError, ScanError
from ..geometry import Pose2D
from ..scan import Scan
from .sources import ProgressCallback, register_source
from .trajectory import (
    MAX_GAP,
    ns_to_stamp,
    poses_at,
    quaternion_from_yaw,
    stamp_to_ns,
    yaw_from_quaternion,
)

__all__ = ["BagLog", "read_bag", "write_bag", "widen_float32", "widen_angle", "BAG_SUFFIXES"]

logger = logging.getLogger(__name__)

LASER_TYPE = "sensor_msgs/msg/LaserScan"
ODOM_TYPE = "nav_msgs/msg/Odometry"
TF_TYPE = "tf2_msgs/msg/TFMessage"
POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped")
#: Last topic-name parts taken as ground truth by default.
TRUTH_NAMES = ("ground_truth", "groundtruth", "truth", "gt")
#: File suffixes read as bags (ROS 1 ``.bag``, ROS 2 storage files); a ROS 2 bag directory too.
BAG_SUFFIXES = (".bag", ".db3", ".mcap")
_MAX_DENOMINATOR = 10_000  # simplest multiple p/q of pi, q up to this (Hokuyo: pi/512)
_PROGRESS_EVERY = 256  # messages between progress calls


@dataclass(frozen=True, eq=False)
class BagLog:
    """The scans read from one bag, and where their poses came from.

    Attributes
    ----------
    path : str
        The bag (file or ROS 2 directory).
    scans : list of Scan
        In message order, ``scans[k].index == k``.
    topic : str
        The LaserScan topic read.
    odometry : str or None
        The odometry source used: a topic, ``"tf:PARENT:CHILD"``, or None.
    truth : str or None
        The ground-truth topic used, or None.
    topics : dict of str to str
        Every topic of the bag and its message type.
    skipped : list of (int, str)
        ``(message number, reason)`` of the LaserScan messages skipped with ``on_error="warn"``.
    n_no_return : int
        Readings at or above their message's ``range_max`` (no-returns), over all scans.
    """

    path: str
    scans: list[Scan]
    topic: str
    odometry: str | None = None
    truth: str | None = None
    topics: dict[str, str] = field(default_factory=dict)
    skipped: list[tuple[int, str]] = field(default_factory=list)
    n_no_return: int = 0

    def __len__(self) -> int:
        return len(self.scans)

    def __iter__(self):
        return iter(self.scans)

    def __getitem__(self, k: int) -> Scan:
        return self.scans[k]

    def __repr__(self) -> str:
        return (f"BagLog(path={self.path!r}, scans={len(self.scans)}, topic={self.topic!r}, "
                f"odometry={self.odometry!r}, truth={self.truth!r}, skipped={len(self.skipped)})")


# ----------------------------------------------------------------------------------------------
# float32 -> float64 without invented digits
# ----------------------------------------------------------------------------------------------
def widen_float32(values: Any) -> NDArray[np.float64]:
    """float32 values to the float64 of their shortest decimal (at most 9 decimals).

    ``widen_float32(np.float32(1.234)) == 1.234``; non-finite values pass through; a value that
    needs more than 9 decimals keeps its exact float32 value. Vectorised, O(10 n).

    >>> widen_float32(np.array([1.234, 81.83], dtype=np.float32)).tolist()
    [1.234, 81.83]
    """
    given = np.asarray(values, dtype=np.float32)
    x32 = given.reshape(-1)
    x = x32.astype(np.float64)
    out = x.copy()
    todo = np.isfinite(x) & (np.abs(x) < 1e7)
    for k in range(10):
        if not todo.any():
            break
        scale = 10.0 ** k
        cand = np.rint(x[todo] * scale) / scale  # integer / 10^k: correctly rounded
        ok = cand.astype(np.float32) == x32[todo]
        idx = np.flatnonzero(todo)[ok]
        out[idx] = cand[ok]
        todo[idx] = False
    return out.reshape(given.shape)


def widen_angle(value: float) -> float:
    """A float32 angle to float64: the simplest ``pi * p / q`` (q <= 10,000) it can be, else its
    shortest decimal.

    The simplest fraction of the float32's rounding interval (continued fractions), so
    ``widen_angle(np.float32(-math.pi / 2)) == -math.pi / 2`` and
    ``widen_angle(np.float32(math.pi / 180)) == math.pi / 180``. O(log q).
    """
    x32 = np.float32(value)
    if not np.isfinite(x32):
        return float(x32)
    if x32 == 0:
        return 0.0
    lo = float(np.nextafter(x32, np.float32(-np.inf)))
    hi = float(np.nextafter(x32, np.float32(np.inf)))
    x = float(x32)
    a, b = (x + lo) / 2.0 / math.pi, (x + hi) / 2.0 / math.pi
    frac = _simplest_between(Fraction(a), Fraction(b))
    if frac is not None and frac.denominator <= _MAX_DENOMINATOR:
        v = math.pi * frac.numerator / frac.denominator
        if np.float32(v) == x32:
            return v
    return float(widen_float32(x32))


def _simplest_between(a: Fraction, b: Fraction, depth: int = 0) -> Fraction | None:
    """The fraction with the smallest denominator in the closed interval [a, b] (continued
    fractions; None past 64 terms)."""
    if a > b:
        a, b = b, a
    if a <= 0 <= b:
        return Fraction(0)
    if b < 0:
        r = _simplest_between(-b, -a, depth)
        return None if r is None else -r
    fl = math.floor(a)
    if fl == a or fl + 1 <= b:
        return Fraction(fl if fl == a else fl + 1)
    if depth > 64:
        return None
    r = _simplest_between(1 / (b - fl), 1 / (a - fl), depth + 1)
    return None if r is None else fl + 1 / r


# ----------------------------------------------------------------------------------------------
# reading
# ----------------------------------------------------------------------------------------------
def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 10**9 + int(header.stamp.nanosec)


def _pose_of(msg: Any) -> tuple[float, float, float]:
    pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose
    p, q = pose.position, pose.orientation
    vals = (float(p.x), float(p.y), float(q.x), float(q.y), float(q.z), float(q.w))
    if not all(math.isfinite(v) for v in vals):
        return (math.nan, math.nan, math.nan)
    return (vals[0], vals[1], yaw_from_quaternion(*vals[2:]))


def _open_reader(path: Path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except FileNotFoundError as exc:
        raise LogFormatError(f"cannot open bag ({exc})", path=str(path)) from exc
    except Exception as exc:  # rosbags raises its own reader errors, and struct/yaml errors
        raise LogFormatError(f"not a readable ROS bag ({type(exc).__name__}: {exc})",
                             path=str(path)) from exc
    return reader


def _pick_laser_topic(topics: dict[str, str], topic: str | None, counts: dict[str, int],
                      name: str) -> str:
    lasers = sorted(t for t, ty in topics.items() if ty == LASER_TYPE)
    listing = ", ".join(f"{t} ({counts.get(t, 0)} messages)" for t in lasers)
    if topic is not None:
        if topic not in topics:
            raise LogFormatError(f"no topic {topic!r}; LaserScan topics: {listing or 'none'}",
                                 path=name)
        if topics[topic] != LASER_TYPE:
            raise LogFormatError(f"topic {topic!r} is {topics[topic]}, not sensor_msgs/LaserScan"
                                 f"; LaserScan topics: {listing or 'none'}", path=name)
        return topic
    if not lasers:
        others = ", ".join(f"{t} ({ty})" for t, ty in sorted(topics.items())) or "none"
        raise LogFormatError(f"the bag has no sensor_msgs/LaserScan topic (topics: {others})",
                             path=name)
    if len(lasers) > 1:
        raise LogFormatError(f"the bag has {len(lasers)} LaserScan topics: {listing}; choose one "
                             "with topic= (--topic)", path=name)
    return lasers[0]


def _is_truth_name(topic: str) -> bool:
    return topic.rstrip("/").rsplit("/", 1)[-1].lower() in TRUTH_NAMES


def _pick_truth(topics: dict[str, str], truth: str | None, name: str) -> str | None:
    if truth is not None:
        if truth == "none":
            return None
        if topics.get(truth) not in (ODOM_TYPE, *POSE_TYPES):
            kinds = ", ".join(t for t, ty in sorted(topics.items())
                              if ty in (ODOM_TYPE, *POSE_TYPES)) or "none"
            raise LogFormatError(f"truth topic {truth!r} is not an Odometry or pose topic of the "
                                 f"bag (pose topics: {kinds})", path=name)
        return truth
    named = sorted(t for t, ty in topics.items() if ty == ODOM_TYPE and _is_truth_name(t))
    return named[0] if named else None


def _pick_odometry(topics: dict[str, str], odom: str | None, truth: str | None,
                   has_tf: bool, name: str) -> str | None:
    odoms = sorted(t for t, ty in topics.items() if ty == ODOM_TYPE and t != truth
                   and not (odom is None and _is_truth_name(t)))
    if odom is not None:
        if odom == "none":
            return None
        if odom == "tf" or odom.startswith("tf:"):
            if not has_tf:
                raise LogFormatError("odometry from tf asked for, but the bag has no /tf "
                                     "messages", path=name)
            return odom
        if topics.get(odom) != ODOM_TYPE:
            raise LogFormatError(f"odometry topic {odom!r} is not a nav_msgs/Odometry topic of "
                                 f"the bag (Odometry topics: {', '.join(odoms) or 'none'})",
                                 path=name)
        return odom
    if len(odoms) == 1:
        return odoms[0]
    if len(odoms) > 1:
        if "/odom" in odoms:
            return "/odom"
        raise LogFormatError(f"the bag has {len(odoms)} Odometry topics: {', '.join(odoms)}; "
                             "choose one with odom= (--odom)", path=name)
    return "tf" if has_tf else None


def _tf_series(messages: list[tuple[int, Any]], spec: str, name: str
               ) -> tuple[list[int], list[tuple[float, float, float]], str]:
    parts = spec.split(":")
    wanted = (parts[1], parts[2]) if len(parts) == 3 else None
    pairs: dict[tuple[str, str], list[tuple[int, tuple[float, float, float]]]] = {}
    for _, msg in messages:
        for tr in msg.transforms:
            key = (tr.header.frame_id.lstrip("/"), tr.child_frame_id.lstrip("/"))
            t, q = tr.transform.translation, tr.transform.rotation
            pairs.setdefault(key, []).append(
                (_stamp_ns(tr.header),
                 (float(t.x), float(t.y), yaw_from_quaternion(q.x, q.y, q.z, q.w))))
    if wanted is None:
        for guess in (("odom", "base_link"), ("odom", "base_footprint")):
            if guess in pairs:
                wanted = guess
                break
        else:
            if len(pairs) == 1:
                wanted = next(iter(pairs))
    if wanted is None or wanted not in pairs:
        have = ", ".join(f"{a}->{b}" for a, b in sorted(pairs)) or "none"
        raise LogFormatError(f"no tf transform {spec!r} (odom->base_link by default; the bag "
                             f"has: {have}); give odom='tf:PARENT:CHILD'", path=name)
    series = sorted(pairs[wanted], key=lambda item: item[0])
    return [s for s, _ in series], [p for _, p in series], f"tf:{wanted[0]}:{wanted[1]}"


def _pose_list(stamps: list[int], poses: list[tuple[float, float, float]],
               scan_stamps: list[int], max_gap: float) -> list[Pose2D | None]:
    if stamps == scan_stamps:  # one message per scan, in order: pair them one to one
        return [Pose2D(*p) if all(math.isfinite(v) for v in p) else None for p in poses]
    if not stamps:
        return [None] * len(scan_stamps)
    order = sorted(range(len(stamps)), key=stamps.__getitem__)
    times = np.array([ns_to_stamp(stamps[i]) for i in order])
    arr = np.array([poses[i] for i in order], dtype=np.float64)
    return poses_at(times, arr, [ns_to_stamp(s) for s in scan_stamps], max_gap=max_gap)


def read_bag(
    path: str | os.PathLike,
    *,
    topic: str | None = None,
    odom: str | None = None,
    truth: str | None = None,
    on_error: str = "raise",
    max_scans: int | None = None,
    max_gap: float = MAX_GAP,
    progress: ProgressCallback | None = None,
) -> BagLog:
    """Read the laser scans of a ROS 1 bag, a ROS 2 bag (directory, ``.db3``) or an MCAP file.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.bag`` file, a ROS 2 bag directory, or one ``.db3`` / ``.mcap`` storage file.
    topic : str, optional
        The ``sensor_msgs/LaserScan`` topic (needed when the bag has several).
    odom : str, optional
        Odometry: an Odometry topic, ``"tf"``, ``"tf:PARENT:CHILD"`` or ``"none"`` (default: see
        the module notes).
    truth : str, optional
        Ground truth: an Odometry or pose topic, or ``"none"`` (default: a topic named like
        ``/ground_truth``).
    on_error : {"raise", "warn"}
        What a LaserScan message that makes no valid scan does.
    max_scans : int, optional
        Keep the first this many scans.
    max_gap : float
        Seconds across which odometry and truth poses are interpolated (default 0.5).
    progress : callable, optional
        ``progress(messages done, messages in the bag)``.

    Returns
    -------
    BagLog
        Scans with ``ranges`` ``(n,)`` metres, ``angles`` ``(n,)`` radians, ``timestamp`` the
        header stamp (s), ``odometry`` and ``true_pose`` as found, ``max_range`` the message's
        ``range_max``.

    Raises
    ------
    LogFormatError
        Not a readable bag, a missing or ambiguous topic, or (``on_error="raise"``) a bad message.

    Notes
    -----
    One pass over the messages of the chosen topics, O(messages + beams). The 910-scan Intel log
    as a bag (laser, odometry, truth: 2,730 messages) reads in 0.2 s of CPU time, ROS 1 and
    ROS 2 MCAP alike, as fast as the CARMEN log itself (``time.process_time`` over
    ``read_bag``, best of 3).
    """
    if on_error not in ("raise", "warn"):
        raise ValueError(f"on_error must be 'raise' or 'warn', got {on_error!r}")
    if max_scans is not None and (not isinstance(max_scans, int) or max_scans < 0):
        raise ValueError(f"max_scans must be a non-negative int or None, got {max_scans!r}")
    p = Path(path)
    name = str(p)
    reader = _open_reader(p)
    try:
        topics = {t: (info.msgtype or "?") for t, info in reader.topics.items()}
        counts = {t: info.msgcount for t, info in reader.topics.items()}
        laser_topic = _pick_laser_topic(topics, topic, counts, name)
        truth_topic = _pick_truth(topics, truth, name)
        tf_topics = [t for t, ty in topics.items() if ty == TF_TYPE and t in ("/tf", "tf")]
        odom_source = _pick_odometry(topics, odom, truth_topic, bool(tf_topics), name)
        wanted = {laser_topic}
        if truth_topic:
            wanted.add(truth_topic)
        if odom_source and odom_source.startswith("tf"):
            wanted.update(tf_topics)
        elif odom_source:
            wanted.add(odom_source)
        conns = [c for c in reader.connections if c.topic in wanted]
        total = sum(counts.get(t, 0) for t in wanted)
        lasers: list[tuple[int, Any]] = []
        other: dict[str, list[tuple[int, Any]]] = {t: [] for t in wanted if t != laser_topic}
        for k, (conn, t_ns, raw) in enumerate(reader.messages(connections=conns), start=1):
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as exc:
                raise LogFormatError(f"message {k} on {conn.topic} cannot be decoded ({exc})",
                                     path=name) from exc
            if conn.topic == laser_topic:
                lasers.append((len(lasers) + 1, msg))
            else:
                other[conn.topic].append((t_ns, msg))
            if progress is not None and k % _PROGRESS_EVERY == 0:
                progress(k, total)
        if progress is not None:
            progress(total, total)
    finally:
        reader.close()
    return _build(name, lasers, other, laser_topic, odom_source, truth_topic, topics,
                  on_error=on_error, max_scans=max_scans, max_gap=max_gap)


@functools.lru_cache(maxsize=4096)
def _widen_scalar(value: float) -> float:
    return float(widen_float32(np.float32(value)))


@functools.lru_cache(maxsize=4096)
def _widen_angle_cached(value: float) -> float:
    return widen_angle(value)


def _scan_from(msg: Any, ranges: NDArray[np.float64]) -> tuple[Scan, int]:
    """A scan (no poses yet) from a LaserScan message and its widened ranges."""
    n = ranges.size
    inc = float(msg.angle_increment)
    if n > 1 and not (math.isfinite(inc) and inc > 0):
        raise ScanError(f"angle_increment must be positive, got {inc}")
    rmax = _widen_scalar(float(msg.range_max))
    rmin = _widen_scalar(float(msg.range_min))
    if not (math.isfinite(rmax) and rmax > 0):
        raise ScanError(f"range_max must be finite and positive, got {rmax}")
    if not (math.isfinite(rmin) and 0 <= rmin < rmax):
        rmin = 0.0
    start = _widen_angle_cached(float(msg.angle_min))
    step = _widen_angle_cached(inc) if n > 1 else 0.0
    angles = start + step * np.arange(n)
    scan = Scan(ranges=ranges, angles=angles, timestamp=ns_to_stamp(_stamp_ns(msg.header)),
                max_range=float(rmax), min_range=float(rmin))
    return scan, int(np.count_nonzero(scan.no_return_mask))


def _build(name: str, lasers: list[tuple[int, Any]], other: dict[str, list[tuple[int, Any]]],
           laser_topic: str, odom_source: str | None, truth_topic: str | None,
           topics: dict[str, str], *, on_error: str, max_scans: int | None,
           max_gap: float) -> BagLog:
    skipped: list[tuple[int, str]] = []
    base: list[Scan] = []
    n_no_return = 0
    if max_scans is not None:
        lasers = lasers[:max_scans + 64]  # a few spare in case some are skipped
    raw = [np.asarray(m.ranges, dtype=np.float32).reshape(-1) for _, m in lasers]
    wide = np.split(widen_float32(np.concatenate(raw)) if raw else np.zeros(0),
                    np.cumsum([r.size for r in raw])[:-1]) if raw else []
    for (k, msg), ranges in zip(lasers, wide, strict=True):
        if max_scans is not None and len(base) >= max_scans:
            break
        try:
            scan, nr = _scan_from(msg, ranges)
        except ScanError as exc:
            reason = f"{laser_topic} message {k}: {exc}"
            if on_error == "raise":
                raise LogFormatError(reason, path=name) from exc
            logger.warning("%s: %s (message skipped)", name, reason)
            skipped.append((k, reason))
            continue
        base.append(scan)
        n_no_return += nr
    scan_stamps = [stamp_to_ns(s.timestamp) for s in base]
    odometry: list[Pose2D | None] = [None] * len(base)
    used_odom = odom_source
    if odom_source and odom_source.startswith("tf"):
        msgs = [m for t in other if topics.get(t) == TF_TYPE for m in other[t]]
        stamps, poses, used_odom = _tf_series(msgs, odom_source, name)
        odometry = _pose_list(stamps, poses, scan_stamps, max_gap)
    elif odom_source:
        msgs = other[odom_source]
        odometry = _pose_list([_stamp_ns(m.header) for _, m in msgs],
                              [_pose_of(m) for _, m in msgs], scan_stamps, max_gap)
    truths: list[Pose2D | None] = [None] * len(base)
    if truth_topic:
        msgs = other[truth_topic]
        truths = _pose_list([_stamp_ns(m.header) for _, m in msgs],
                            [_pose_of(m) for _, m in msgs], scan_stamps, max_gap)
    scans = [Scan(ranges=s.ranges, angles=s.angles, timestamp=s.timestamp, odometry=o,
                  true_pose=t, max_range=s.max_range, min_range=s.min_range, index=i)
             for i, (s, o, t) in enumerate(zip(base, odometry, truths, strict=True))]
    if skipped:
        warnings.warn(f"{os.path.basename(name)}: skipped {len(skipped)} bad LaserScan "
                      f"message(s); first: {skipped[0][1]}", UserWarning, stacklevel=3)
    logger.debug("%s: %d scans from %s, odometry %s, truth %s", name, len(scans), laser_topic,
                 used_odom, truth_topic)
    return BagLog(path=name, scans=scans, topic=laser_topic, odometry=used_odom,
                  truth=truth_topic, topics=dict(topics), skipped=skipped,
                  n_no_return=n_no_return)


# ----------------------------------------------------------------------------------------------
# writing
# ----------------------------------------------------------------------------------------------
def write_bag(
    scans: Iterable[Scan],
    path: str | os.PathLike,
    *,
    storage: str = "sqlite3",
    version: int | None = None,
    topic: str = "/scan",
    odom_topic: str = "/odom",
    truth_topic: str = "/ground_truth",
    tf: bool = False,
    frame_id: str = "laser",
) -> int:
    """Write scans as a bag (layout in the module notes); return the number of scans written.

    Parameters
    ----------
    scans : iterable of Scan
        Beams must be evenly spaced (LaserScan stores ``angle_min`` and ``angle_increment``).
    path : str or os.PathLike
        ``*.bag``: a ROS 1 bag; anything else: a ROS 2 bag directory (must not exist).
    version : {1, 2}, optional
        ROS 1 or ROS 2 whatever the name (default: from the name, as above).
    storage : {"sqlite3", "mcap"}
        ROS 2 storage plugin (ignored for ROS 1). The MCAP bag's ``*.mcap`` file is also readable
        on its own.
    topic, odom_topic, truth_topic : str
        Topic names. The truth topic is written only when some scan has a ``true_pose``.
    tf : bool
        Also write the odometry as ``odom`` -> ``base_link`` on ``/tf``.
    frame_id : str
        The LaserScan's frame.

    Raises
    ------
    LogFormatError
        The target exists or cannot be written.
    ScanError
        Unevenly spaced beams.

    Notes
    -----
    O(total beams). Ranges are stored as float32 (the message type's precision); see the module
    notes for what reads back exactly.
    """
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys import Stores, get_typestore

    if storage not in ("sqlite3", "mcap"):
        raise ValueError(f"storage must be 'sqlite3' or 'mcap', got {storage!r}")
    scans = list(scans)
    target = Path(path)
    if version not in (None, 1, 2):
        raise ValueError(f"version must be 1 or 2, got {version!r}")
    ros1 = target.suffix == ".bag" if version is None else version == 1
    if target.exists():
        raise LogFormatError("exists already; a bag is never overwritten", path=str(target))
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if TF_TYPE not in store.types:  # the ROS 1 store lacks tf2_msgs: its one-line definition
        from rosbags.typesys import get_types_from_msg

        store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", TF_TYPE))
    T = store.types
    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    has_truth = any(s.true_pose is not None for s in scans)
    has_odom = any(s.odometry is not None for s in scans)

    def header(ns: int, frame: str) -> Any:
        stamp = T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
        if ros1:
            return T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame)
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def odometry(ns: int, pose: Pose2D | None, parent: str) -> Any:
        if pose is None:
            x = y = math.nan
            q = (math.nan,) * 4
        else:
            x, y = pose.x, pose.y
            q = quaternion_from_yaw(pose.theta)
        P, Q, V = (T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"],
                   T["geometry_msgs/msg/Vector3"])
        return T[ODOM_TYPE](
            header=header(ns, parent), child_frame_id="base_link",
            pose=T["geometry_msgs/msg/PoseWithCovariance"](
                pose=T["geometry_msgs/msg/Pose"](position=P(x=x, y=y, z=0.0),
                                                 orientation=Q(x=q[0], y=q[1], z=q[2], w=q[3])),
                covariance=np.zeros(36)),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](linear=V(x=0.0, y=0.0, z=0.0),
                                                   angular=V(x=0.0, y=0.0, z=0.0)),
                covariance=np.zeros(36)))

    def laser(ns: int, scan: Scan) -> Any:
        n = scan.n_beams
        start = float(scan.angles[0]) if n else 0.0
        inc = float((scan.angles[-1] - scan.angles[0]) / (n - 1)) if n > 1 else 0.0
        if n > 2:
            err = float(np.max(np.abs(scan.angles - (start + inc * np.arange(n)))))
            if err > 1e-6:
                raise ScanError(f"LaserScan needs evenly spaced beams (off by {err:.2e} rad)")
        return T[LASER_TYPE](
            header=header(ns, frame_id), angle_min=start, angle_max=start + inc * max(n - 1, 0),
            angle_increment=inc, time_increment=0.0, scan_time=0.0,
            range_min=float(scan.min_range), range_max=float(scan.max_range),
            ranges=np.asarray(scan.ranges, dtype=np.float32),
            intensities=np.zeros(0, dtype=np.float32))

    try:
        if ros1:
            writer: Any = Writer1(target)
        else:
            plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
            writer = Writer2(target, version=9, storage_plugin=plugin)
    except Exception as exc:
        raise LogFormatError(f"cannot create bag ({exc})", path=str(target)) from exc
    n = 0
    with writer:
        def conn(name: str, msgtype: str) -> Any:
            return writer.add_connection(name, msgtype, typestore=store)

        c_laser = conn(topic, LASER_TYPE)
        c_odom = conn(odom_topic, ODOM_TYPE) if has_odom else None
        c_truth = conn(truth_topic, ODOM_TYPE) if has_truth else None
        c_tf = conn("/tf", TF_TYPE) if tf and has_odom else None
        record = -1
        for scan in scans:
            ns = stamp_to_ns(scan.timestamp)
            record = max(record + 1, ns)  # bag time: strictly increasing, so the order is kept
            writer.write(c_laser, record, serialize(laser(ns, scan), LASER_TYPE))
            if c_odom is not None:
                writer.write(c_odom, record, serialize(odometry(ns, scan.odometry, "odom"),
                                                       ODOM_TYPE))
            if c_truth is not None:
                writer.write(c_truth, record, serialize(odometry(ns, scan.true_pose, "map"),
                                                        ODOM_TYPE))
            if c_tf is not None and scan.odometry is not None:
                o = scan.odometry
                q = quaternion_from_yaw(o.theta)
                tr = T["geometry_msgs/msg/TransformStamped"](
                    header=header(ns, "odom"), child_frame_id="base_link",
                    transform=T["geometry_msgs/msg/Transform"](
                        translation=T["geometry_msgs/msg/Vector3"](x=o.x, y=o.y, z=0.0),
                        rotation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2],
                                                                   w=q[3])))
                writer.write(c_tf, record, serialize(T[TF_TYPE](transforms=[tr]), TF_TYPE))
            n += 1
    return n


def mcap_file(bag_dir: str | os.PathLike) -> Path:
    """The ``*.mcap`` storage file of a ROS 2 bag directory written with ``storage="mcap"``."""
    files = sorted(Path(bag_dir).glob("*.mcap"))
    if not files:
        raise LogFormatError("no .mcap file in this bag directory", path=os.fspath(bag_dir))
    return files[0]


# ----------------------------------------------------------------------------------------------
# the scan source (mcsmatch.io.open_scans)
# ----------------------------------------------------------------------------------------------
def _is_ros2_dir(path: Path) -> bool:
    return path.is_dir() and (path / "metadata.yaml").is_file()


@register_source("rosbag", schemes=("rosbag",), suffixes=BAG_SUFFIXES, detect=_is_ros2_dir,
                 description="ROS 1 bag (.bag), ROS 2 bag (directory with metadata.yaml, .db3) or "
                 "MCAP file (.mcap): sensor_msgs/LaserScan with Odometry or tf")
def open_bag(target: str, *, topic: str | None = None, odom: str | None = None,
             truth: str | None = None, on_error: str = "raise", max_scans: int | None = None,
             max_gap: float = MAX_GAP, progress: ProgressCallback | None = None) -> BagLog:
    """A ROS bag or MCAP file (:func:`read_bag` with the same options)."""
    return read_bag(target, topic=topic, odom=odom, truth=truth, on_error=on_error,
                    max_scans=max_scans, max_gap=max_gap, progress=progress)
