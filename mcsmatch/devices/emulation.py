"""What every device emulator shares: scan sources, ground-truth records and fault injection.

A protocol's emulator (:mod:`mcsmatch.devices.sick.emulator`,
:mod:`mcsmatch.devices.hokuyo.emulator`) is a transport-free state machine with this shape:

* ``receive(data, now)`` takes the bytes the host sent;
* ``next_output(now) -> Outgoing | None`` is the next unit the device puts on the line when the
  line is free (a reply, a handshake byte, or a streamed scan);
* ``next_event_in(now)`` seconds until it has something to say; ``baud`` its line rate and
  ``serial_model`` whether that rate matters (a USB or TCP model: it does not);
* ``sent``: every scan it sent, as a :class:`SentScan` with its ground truth.

:mod:`mcsmatch.devices.pty` serves any such emulator over a pseudo-terminal (or TCP), pacing the
output at the line rate and applying :class:`Faults` through a :class:`FaultInjector`. Scans are
rendered from the package's simulator (:class:`SimulatedScans`) unless a source is given, so a
recorded run is realistic.
"""

from __future__ import annotations

import logging
import math
import random
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..errors import DeviceError
from ..geometry import Pose2D

logger = logging.getLogger(__name__)

__all__ = [
    "Faults",
    "Outgoing",
    "SentScan",
    "ScanSource",
    "SimulatedScans",
    "FaultInjector",
    "default_source",
]

#: A scan source: ``source(k, angles) -> (ranges_m (n,), true_pose or None)`` for scan ``k``
#: with beam angles ``angles`` (radians, x forward). ``inf`` = no return, ``nan`` = dropout.
ScanSource = Callable[[int, NDArray[np.float64]], tuple[NDArray[np.float64], Pose2D | None]]


#: Faults attribute -> its key in the CLI string form.
_FAULT_KEYS = {"flip_rate": "flip", "drop_rate": "drop", "garbage_rate": "garbage",
               "stall_rate": "stall", "disappear_after": "disappear", "split": "split",
               "baud": "baud", "stall_s": "stall_s", "protect_scans": "protect"}


@dataclass(frozen=True, slots=True)
class Faults:
    """Faults the transport injects into what a device sends (and a wrong baud rate).

    Attributes
    ----------
    flip_rate : float
        Probability per unit (telegram / reply) that one random bit is flipped.
    drop_rate : float
        Probability per unit that one random byte is dropped.
    garbage_rate : float
        Probability per unit that 1-16 random bytes are inserted before it.
    split : bool
        Write every unit in random 1-7 byte pieces (reads then return fragments).
    stall_rate : float
        Probability per unit of a pause of ``stall_s`` seconds in the middle of it.
    stall_s : float
    disappear_after : int or None
        The device vanishes (port closed: unplugged) after sending this many scans, in the
        middle of the next one.
    baud : int or None
        The device's actual power-up rate, e.g. 38400 for an LMS with a stored permanent rate,
        when the host expects another: until the host finds it, both sides see garbage.
    protect_scans : int
        Leave the first this-many scans untouched (so start-up always succeeds).
    """

    flip_rate: float = 0.0
    drop_rate: float = 0.0
    garbage_rate: float = 0.0
    split: bool = False
    stall_rate: float = 0.0
    stall_s: float = 0.3
    disappear_after: int | None = None
    baud: int | None = None
    protect_scans: int = 0

    def __post_init__(self) -> None:
        for name in ("flip_rate", "drop_rate", "garbage_rate", "stall_rate"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v <= 1.0:
                raise DeviceError(f"fault {_FAULT_KEYS[name]!r}: {v!r} is not a probability "
                                  f"(0 to 1 per unit)")
        if isinstance(self.stall_s, bool) or not isinstance(self.stall_s, (int, float)) \
                or not (math.isfinite(self.stall_s) and self.stall_s >= 0):
            raise DeviceError(f"fault 'stall_s': {self.stall_s!r} is not a duration "
                              f"(seconds >= 0)")
        if not isinstance(self.split, bool):
            raise DeviceError(f"fault 'split': {self.split!r} is not on or off")
        for name, low in (("disappear_after", 0), ("protect_scans", 0), ("baud", 1)):
            v = getattr(self, name)
            if name != "protect_scans" and v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise DeviceError(f"fault {_FAULT_KEYS[name]!r}: {v!r} is not an integer "
                                  f">= {low}")

    @classmethod
    def parse(cls, spec: str | dict | Faults | None) -> Faults:
        """From a ``Faults``, a dict, or a CLI string like ``"flip=0.1,split,disappear=50"``.

        Keys: ``flip``, ``drop``, ``garbage``, ``stall`` (probabilities 0-1 per unit),
        ``stall_s`` (seconds >= 0), ``split`` (alone, or ``=1/0``, ``true/false``, ``yes/no``,
        ``on/off``), ``disappear``, ``protect`` (scan counts >= 0), ``baud`` (bit/s).

        Raises
        ------
        DeviceError
            An unknown fault, or a value that is not of its kind; the message names both.
        """
        if spec is None:
            return cls()
        if isinstance(spec, Faults):
            return spec
        if isinstance(spec, dict):
            try:
                return cls(**spec)
            except TypeError as exc:
                raise DeviceError(f"bad faults {spec!r}: {exc}") from exc
        names = {v: k for k, v in _FAULT_KEYS.items()}
        kw: dict = {}
        for part in filter(None, (p.strip() for p in str(spec).split(","))):
            key, eq, value = (x.strip() for x in part.partition("="))
            if key not in names:
                raise DeviceError(f"unknown fault {key!r}; known: {', '.join(sorted(names))}")
            attr = names[key]
            if attr == "split":
                v = value.lower()
                if not eq:
                    kw[attr] = True
                elif v in ("1", "true", "yes", "on"):
                    kw[attr] = True
                elif v in ("0", "false", "no", "off"):
                    kw[attr] = False
                else:
                    raise DeviceError(f"fault 'split': {value!r} is not on or off (use 'split', "
                                      f"'split=1' or 'split=0')")
                continue
            if not eq or not value:
                raise DeviceError(f"fault {key!r} needs a value ({key}=...)")
            try:
                if attr in ("disappear_after", "baud", "protect_scans"):
                    kw[attr] = int(value)
                else:
                    kw[attr] = float(value)
            except ValueError:
                kind = "an integer" if attr in ("disappear_after", "baud", "protect_scans") \
                    else "a number"
                raise DeviceError(f"fault {key!r}: {value!r} is not {kind}") from None
        return cls(**kw)

    @property
    def any(self) -> bool:
        return bool(self.flip_rate or self.drop_rate or self.garbage_rate or self.split
                    or self.stall_rate or self.disappear_after is not None)


@dataclass(slots=True)
class Outgoing:
    """One unit the device puts on the line.

    ``scan`` links a streamed/requested scan to its :class:`SentScan`; ``then_baud`` switches
    the device's rate once the unit is on the wire (baud change replies come at the old rate);
    ``then_power_up`` marks a reset: the device reboots afterwards.
    """

    data: bytes
    scan: SentScan | None = None
    then_baud: int | None = None
    not_before: float = 0.0


@dataclass(eq=False, slots=True)
class SentScan:
    """Ground truth of one scan the emulator sent.

    Attributes
    ----------
    seq : int
        The device's scan counter (mirror revolutions / sensor scans since boot).
    rendered : ndarray (n,)
        Ranges the simulator produced (metres, before quantisation).
    raw : ndarray (n,)
        Integer values put in the telegram (device units, codes included).
    true_pose : Pose2D or None
    device_time_ms : int or None
        Hokuyo 24-bit clock of step 0.
    intact : bool
        False when the transport corrupted the unit (flip, drop, cut by a disappearance).
    """

    seq: int
    rendered: NDArray[np.float64]
    raw: NDArray[np.int64]
    true_pose: Pose2D | None
    device_time_ms: int | None = None
    intact: bool = True


class SimulatedScans:
    """Scans rendered by :mod:`mcsmatch.simulator` along its corridor route (a :data:`ScanSource`).

    The device's scan ``k`` is taken at time ``t = start_time + k / scan_rate_hz`` with the robot
    at arc length ``speed * t`` along ``corridor_world(seed).route`` (the weaving path of
    :func:`~mcsmatch.simulator.simulate_run`, looping forever), people walking as at time ``t``,
    and the beam angles the device asks for. Poses come from
    :func:`~mcsmatch.simulator.route_poses` directly, so start-up costs milliseconds rather than
    rendering a whole run.

    Parameters
    ----------
    seed : int
        Seed of the world (its people) and of the range noise.
    scan_rate_hz : float
        The device's scan counter rate (75 Hz LMS mirror, 10 Hz URG-04LX).
    speed : float
        Robot speed, m/s (the simulator's default 0.4).
    max_range : float
        Metres; nothing hit within it reads ``inf`` (no return).
    range_sigma : float
        Range noise (metres, 1 sigma).
    error_rate : float
        Probability of an erroneous (NaN) reading, which the device sends as an error code.
    start_time : float
        Route time (s) of scan 0: the robot starts ``speed * start_time`` metres along the route
        (default 0, the route's start), so a short session can be placed anywhere on it.
    """

    def __init__(self, seed: int = 0, *, scan_rate_hz: float = 75.0, speed: float = 0.4,
                 max_range: float = 30.0, range_sigma: float = 0.01, error_rate: float = 0.002,
                 start_time: float = 0.0):
        from .. import simulator  # imported lazily: the protocol layers do not need it

        if not (scan_rate_hz > 0 and speed >= 0):
            raise DeviceError("scan_rate_hz must be > 0 and speed >= 0")
        self._start = 0.0
        self.start_time = start_time
        self._sim = simulator
        self._world = simulator.corridor_world(seed=seed)
        self._rng = np.random.default_rng(seed)
        self._rate = scan_rate_hz
        self._speed = speed
        self._max_range = max_range
        self._sigma = range_sigma
        self._error_rate = error_rate
        self._lasers: dict[tuple[int, float], object] = {}

    @property
    def start_time(self) -> float:
        """Route time (s) of scan 0; settable before streaming (a finite time >= 0)."""
        return self._start

    @start_time.setter
    def start_time(self, value: float) -> None:
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not (math.isfinite(value) and value >= 0):
            raise DeviceError(f"start_time must be a finite time >= 0 (s), got {value!r}")
        self._start = float(value)

    def pose_at(self, t: float) -> Pose2D:
        """True pose ``T_world_robot`` at time ``t`` seconds."""
        return self._sim.route_poses(self._world, [self._speed * t])[0]

    def __call__(self, k: int, angles: NDArray[np.float64]) -> tuple[NDArray[np.float64], Pose2D]:
        t = self._start + k / self._rate
        pose = self.pose_at(t)
        n = int(angles.size)
        fov = float(angles[-1] - angles[0]) if n > 1 else 0.0
        key = (n, round(fov, 9))
        laser = self._lasers.get(key)
        if laser is None:
            laser = self._sim.LaserModel(fov=fov, resolution=fov / (n - 1),
                                         max_range=self._max_range, range_sigma=self._sigma,
                                         dropout=0.0, rate_hz=self._rate)
            self._lasers[key] = laser
        scan = self._sim.render_scan(self._world, pose, laser, time=t, rng=self._rng, index=k)
        r = np.asarray(scan.ranges, dtype=np.float64)
        if r.size != n or not np.allclose(scan.angles, angles, atol=1e-9):
            r = np.interp(angles, scan.angles, r)  # the model spaced its beams differently
        r = np.where(r >= self._max_range, np.inf, r)
        if self._error_rate:
            r = np.where(self._rng.random(n) < self._error_rate, np.nan, r)
        return r, pose


def default_source(seed: int, max_range: float, rate_hz: float) -> ScanSource:
    return SimulatedScans(seed, scan_rate_hz=rate_hz, max_range=max_range)


# ================================================================================ faults
@dataclass(slots=True)
class FaultInjector:
    """Applies :class:`Faults` to outgoing units; returns write steps and marks corruption.

    ``plan(unit) -> list of bytes | float`` (bytes to write, or a stall in seconds). A unit whose
    bytes were altered gets ``unit.scan.intact = False``; units before ``protect_scans`` scans
    and replies that are not scans are never altered except by ``split``.
    """

    faults: Faults
    rng: random.Random = field(default_factory=lambda: random.Random(0))
    scans_sent: int = 0
    corrupted: int = 0
    cut: bool = False

    def plan(self, unit: Outgoing) -> list[bytes | float]:
        f = self.faults
        data = bytearray(unit.data)
        steps: list[bytes | float] = []
        is_scan = unit.scan is not None
        active = is_scan and self.scans_sent >= f.protect_scans
        if is_scan and f.disappear_after is not None and self.scans_sent >= f.disappear_after:
            # unplugged in the middle of a telegram: a prefix goes out, then the device is gone
            unit.scan.intact = False
            self.corrupted += 1
            self.cut = True
            return [bytes(data[: self.rng.randrange(1, max(2, len(data)))])]
        if is_scan:
            self.scans_sent += 1
        altered = False
        if active and f.garbage_rate and self.rng.random() < f.garbage_rate:
            steps.append(bytes(self.rng.randrange(256) for _ in range(self.rng.randint(1, 16))))
        if active and f.flip_rate and self.rng.random() < f.flip_rate:
            i = self.rng.randrange(len(data))
            data[i] ^= 1 << self.rng.randrange(8)
            altered = True
        if active and f.drop_rate and self.rng.random() < f.drop_rate and len(data) > 1:
            del data[self.rng.randrange(len(data))]
            altered = True
        if altered:
            self.corrupted += 1
            unit.scan.intact = False
        stall_at = -1
        if active and f.stall_rate and self.rng.random() < f.stall_rate:
            stall_at = self.rng.randrange(1, max(2, len(data)))
        if f.split:
            pos = 0
            while pos < len(data):
                k = self.rng.randint(1, 7)
                if pos < stall_at <= pos + k:
                    steps.append(bytes(data[pos:stall_at]))
                    steps.append(f.stall_s)
                    k = stall_at - pos
                    pos = stall_at
                    continue
                steps.append(bytes(data[pos : pos + k]))
                pos += k
        elif stall_at > 0:
            steps += [bytes(data[:stall_at]), f.stall_s, bytes(data[stall_at:])]
        else:
            steps.append(bytes(data))
        return steps

    @property
    def vanish_now(self) -> bool:
        """True once ``disappear_after`` scans were sent and the next one was cut short."""
        return self.cut
