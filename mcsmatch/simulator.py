"""A deterministic 2D corridor simulator: mcsmatch's embedded default data.

It reproduces the setting of Bailey et al.'s experiment (§2 and §6, Figures 4-7): an indoor
corridor loop with walls, doorways whose jambs give foreground edges, a support column, a railing
of evenly spaced thin poles (the paper's main source of false matches), office clutter (pilasters,
door recesses, cabinets, bins, plants, chairs) so that places differ and a typical scan carries
10-16 foreground points and edges (the paper's had about 20 features), and people walking through
as dynamic objects. The laser is the paper's: 180 degrees field of view at 0.5 degree resolution
(361 beams, -90..+90 degrees inclusive), 30 m maximum range, 2 Hz. The robot drives around the
loop twice, so places are revisited, with ground-truth poses and odometry that carries SydNav-like
systematic biases (wheel radius and wheelbase scale) plus noise.

Pieces, from the ground up:

* :class:`Person` and :class:`World`: static walls (segments) and circles, moving people;
* :func:`raycast` / :func:`trace_rays`: exact noiseless ranges, vectorised over beams x primitives;
* :class:`LaserModel` and :func:`render_scan`: noisy :class:`~mcsmatch.scan.Scan` objects;
* :class:`OdometryModel` and :func:`simulate_run`: a whole run, a :class:`SimulatedRun`;
* :func:`visible_landmarks`: ground truth (visible circles, wall end points, foreground edges);
* :func:`place_objects`, :func:`object_world` and :func:`visible_objects`: object models
  (:mod:`mcsmatch.objects`) placed at known poses, and how many beams land on each (the ground
  truth of :mod:`mcsmatch.detection`). Off by default: the corridor of :func:`simulate_run` has
  no objects.

Frames: world poses are ``T_world_robot``; scans are in the robot/sensor frame (x forward, y left).
The sensor is at the robot's origin. Units: metres, radians, seconds. A scan is an instantaneous
snapshot (the paper's sweep takes 40 ms at under 0.5 m/s: motion during a sweep is ignored).

Determinism: every random draw comes from generators seeded by ``seed``; the same seed gives
identical scans and odometry, and the first ``k`` scans of a run do not depend on ``n_scans``.

Examples
--------
>>> run = simulate_run(seed=1, n_scans=5)
>>> len(run.scans), run.scans[0].n_beams, run.scans[1].timestamp
(5, 361, 0.5)
>>> round(run.true_poses[1].relative_to(run.true_poses[0]).distance, 2)
0.2
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._arrays import frozen_array
from .errors import ScanError
from .geometry import Pose2D, wrap_angle
from .scan import Scan

__all__ = [
    "Person",
    "PlacedObject",
    "World",
    "corridor_world",
    "LaserModel",
    "RayHits",
    "HIT_NONE",
    "HIT_WALL",
    "HIT_CIRCLE",
    "HIT_PERSON",
    "trace_rays",
    "raycast",
    "render_scan",
    "OdometryModel",
    "SimulatedRun",
    "simulate_run",
    "route_poses",
    "visible_landmarks",
    "place_objects",
    "object_world",
    "visible_objects",
]

logger = logging.getLogger(__name__)

#: Hit kinds returned by :func:`trace_rays`.
HIT_NONE, HIT_WALL, HIT_CIRCLE, HIT_PERSON = 0, 1, 2, 3

_EPS_T = 1e-9  # rays start this far (m) in front of the sensor, so a wall through it is ignored


def _check_finite(name: str, value: float, *, positive: bool = False,
                  nonnegative: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ScanError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(v):
        raise ScanError(f"{name} must be finite, got {v}")
    if positive and not v > 0:
        raise ScanError(f"{name} must be positive, got {v}")
    if nonnegative and v < 0:
        raise ScanError(f"{name} must be non-negative, got {v}")
    return v


# ------------------------------------------------------------------------------------------
# people
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False, slots=True)
class Person:
    """A person walking at constant speed along a polyline: one body circle or two legs.

    Parameters
    ----------
    waypoints : array_like, shape (P, 2)
        Path vertices in the world frame (metres), ``P >= 2``, total length > 0.
    speed : float
        Walking speed (m/s), >= 0.
    radius : float
        Body radius (m) when ``legs`` is false (a torso at laser height).
    phase : float
        Arc length (m) along the path at ``time = 0``.
    closed : bool
        If true the path is a loop (last vertex joins the first) walked round and round; otherwise
        the person walks to the end and back (ping-pong).
    legs : bool
        If true the person is two leg circles of ``leg_radius``, ``2 * leg_offset`` apart across
        the walking direction, swinging ``+-stride / 2`` fore and aft in antiphase.
    leg_radius, leg_offset, stride : float
        Leg geometry (m).

    Notes
    -----
    Position at time ``t`` is an O(log P) lookup of arc length ``phase + speed * t``.
    """

    waypoints: NDArray[np.float64]
    speed: float = 1.0
    radius: float = 0.2
    phase: float = 0.0
    closed: bool = True
    legs: bool = False
    leg_radius: float = 0.06
    leg_offset: float = 0.12
    stride: float = 0.3
    _vertices: NDArray[np.float64] = field(init=False, repr=False)
    _cum: NDArray[np.float64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        wp = frozen_array(self.waypoints, name="Person.waypoints", shape=(None, 2))
        if wp.shape[0] < 2 or not np.all(np.isfinite(wp)):
            raise ScanError("Person.waypoints needs at least two finite (x, y) vertices")
        verts = np.vstack([wp, wp[:1]]) if self.closed else wp
        seg = np.hypot(*np.diff(verts, axis=0).T)
        if np.any(seg <= 0):
            raise ScanError("Person.waypoints has repeated consecutive vertices")
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        cum.setflags(write=False)
        verts.setflags(write=False)
        object.__setattr__(self, "waypoints", wp)
        object.__setattr__(self, "_vertices", verts)
        object.__setattr__(self, "_cum", cum)
        object.__setattr__(self, "speed", _check_finite("Person.speed", self.speed,
                                                        nonnegative=True))
        object.__setattr__(self, "phase", _check_finite("Person.phase", self.phase))
        for name in ("radius", "leg_radius"):
            object.__setattr__(self, name, _check_finite(f"Person.{name}", getattr(self, name),
                                                         positive=True))
        for name in ("leg_offset", "stride"):
            object.__setattr__(self, name, _check_finite(f"Person.{name}", getattr(self, name),
                                                         nonnegative=True))

    @property
    def length(self) -> float:
        """Path length (m), including the closing edge of a closed path."""
        return float(self._cum[-1])

    def pose_at(self, time: float) -> tuple[NDArray[np.float64], float]:
        """Centre ``(2,)`` (m) and walking heading (rad) at ``time`` (s)."""
        s_total = self.phase + self.speed * float(time)
        length = self.length
        forward = True
        if self.closed:
            s = s_total % length
        else:
            s = s_total % (2.0 * length)
            if s > length:
                s, forward = 2.0 * length - s, False
        i = int(np.clip(np.searchsorted(self._cum, s, side="right") - 1, 0, len(self._cum) - 2))
        a, b = self._vertices[i], self._vertices[i + 1]
        u = (s - self._cum[i]) / (self._cum[i + 1] - self._cum[i])
        centre = a + u * (b - a)
        heading = math.atan2(b[1] - a[1], b[0] - a[0]) + (0.0 if forward else math.pi)
        return centre, heading

    def circles_at(self, time: float) -> NDArray[np.float64]:
        """Circles ``(1, 3)`` or ``(2, 3)`` ``[x, y, radius]`` (m) at ``time`` (s)."""
        centre, heading = self.pose_at(time)
        if not self.legs:
            return np.array([[centre[0], centre[1], self.radius]])
        fwd = np.array([math.cos(heading), math.sin(heading)])
        left = np.array([-fwd[1], fwd[0]])
        walked = self.phase + self.speed * float(time)
        swing = 0.5 * self.stride * math.sin(math.pi * walked / max(self.stride, 1e-9))
        legs = [centre + self.leg_offset * left + swing * fwd,
                centre - self.leg_offset * left - swing * fwd]
        return np.array([[p[0], p[1], self.leg_radius] for p in legs])


# ------------------------------------------------------------------------------------------
# the world
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False, slots=True)
class PlacedObject:
    """One instance of an object model placed in a :class:`World` (the detection ground truth).

    Attributes
    ----------
    name : str
        The model's name (:class:`mcsmatch.objects.ObjectModel`).
    pose : Pose2D
        True pose ``T_world_object`` (m, rad).
    wall_indices : ndarray of int64, shape (S,)
        Rows of ``world.walls`` that are the object's polygon sides.
    circle_indices : ndarray of int64, shape (C,)
        Rows of ``world.circles`` that are its round parts.
    """

    name: str
    pose: Pose2D
    wall_indices: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    circle_indices: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))

    def __post_init__(self) -> None:
        if not isinstance(self.pose, Pose2D):
            raise ScanError("PlacedObject.pose must be a Pose2D")
        for key in ("wall_indices", "circle_indices"):
            arr = np.array(getattr(self, key), dtype=np.int64).reshape(-1)
            if np.any(arr < 0):
                raise ScanError(f"PlacedObject.{key} must be non-negative")
            arr.setflags(write=False)
            object.__setattr__(self, key, arr)
        object.__setattr__(self, "name", str(self.name))


@dataclass(frozen=True, eq=False, slots=True)
class World:
    """A static 2D environment of wall segments and circles, plus moving people.

    Parameters
    ----------
    walls : array_like, shape (W, 2, 2)
        Wall segments ``[[x1, y1], [x2, y2]]`` in the world frame (metres), non-degenerate. Walls
        are infinitely thin and opaque from both sides.
    circles : array_like, shape (C, 3)
        Static circles ``[x, y, radius]`` (m): railing poles, the column, pillars...
    circle_labels : tuple of str
        One label per circle (``"pole"``, ``"column"``, ``"pillar"``...).
    people : tuple of Person
        Dynamic objects; see :meth:`people_at`.
    jambs : array_like, shape (J, 2), optional
        Door-jamb points (the planted foreground edges); each must be a wall end point.
    route : array_like, shape (R, 2), optional
        Vertices of the closed polygon the robot drives around in :func:`simulate_run`.
    route_corner_radius : float
        Radius (m) of the arcs that round the route's corners.
    name : str
        A short name for logs and plots.
    objects : tuple of PlacedObject
        Instances of object models placed in the world (:func:`place_objects`): which walls and
        circles each one is made of, and its true pose. Empty by default.

    Attributes
    ----------
    endpoints : ndarray, shape (E, 2)
        The distinct wall end points (door jambs, wall corners, T-junctions), world frame.

    Examples
    --------
    >>> w = World(walls=[[[5.0, -1.0], [5.0, 1.0]]], circles=[[2.0, 0.0, 0.1]],
    ...           circle_labels=("pole",))
    >>> w.endpoints.shape, w.people_at(0.0).shape
    ((2, 2), (0, 3))
    """

    walls: NDArray[np.float64]
    circles: NDArray[np.float64]
    circle_labels: tuple[str, ...]
    people: tuple[Person, ...] = ()
    jambs: NDArray[np.float64] | None = None
    route: NDArray[np.float64] | None = None
    route_corner_radius: float = 1.0
    name: str = ""
    objects: tuple[PlacedObject, ...] = ()
    endpoints: NDArray[np.float64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        walls = frozen_array(self.walls, name="World.walls", shape=(None, 2, 2))
        if not np.all(np.isfinite(walls)):
            raise ScanError("World.walls must be finite")
        if walls.shape[0] and np.any(np.hypot(*(walls[:, 1] - walls[:, 0]).T) <= 0):
            raise ScanError("World.walls has a zero-length segment")
        circles = frozen_array(self.circles, name="World.circles", shape=(None, 3))
        if not np.all(np.isfinite(circles)) or np.any(circles[:, 2] <= 0):
            raise ScanError("World.circles must be finite with positive radii")
        labels = tuple(str(s) for s in self.circle_labels)
        if len(labels) != circles.shape[0]:
            raise ScanError(f"World.circle_labels has {len(labels)} labels for "
                            f"{circles.shape[0]} circles")
        people = tuple(self.people)
        if not all(isinstance(p, Person) for p in people):
            raise ScanError("World.people must hold Person objects")
        if walls.shape[0]:
            ends = np.unique(walls.reshape(-1, 2), axis=0)
        else:
            ends = np.zeros((0, 2))
        ends = frozen_array(ends, name="World.endpoints", shape=(None, 2))
        jambs = frozen_array(np.zeros((0, 2)) if self.jambs is None else self.jambs,
                             name="World.jambs", shape=(None, 2))
        for j in jambs:
            if ends.shape[0] == 0 or np.min(np.hypot(*(ends - j).T)) > 1e-9:
                raise ScanError(f"World.jambs: {tuple(j)} is not a wall end point")
        route = None
        if self.route is not None:
            route = frozen_array(self.route, name="World.route", shape=(None, 2))
            if route.shape[0] < 3 or not np.all(np.isfinite(route)):
                raise ScanError("World.route needs at least three finite vertices")
        radius = _check_finite("World.route_corner_radius", self.route_corner_radius,
                               positive=True)
        objects = tuple(self.objects)
        for obj in objects:
            if not isinstance(obj, PlacedObject):
                raise ScanError("World.objects must hold PlacedObject objects")
            if (obj.wall_indices.size and obj.wall_indices.max() >= walls.shape[0]) or (
                    obj.circle_indices.size and obj.circle_indices.max() >= circles.shape[0]):
                raise ScanError(f"World.objects: {obj.name!r} refers to a wall or circle the "
                                "world does not have")
        for name, value in (("walls", walls), ("circles", circles), ("circle_labels", labels),
                            ("people", people), ("endpoints", ends), ("jambs", jambs),
                            ("route", route), ("route_corner_radius", radius),
                            ("name", str(self.name)), ("objects", objects)):
            object.__setattr__(self, name, value)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` (m) of the walls and static circles."""
        pts = [self.walls.reshape(-1, 2)]
        if self.circles.shape[0]:
            c, r = self.circles[:, :2], self.circles[:, 2:]
            pts += [c - r, c + r]
        allp = np.vstack(pts)
        if allp.shape[0] == 0:
            return (0.0, 0.0, 0.0, 0.0)
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))

    def people_at(self, time: float) -> NDArray[np.float64]:
        """Circles ``(K, 3)`` ``[x, y, radius]`` (m) of all people at ``time`` (s).

        ``K`` counts circles, not people: a person with legs contributes two rows.
        """
        _check_finite("time", time)
        if not self.people:
            return np.zeros((0, 3))
        return np.vstack([p.circles_at(time) for p in self.people])

    def circle_indices(self, label: str) -> NDArray[np.int64]:
        """Indices of the static circles with this label (e.g. ``"pole"``)."""
        return np.array([i for i, s in enumerate(self.circle_labels) if s == label],
                        dtype=np.int64)


def _box(x0: float, y0: float, x1: float, y1: float) -> list[list[list[float]]]:
    return [[[x0, y0], [x1, y0]], [[x1, y0], [x1, y1]], [[x1, y1], [x0, y1]],
            [[x0, y1], [x0, y0]]]


def _axis_wall(axis: str, at: float, lo: float, hi: float, side: int,
               steps: tuple = ()) -> list[list[list[float]]]:
    """Segments of an axis-aligned wall with protrusions, recesses and gaps.

    The wall runs along ``axis`` (``"x"``: at ``y = at``; ``"y"``: at ``x = at``) from coordinate
    ``lo`` to ``hi``; ``side`` (+1 or -1) is the direction of the corridor it faces. Each step
    ``(c0, c1, depth)`` (``lo <= c0 < c1 <= hi``, not overlapping) replaces the wall between
    ``c0`` and ``c1``: ``depth > 0`` is a protrusion into the corridor (a pilaster, a built-in
    cabinet), ``depth < 0`` a recess (a door set back in its frame), ``None`` a gap (a doorway).
    Shared corners make the step's sides join the wall, so its convex corners are wall end points.
    """
    def pt(c: float, off: float) -> list[float]:
        return [c, at + side * off] if axis == "x" else [at + side * off, c]

    segs: list[list[list[float]]] = []
    cur = lo
    for c0, c1, depth in sorted(steps, key=lambda s: s[0]):
        if not lo <= cur <= c0 < c1 <= hi:
            raise ScanError(f"wall step ({c0}, {c1}) overlaps another or leaves [{lo}, {hi}]")
        if c0 > cur:
            segs.append([pt(cur, 0.0), pt(c0, 0.0)])
        if depth is not None:
            segs += [[pt(c0, 0.0), pt(c0, depth)], [pt(c0, depth), pt(c1, depth)],
                     [pt(c1, depth), pt(c1, 0.0)]]
        cur = c1
    if hi > cur:
        segs.append([pt(cur, 0.0), pt(hi, 0.0)])
    return segs


def _on_side(seg: list, x0: float, y0: float, x1: float, y1: float, side: str) -> bool:
    """Whether a segment of ``_box(x0, y0, x1, y1)`` is its ``side`` (``"top"``/``"bottom"``)."""
    y = y1 if side == "top" else y0
    return seg[0][1] == y and seg[1][1] == y


#: Robot route of :func:`corridor_world`: the corridor loop, 2 m from the outer walls
#: (counter-clockwise).
_CORRIDOR_ROUTE = ((2.0, 2.0), (28.0, 2.0), (28.0, 12.0), (2.0, 12.0))

#: Wall profiles of :func:`corridor_world`, ``(axis, at, lo, hi, side, steps)`` for
#: :func:`_axis_wall`: pilasters (engaged columns) 0.5 m wide and 0.2 m deep, door recesses 0.9 m
#: wide and 0.25 m deep, built-in cabinets, lockers, a radiator and a vending machine. Spacings are
#: irregular so that stretches of corridor differ, and every step is at least 0.5 m wide and 0.5 m
#: from the next, so the wall pieces between steps stay long enough for lines and edges. The
#: railing stretch (main corridor, x in [8, 18]) is left as the paper shows it: two doorways, the
#: column, the poles.
_CORRIDOR_WALLS = (
    # outer walls: bottom (doorways A and B), right, top (doorway C), left
    ("x", 0.0, 0.0, 30.0, +1, ((1.5, 2.0, 0.2), (2.6, 3.5, -0.25), (4.3, 4.8, 0.2),
                               (5.4, 6.4, 0.35), (7.0, 7.5, 0.2), (9.0, 10.0, None),
                               (15.5, 16.5, None), (20.6, 21.6, None), (22.7, 23.2, 0.2),
                               (24.2, 25.4, 0.12), (26.6, 27.6, None), (28.7, 29.5, 0.4))),
    ("y", 30.0, 0.0, 14.0, -1, ((1.0, 1.6, 0.35), (2.5, 3.0, 0.2), (4.6, 5.3, 0.25),
                                (7.8, 8.3, 0.2), (9.4, 10.2, 0.45), (11.0, 11.5, 0.2),
                                (12.6, 13.2, 0.3))),
    ("x", 14.0, 0.0, 30.0, -1, ((1.4, 1.9, 0.2), (3.0, 3.5, 0.2), (6.5, 7.5, None),
                                (11.2, 12.1, -0.25), (13.0, 13.5, 0.2), (14.0, 14.9, -0.25),
                                (17.0, 17.5, 0.2), (18.6, 19.6, None), (22.0, 23.0, None),
                                (24.8, 25.7, 0.55), (26.2, 26.7, 0.2), (27.8, 28.7, -0.25))),
    ("y", 0.0, 0.0, 14.0, +1, ((2.9, 3.4, 0.2), (4.8, 6.0, 0.4), (7.8, 8.3, 0.2),
                               (9.5, 10.0, 0.2), (11.6, 12.4, 0.3), (12.9, 13.4, 0.2))),
    # inner block [4.5, 25.5] x [4.5, 9.5]: bottom (atrium opening), right, top, left
    ("x", 4.5, 4.5, 25.5, -1, ((5.7, 6.7, None), (8.0, 18.0, None), (19.2, 20.4, 0.4),
                               (21.7, 22.7, None), (23.9, 24.8, -0.25))),
    ("y", 25.5, 4.5, 9.5, +1, ((5.3, 5.8, 0.2), (6.4, 7.3, -0.25), (8.0, 8.5, 0.2))),
    ("x", 9.5, 4.5, 25.5, +1, ((5.0, 5.9, -0.25), (7.1, 7.6, 0.2), (9.0, 9.5, 0.2),
                               (10.4, 11.3, -0.25), (12.6, 13.8, 0.4), (15.6, 16.5, -0.25),
                               (17.8, 18.7, -0.25), (20.6, 21.6, None), (23.5, 24.5, None))),
    ("y", 4.5, 4.5, 9.5, -1, ((5.6, 6.5, -0.25), (7.3, 7.8, 0.2), (8.4, 8.9, 0.2))),
)

#: Static round objects of :func:`corridor_world` besides the railing: ``((x, y, r), label)``.
#: Each is kept clear of the walls, the robot's weave and the people's lanes, and of the doorways.
_CORRIDOR_CLUTTER = (
    ((13.0, 3.5, 0.3), "column"), ((19.3, 10.35, 0.25), "pillar"),
    # main corridor, outer side (the railing stretch x in [8, 18] keeps only one bin)
    ((1.2, 0.4, 0.15), "bin"), ((3.9, 0.4, 0.15), "bin"), ((12.3, 0.45, 0.2), "bin"),
    ((18.2, 0.5, 0.2), "chair"), ((23.8, 0.3, 0.1), "extinguisher"),
    # main corridor, inner side
    ((3.9, 3.7, 0.15), "sign"), ((5.0, 3.8, 0.25), "plant"), ((20.0, 3.6, 0.2), "chair"),
    ((23.4, 3.6, 0.2), "plant"), ((25.3, 3.9, 0.15), "bin"), ((26.7, 3.8, 0.2), "bin"),
    # right corridor
    ((29.6, 3.5, 0.15), "bin"), ((29.5, 8.9, 0.15), "bin"), ((29.6, 12.1, 0.15), "bin"),
    ((26.0, 5.0, 0.2), "plant"), ((26.7, 6.1, 0.12), "coat stand"), ((26.1, 8.0, 0.2), "plant"),
    ((26.75, 9.1, 0.15), "bin"), ((26.2, 10.3, 0.2), "plant"),
    # top corridor, outer side
    ((27.2, 13.6, 0.15), "plant"), ((16.3, 13.65, 0.12), "umbrella stand"),
    ((12.55, 13.6, 0.15), "plant"), ((10.8, 13.6, 0.18), "chair"), ((5.0, 13.6, 0.2), "bin"),
    ((2.3, 13.6, 0.15), "bin"),
    # top corridor, inner side
    ((17.2, 10.0, 0.2), "plant"), ((15.45, 10.3, 0.15), "bin"), ((14.3, 10.2, 0.18), "chair"),
    ((11.9, 10.0, 0.15), "bin"), ((8.3, 10.1, 0.2), "plant"), ((6.5, 10.0, 0.22), "plant"),
    ((3.9, 10.3, 0.15), "plant"),
    # left corridor
    ((0.4, 11.0, 0.12), "coat stand"), ((0.35, 10.3, 0.1), "extinguisher"),
    ((0.45, 8.8, 0.15), "plant"), ((0.35, 7.0, 0.15), "bin"), ((0.4, 4.1, 0.15), "bin"),
    ((3.9, 8.2, 0.2), "plant"), ((3.8, 7.0, 0.12), "sign"), ((3.9, 5.0, 0.15), "bin"),
)

#: Offices behind the open doorways of :func:`corridor_world` (besides rooms A, B and C):
#: ``(x0, y0, x1, y1, side)``, the box and which of its sides is the corridor wall (``"top"``,
#: ``"bottom"``), left out because the wall profile already has it, with its doorway.
_CORRIDOR_ROOMS = (
    (6.0, 14.0, 8.9, 17.0, "bottom"), (18.0, 14.0, 20.8, 16.5, "bottom"),
    (20.0, -3.0, 22.3, 0.0, "top"), (26.2, -2.5, 28.4, 0.0, "top"),
    (5.1, 4.5, 7.4, 7.0, "bottom"), (20.9, 4.5, 23.4, 7.0, "bottom"),
    (19.6, 7.5, 22.2, 9.5, "top"), (22.9, 7.5, 25.2, 9.5, "top"),
)

#: The doorway gaps of :func:`corridor_world`'s wall profiles, ``(axis, at, c0, c1)``; their ends
#: are the jambs (A, B and C first). Each has at least 1 m of plain wall on either side.
_CORRIDOR_DOORWAYS = (
    ("x", 0.0, 9.0, 10.0), ("x", 0.0, 15.5, 16.5), ("x", 14.0, 22.0, 23.0),
    ("x", 14.0, 6.5, 7.5), ("x", 14.0, 18.6, 19.6), ("x", 0.0, 20.6, 21.6),
    ("x", 0.0, 26.6, 27.6), ("x", 4.5, 5.7, 6.7), ("x", 4.5, 21.7, 22.7),
    ("x", 9.5, 20.6, 21.6), ("x", 9.5, 23.5, 24.5),
)

#: Railing of :func:`corridor_world`: ``_N_POLES`` poles of radius ``_POLE_RADIUS`` (m), 1 m apart.
_N_POLES, _POLE_RADIUS = 10, 0.05


def corridor_world(*, n_people: int = 3, seed: int = 0) -> World:
    """The paper-like indoor environment: a loop of corridors around a block with an atrium.

    Layout (world frame, metres; the robot's route runs counter-clockwise along the corridors'
    middle, starting in the main corridor heading +x):

    * outer walls ``[0, 30] x [0, 14]``; inner block ``[4.5, 25.5] x [4.5, 9.5]``, so every
      corridor is 4.5 m wide; the route runs 2 m from the outer walls;
    * two doorways in the main corridor's outer wall, ``x in [9, 10]`` and ``[15.5, 16.5]``, each
      opening into a room (the jambs are the planted foreground edges), a third doorway in the top
      corridor at ``x in [22, 23]``, and eight more 1 m doorways into offices (two in the top
      corridor's outer wall, two in the main corridor's beyond the railing, four in the inner
      block), each with at least 1 m of plain wall either side so its jambs stand out;
    * an atrium notch ``[8, 18] x [4.5, 8.5]`` in the inner block, open to the main corridor behind
      a railing of 10 poles (radius 0.05 m, 1 m apart at ``y = 4.5``), the paper's false-match
      offenders. That stretch is kept as the paper's Figure 7 shows it (poles, two doorways, the
      support column, one bin), so there the evenly spaced poles are about half a scan's points;
    * a support column (radius 0.3 m) at ``(13, 3.5)`` in front of the railing;
    * elsewhere an office corridor's clutter at irregular spacing, so that places differ (see
      ``_CORRIDOR_WALLS``): 22 pilasters (0.5 m wide, 0.2 m deep), 11 door recesses (0.9 m wide,
      0.25 m deep), built-in cabinets, lockers, a radiator and a vending machine along the walls
      (their occluding sides are foreground edges), two free-standing boxes, and 42 round objects
      (a pillar, bins, plants, chairs, signs, coat and umbrella stands, extinguishers), all clear
      of the walls, the robot's weave and the people's lanes;
    * ``n_people`` people walking round lanes 0.8-0.9 m either side of the robot's route, at
      1.0-1.5 m/s, in either direction, half of them as two legs.

    With the default :class:`LaserModel` and :func:`~mcsmatch.extraction.extract_features`, a
    scan of ``simulate_run(seed=0)`` carries 13 foreground points and edges (median; mean 13.4,
    10th-90th percentile 10-16) and 8 lines; the paper's scans had about 20 features. A pole of
    radius 0.05 m (a 10 cm railing post) is hit by two 0.5 degree beams, which the extraction
    needs for a point, out to about 5.7 m (0.04 m: 4.6 m). A thicker pole was preferred to a
    beam-divergence model: ray casting stays exact and :func:`visible_landmarks` stays the truth.
    Denser clutter than this does not give more: objects then occlude one another and cut the
    walls into clusters too short for edges and lines.

    Parameters
    ----------
    n_people : int
        Number of people (>= 0).
    seed : int
        Seeds the people's lanes, directions, speeds, phases and body shapes (>= 0). The static
        layout does not depend on it.

    Returns
    -------
    World
        With ``jambs`` (the 22 doorway jambs, doorways A, B and C first) and ``route`` set.

    Examples
    --------
    >>> w = corridor_world(seed=0)
    >>> len(w.circle_indices("pole")), w.jambs.shape, w.people_at(0.0).shape[1]
    (10, (22, 2), 3)
    """
    if not isinstance(n_people, (int, np.integer)) or n_people < 0:
        raise ScanError(f"n_people must be a non-negative integer, got {n_people!r}")
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ScanError(f"seed must be a non-negative integer, got {seed!r}")
    walls: list = []
    for profile in _CORRIDOR_WALLS:
        walls += _axis_wall(*profile)
    walls += [
        # room A behind doorway A, room B behind doorway B, room C behind doorway C
        [[8.0, 0.0], [8.0, -3.0]], [[8.0, -3.0], [11.5, -3.0]], [[11.5, -3.0], [11.5, 0.0]],
        [[14.5, 0.0], [14.5, -3.5]], [[14.5, -3.5], [18.5, -3.5]], [[18.5, -3.5], [18.5, 0.0]],
        [[21.0, 14.0], [21.0, 17.0]], [[21.0, 17.0], [24.5, 17.0]], [[24.5, 17.0], [24.5, 14.0]],
        # the atrium notch [8, 18] x [4.5, 8.5], open to the main corridor
        [[8.0, 4.5], [8.0, 8.5]], [[8.0, 8.5], [18.0, 8.5]], [[18.0, 8.5], [18.0, 4.5]],
    ]
    for x0, y0, x1, y1, open_side in _CORRIDOR_ROOMS:
        walls += [s for s in _box(x0, y0, x1, y1) if not _on_side(s, x0, y0, x1, y1, open_side)]
    walls += _box(9.5, 13.45, 10.3, 13.95)  # a box against the top wall
    walls += _box(15.4, 13.6, 15.75, 13.95)  # a water cooler in the top corridor
    walls += _box(29.45, 6.0, 29.95, 7.0)  # a cabinet in the right corridor
    circles = [[8.5 + k, 4.5, _POLE_RADIUS] for k in range(_N_POLES)]
    labels = ["pole"] * _N_POLES
    for xyr, label in _CORRIDOR_CLUTTER:
        circles.append(list(xyr))
        labels.append(label)
    jambs = [[c, at] for _, at, c0, c1 in _CORRIDOR_DOORWAYS for c in (c0, c1)]

    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x50E0]))
    route = np.array(_CORRIDOR_ROUTE)
    centre = route.mean(axis=0)
    people = []
    for k in range(int(n_people)):
        offset = 0.9 if rng.random() < 0.5 else -0.8  # outer or inner lane
        lane = route + np.sign(route - centre) * offset
        if rng.random() < 0.5:
            lane = lane[::-1]
        perimeter = float(np.sum(np.hypot(*np.diff(np.vstack([lane, lane[:1]]), axis=0).T)))
        people.append(Person(waypoints=lane, speed=float(rng.uniform(1.0, 1.5)),
                             phase=float(rng.uniform(0.0, perimeter)), closed=True,
                             legs=bool(k % 2 == 1)))
    return World(walls=walls, circles=circles, circle_labels=tuple(labels), people=tuple(people),
                 jambs=jambs, route=route, route_corner_radius=1.2, name="corridor")


# ------------------------------------------------------------------------------------------
# ray casting
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False, slots=True)
class RayHits:
    """First hits of a fan of rays (see :func:`trace_rays`).

    Attributes
    ----------
    ranges : ndarray, shape (n,)
        Distance (m) to the first hit, ``inf`` where nothing is hit within the maximum range.
    kinds : ndarray, shape (n,)
        ``HIT_NONE``, ``HIT_WALL``, ``HIT_CIRCLE`` (static) or ``HIT_PERSON``.
    indices : ndarray, shape (n,)
        Index of the hit primitive in ``world.walls``, ``world.circles`` or
        ``world.people_at(time)`` according to ``kinds``; -1 for no hit.
    """

    ranges: NDArray[np.float64]
    kinds: NDArray[np.int8]
    indices: NDArray[np.int64]


def _ray_directions(pose: Pose2D, angles: ArrayLike) -> tuple[NDArray, NDArray]:
    a = np.asarray(angles, dtype=np.float64)
    if a.ndim != 1:
        raise ScanError(f"angles must be a 1-D array, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ScanError("angles must be finite")
    world_a = pose.theta + a
    return np.cos(world_a), np.sin(world_a)


def _segment_hits(ox: float, oy: float, dx: NDArray, dy: NDArray,
                  walls: NDArray) -> NDArray[np.float64]:
    """Ray parameters ``(n, W)`` where each ray meets each segment (inf if it does not)."""
    if walls.shape[0] == 0:
        return np.full((dx.size, 0), np.inf)
    px, py = walls[:, 0, 0] - ox, walls[:, 0, 1] - oy
    ex, ey = walls[:, 1, 0] - walls[:, 0, 0], walls[:, 1, 1] - walls[:, 0, 1]
    denom = dx[:, None] * ey[None, :] - dy[:, None] * ex[None, :]  # cross(d, e)
    num_t = px * ey - py * ex  # cross(p - o, e)
    num_u = px[None, :] * dy[:, None] - py[None, :] * dx[:, None]  # cross(p - o, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num_t[None, :] / denom
        u = num_u / denom
    ok = (denom != 0.0) & (t > _EPS_T) & (u >= 0.0) & (u <= 1.0)
    return np.where(ok, t, np.inf)


def _first_wall_hits(ox: float, oy: float, world_angles: NDArray, dx: NDArray, dy: NDArray,
                     walls: NDArray) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Nearest wall hit ``(n,)`` (inf if none) and its wall index ``(n,)`` (-1) for each ray.

    Same numbers as the row minimum of :func:`_segment_hits` (the same arithmetic per ray-wall
    pair; ties go to the lowest wall index), but only for the pairs that can meet: a segment not
    through the sensor subtends an angle below pi, and a ray can only hit it if the ray's
    direction lies within that angle (widened by 1e-9 rad for rounding). Rays are sorted by
    direction and each wall's rays found by binary search, so the cost is O(W log n + n log n +
    P) for the P ray-wall crossings (about 10 per ray in the corridor) instead of O(n W).
    """
    n, n_w = dx.size, walls.shape[0]
    best = np.full(n, np.inf)
    best_wall = np.full(n, -1, dtype=np.int64)
    if n == 0 or n_w == 0:
        return best, best_wall
    two_pi = 2.0 * math.pi
    wrapped = np.mod(world_angles + math.pi, two_pi) - math.pi  # [-pi, pi)
    order = np.argsort(wrapped, kind="stable")
    ws = wrapped[order]
    p1x, p1y = walls[:, 0, 0] - ox, walls[:, 0, 1] - oy
    p2x, p2y = walls[:, 1, 0] - ox, walls[:, 1, 1] - oy
    span = np.arctan2(p1x * p2y - p1y * p2x, p1x * p2x + p1y * p2y)  # signed angle p1 -> p2
    start = np.where(span >= 0.0, np.arctan2(p1y, p1x), np.arctan2(p2y, p2x))
    eps = 1e-9
    s0 = start - eps
    e0 = start + np.abs(span) + eps
    low = s0 < -math.pi
    s0, e0 = np.where(low, s0 + two_pi, s0), np.where(low, e0 + two_pi, e0)
    lo1 = np.searchsorted(ws, s0, side="left")
    hi1 = np.searchsorted(ws, np.minimum(e0, math.pi), side="right")
    hi2 = np.where(e0 > math.pi, np.searchsorted(ws, e0 - two_pi, side="right"), 0)
    lo2 = np.zeros(n_w, dtype=np.int64)
    through = np.abs(span) > math.pi - 1e-6  # the sensor is on the segment: try every ray
    lo1, hi1, hi2 = np.where(through, 0, lo1), np.where(through, n, hi1), np.where(through, 0, hi2)
    lo = np.concatenate([lo1, lo2])
    cnt = np.maximum(np.concatenate([hi1, hi2]) - lo, 0)
    total = int(cnt.sum())
    if total == 0:
        return best, best_wall
    wall = np.repeat(np.concatenate([np.arange(n_w), np.arange(n_w)]), cnt)
    first = np.repeat(np.cumsum(cnt) - cnt, cnt)
    ray = order[np.repeat(lo, cnt) + np.arange(total) - first]
    px, py = p1x[wall], p1y[wall]
    ex = walls[wall, 1, 0] - walls[wall, 0, 0]
    ey = walls[wall, 1, 1] - walls[wall, 0, 1]
    rdx, rdy = dx[ray], dy[ray]
    denom = rdx * ey - rdy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (px * ey - py * ex) / denom
        u = (px * rdy - py * rdx) / denom
    ok = (denom != 0.0) & (t > _EPS_T) & (u >= 0.0) & (u <= 1.0)
    ray, wall, t = ray[ok], wall[ok], t[ok]
    np.minimum.at(best, ray, t)
    tie = t == best[ray]
    best_wall_big = np.full(n, np.iinfo(np.int64).max, dtype=np.int64)
    np.minimum.at(best_wall_big, ray[tie], wall[tie])
    best_wall = np.where(np.isfinite(best), best_wall_big, -1)
    return best, best_wall


def _circle_hits(ox: float, oy: float, dx: NDArray, dy: NDArray,
                 circles: NDArray) -> NDArray[np.float64]:
    """Ray parameters ``(n, C)`` of the first crossing of each circle (inf if missed)."""
    if circles.shape[0] == 0:
        return np.full((dx.size, 0), np.inf)
    fx, fy = ox - circles[:, 0], oy - circles[:, 1]
    b = dx[:, None] * fx[None, :] + dy[:, None] * fy[None, :]
    c = fx * fx + fy * fy - circles[:, 2] ** 2
    disc = b * b - c[None, :]
    sq = np.sqrt(np.maximum(disc, 0.0))
    t1, t2 = -b - sq, -b + sq
    t = np.where(t1 > _EPS_T, t1, np.where(t2 > _EPS_T, t2, np.inf))
    return np.where(disc >= 0.0, t, np.inf)


def trace_rays(world: World, origin_pose: Pose2D, angles: ArrayLike, *, time: float = 0.0,
               max_range: float = math.inf) -> RayHits:
    """Cast rays from a sensor pose and report the first primitive each one hits.

    Parameters
    ----------
    world : World
    origin_pose : Pose2D
        Sensor pose ``T_world_sensor``.
    angles : array_like, shape (n,)
        Beam angles (rad) in the sensor frame (0 ahead, counter-clockwise positive).
    time : float
        Time (s) at which the people are placed.
    max_range : float
        Hits at or beyond this distance (m) count as no hit.

    Returns
    -------
    RayHits

    Notes
    -----
    Closed-form ray-segment (2x2 cross products) and ray-circle (quadratic) intersections, with no
    Python loop over beams or primitives. Walls: only the ray-wall pairs whose directions can meet
    (each wall's angular span, found by binary search over the sorted rays), O(W log n + P) for P
    crossings; circles and people: ``(n, C + K)`` arrays, O(n (C + K)), leaving out circles
    behind the sensor when the rays span at most pi. Walls are opaque from both sides; a ray
    starting inside a circle hits its far side.
    """
    if not isinstance(world, World):
        raise ScanError(f"world must be a World, got {type(world).__name__}")
    if not isinstance(origin_pose, Pose2D):
        raise ScanError(f"origin_pose must be a Pose2D, got {type(origin_pose).__name__}")
    max_range = float(max_range)
    if not max_range > 0:
        raise ScanError(f"max_range must be positive, got {max_range}")
    dx, dy = _ray_directions(origin_pose, angles)
    ox, oy = origin_pose.x, origin_pose.y
    people = world.people_at(time)
    circle_ids = np.arange(world.circles.shape[0])
    a = np.asarray(angles, dtype=np.float64)
    if a.size and float(a.max() - a.min()) <= math.pi:
        # Every ray is within 90 degrees of the middle direction u, so a hit q has (q - o).u >= 0:
        # circles wholly behind the sensor cannot be hit and are left out (exact). The tolerance
        # covers rounding of the boundary rays' directions.
        mid = origin_pose.theta + 0.5 * (float(a.max()) + float(a.min()))
        ux, uy = math.cos(mid), math.sin(mid)
        c_ahead = ((world.circles[:, 0] - ox) * ux + (world.circles[:, 1] - oy) * uy
                   + world.circles[:, 2])
        circle_ids = circle_ids[c_ahead >= -1e-9]
    t_wall, wall_index = _first_wall_hits(ox, oy, origin_pose.theta + a, dx, dy, world.walls)
    t_all = np.hstack([t_wall[:, None], _circle_hits(ox, oy, dx, dy, world.circles[circle_ids]),
                       _circle_hits(ox, oy, dx, dy, people)])
    n = dx.size
    col = np.argmin(t_all, axis=1)
    ranges = t_all[np.arange(n), col]
    hit = ranges < max_range
    ranges = np.where(hit, ranges, np.inf)
    n_c = circle_ids.size
    kinds = np.where(col == 0, HIT_WALL, np.where(col <= n_c, HIT_CIRCLE, HIT_PERSON))
    index = np.concatenate([[-1], circle_ids, np.arange(people.shape[0])])[col]
    index = np.where(col == 0, wall_index, index)
    kinds = np.where(hit, kinds, HIT_NONE).astype(np.int8)
    index = np.where(hit, index, -1).astype(np.int64)
    return RayHits(ranges, kinds, index)


def raycast(world: World, origin_pose: Pose2D, angles: ArrayLike, *, time: float = 0.0,
            max_range: float = math.inf) -> NDArray[np.float64]:
    """Exact noiseless ranges ``(n,)`` (m) from a sensor pose, ``inf`` where nothing is hit.

    Parameters are those of :func:`trace_rays`; this returns its ``ranges``. Walls, static
    circles and the people at ``time`` all occlude. O(n (W + C + K)), vectorised.

    Examples
    --------
    >>> w = World(walls=[[[5.0, -9.0], [5.0, 9.0]]], circles=[[2.0, 0.0, 0.5]],
    ...           circle_labels=("column",))
    >>> raycast(w, Pose2D(), [0.0, math.pi / 4, math.pi]).round(6)
    array([1.5     , 7.071068,      inf])
    """
    return trace_rays(world, origin_pose, angles, time=time, max_range=max_range).ranges


# ------------------------------------------------------------------------------------------
# the laser
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class LaserModel:
    """A 2D scanning laser like the paper's (§2): 180 degrees at 0.5 degrees, 30 m, 2 Hz.

    Parameters
    ----------
    fov : float
        Field of view (rad), centred on the x axis; ``0 < fov <= 2 pi`` and a whole multiple of
        ``resolution``. Beams are spread inclusively: the first at ``-fov/2``, the last at
        ``+fov/2`` (361 beams by default).
    resolution : float
        Angular step between beams (rad).
    max_range : float
        Maximum range (m); nothing hit within it reads as ``max_range`` ("no return").
    range_sigma : float
        Standard deviation (m) of the additive Gaussian range noise.
    dropout : float
        Probability in ``[0, 1]`` that a beam reads "no return" whatever it hit.
    rate_hz : float
        Scan rate (Hz); :func:`simulate_run` takes a scan every ``1 / rate_hz`` seconds.
    """

    fov: float = math.pi
    resolution: float = math.radians(0.5)
    max_range: float = 30.0
    range_sigma: float = 0.01
    dropout: float = 0.0
    rate_hz: float = 2.0

    def __post_init__(self) -> None:
        fov = _check_finite("LaserModel.fov", self.fov, positive=True)
        res = _check_finite("LaserModel.resolution", self.resolution, positive=True)
        if fov > 2.0 * math.pi + 1e-12:
            raise ScanError(f"LaserModel.fov must be at most 2 pi, got {fov}")
        steps = fov / res
        if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
            raise ScanError(f"LaserModel.fov ({fov}) must be a whole multiple of the "
                            f"resolution ({res})")
        _check_finite("LaserModel.max_range", self.max_range, positive=True)
        _check_finite("LaserModel.range_sigma", self.range_sigma, nonnegative=True)
        _check_finite("LaserModel.rate_hz", self.rate_hz, positive=True)
        d = _check_finite("LaserModel.dropout", self.dropout)
        if not 0.0 <= d <= 1.0:
            raise ScanError(f"LaserModel.dropout must be in [0, 1], got {d}")

    @property
    def n_beams(self) -> int:
        """Number of beams (361 by default)."""
        return int(round(self.fov / self.resolution)) + 1

    @property
    def angles(self) -> NDArray[np.float64]:
        """Beam angles ``(n,)`` (rad) in the sensor frame, ``-fov/2 .. +fov/2`` inclusive."""
        return np.linspace(-self.fov / 2.0, self.fov / 2.0, self.n_beams)

    @property
    def period(self) -> float:
        """Time between scans (s)."""
        return 1.0 / self.rate_hz


def render_scan(world: World, pose: Pose2D, laser: LaserModel | None = None, *,
                time: float = 0.0, rng: np.random.Generator | int | None = None,
                index: int = -1, odometry: Pose2D | None = None) -> Scan:
    """A noisy laser scan of ``world`` from sensor pose ``pose`` at ``time``.

    Parameters
    ----------
    world : World
    pose : Pose2D
        True sensor pose ``T_world_sensor``; stored as the scan's ``true_pose``.
    laser : LaserModel, optional
        Defaults to ``LaserModel()``.
    time : float
        Simulation time (s): places the people and becomes the scan's ``timestamp``.
    rng : Generator or int, optional
        Noise source (or its seed). ``None`` draws fresh OS entropy (not reproducible).
    index : int
        Scan index in its run.
    odometry : Pose2D, optional
        Odometry pose to attach to the scan.

    Returns
    -------
    Scan
        ``laser.n_beams`` readings: exact range plus ``N(0, range_sigma^2)``, clipped at 0;
        "no return" (nothing within range, a noisy reading at/above it, or a dropout) reads
        exactly ``laser.max_range``, and ``Scan.max_range = laser.max_range``.

    Notes
    -----
    Every call draws exactly ``2 n`` numbers from ``rng`` (n normals, n uniforms), whatever is
    hit, so runs stay aligned across worlds. See :func:`trace_rays` for the cost; about 0.6 ms
    for a corridor scan (248 walls, 52 circles).
    """
    laser = LaserModel() if laser is None else laser
    if not isinstance(laser, LaserModel):
        raise ScanError(f"laser must be a LaserModel, got {type(laser).__name__}")
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    time = _check_finite("time", time)
    angles = laser.angles
    exact = raycast(world, pose, angles, time=time, max_range=laser.max_range)
    noise = rng.normal(0.0, 1.0, angles.size) * laser.range_sigma
    drop = rng.random(angles.size) < laser.dropout
    ranges = np.maximum(exact + noise, 0.0)
    ranges = np.where(~np.isfinite(exact) | (ranges >= laser.max_range) | drop,
                      laser.max_range, ranges)
    return Scan(ranges=ranges, angles=angles, timestamp=time, odometry=odometry,
                true_pose=pose, max_range=laser.max_range, index=int(index))


# ------------------------------------------------------------------------------------------
# odometry and runs
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class OdometryModel:
    """Dead reckoning with SydNav-like systematic biases (§2) plus random-walk noise.

    Each true increment between scans, ``T_k^-1 T_k+1 = (dx, dy, dtheta)`` in the robot frame at
    scan ``k``, is reported as::

        translation' = (dx, dy) * wheel_radius_scale + unit(dx, dy) * N(0, sigma_distance^2 * d)
        dtheta'      = dtheta * wheel_radius_scale / wheelbase_scale
                       + N(0, sigma_heading^2 * d + sigma_turn^2 * |dtheta|)

    with ``d = |(dx, dy)|``, and the odometry pose is the product of these increments starting at
    the first true pose. So distance by odometry / true distance ~= ``wheel_radius_scale``, turned
    angle by odometry / true ~= ``wheel_radius_scale / wheelbase_scale`` (a front-wheel driven and
    steered tricycle: ``dtheta = s sin(steer) / wheelbase``), and the noise grows as the square root
    of the distance travelled and the angle turned.

    Parameters
    ----------
    wheel_radius_scale : float
        Assumed / true drive-wheel radius (> 0): scales every distance.
    wheelbase_scale : float
        Assumed / true wheelbase (> 0): divides every rotation.
    sigma_distance : float
        Distance noise (m per sqrt(m) travelled): 1 cm over 1 m, 10 cm over 100 m.
    sigma_heading : float
        Heading noise from travel (rad per sqrt(m)).
    sigma_turn : float
        Heading noise from turning (rad per sqrt(rad)).
    """

    wheel_radius_scale: float = 1.015
    wheelbase_scale: float = 0.985
    sigma_distance: float = 0.01
    sigma_heading: float = 0.002
    sigma_turn: float = 0.01

    def __post_init__(self) -> None:
        for name in ("wheel_radius_scale", "wheelbase_scale"):
            _check_finite(f"OdometryModel.{name}", getattr(self, name), positive=True)
        for name in ("sigma_distance", "sigma_heading", "sigma_turn"):
            _check_finite(f"OdometryModel.{name}", getattr(self, name), nonnegative=True)

    def integrate(self, true_poses: list[Pose2D],
                  rng: np.random.Generator | int | None = None) -> list[Pose2D]:
        """Odometry poses (one per true pose) for a sequence of true poses ``T_world_robot``.

        Draws exactly two normals per increment. O(len(true_poses)).
        """
        rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        if not true_poses:
            return []
        k, w = self.wheel_radius_scale, self.wheelbase_scale
        odo = [true_poses[0]]
        for a, b in zip(true_poses[:-1], true_poses[1:], strict=True):
            inc = a.inv() @ b
            d = inc.distance
            n_d, n_h = rng.normal(0.0, 1.0, 2)
            ux, uy = (inc.x / d, inc.y / d) if d > 0 else (0.0, 0.0)
            e_d = n_d * self.sigma_distance * math.sqrt(d)
            e_h = n_h * math.sqrt(self.sigma_heading ** 2 * d
                                  + self.sigma_turn ** 2 * abs(inc.theta))
            step = Pose2D(inc.x * k + ux * e_d, inc.y * k + uy * e_d, inc.theta * k / w + e_h)
            odo.append(odo[-1] @ step)
        return odo


@dataclass(frozen=True, eq=False)
class SimulatedRun:
    """A simulated run: the world, the laser and the scans with their poses.

    Attributes
    ----------
    world : World
    laser : LaserModel
    scans : list of Scan
        In time order; each has ``index``, ``timestamp`` (s, ``index / rate_hz``), ``true_pose``
        (``T_world_robot``) and ``odometry`` (``T_odom_robot``, equal to the first true pose at
        scan 0).
    odometry_model : OdometryModel
    seed : int
    """

    world: World
    laser: LaserModel
    scans: list[Scan]
    odometry_model: OdometryModel = field(default_factory=OdometryModel)
    seed: int = 0

    def __len__(self) -> int:
        return len(self.scans)

    @property
    def true_poses(self) -> list[Pose2D]:
        """Ground-truth poses ``T_world_robot``, one per scan."""
        return [s.true_pose for s in self.scans]

    @property
    def odometry_poses(self) -> list[Pose2D]:
        """Odometry poses, one per scan."""
        return [s.odometry for s in self.scans]

    @property
    def timestamps(self) -> NDArray[np.float64]:
        """``(N,)`` scan times (s)."""
        return np.array([s.timestamp for s in self.scans])

    def positions(self) -> NDArray[np.float64]:
        """``(N, 2)`` true positions (m) in the world frame."""
        return np.array([[p.x, p.y] for p in self.true_poses]).reshape(-1, 2)


class _Route:
    """A closed polygon with rounded corners as constant-curvature pieces, by arc length."""

    def __init__(self, vertices: NDArray, radius: float) -> None:
        v = np.asarray(vertices, dtype=np.float64)
        m = v.shape[0]
        u = np.roll(v, -1, axis=0) - v  # edge i from v[i] to v[i+1]
        lengths = np.hypot(u[:, 0], u[:, 1])
        if np.any(lengths <= 0):
            raise ScanError("World.route has repeated vertices")
        u = u / lengths[:, None]
        heading = np.arctan2(u[:, 1], u[:, 0])
        turn = np.array([math.remainder(heading[i] - heading[i - 1], 2 * math.pi)
                         for i in range(m)])  # turn at vertex i, from edge i-1 to edge i
        tangent = radius * np.tan(np.abs(turn) / 2.0)
        pieces = []  # (start point, start heading, curvature, length)
        for i in range(m):
            j = (i + 1) % m
            line_len = lengths[i] - tangent[i] - tangent[j]
            if line_len < -1e-9:
                raise ScanError("World.route_corner_radius is too large for the route's edges")
            start = v[i] + u[i] * tangent[i]
            pieces.append((start, heading[i], 0.0, max(line_len, 0.0)))
            if abs(turn[j]) > 1e-12:
                pieces.append((v[j] - u[i] * tangent[j], heading[i],
                               math.copysign(1.0 / radius, turn[j]), radius * abs(turn[j])))
        self._p0 = np.array([p[0] for p in pieces])
        self._h0 = np.array([p[1] for p in pieces])
        self._kappa = np.array([p[2] for p in pieces])
        lens = np.array([p[3] for p in pieces])
        self._s0 = np.concatenate([[0.0], np.cumsum(lens)[:-1]])
        self.length = float(lens.sum())

    def at(self, s: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Position ``(n, 2)`` (m), heading (rad) and curvature (1/m) at arc lengths ``s`` (m)."""
        s = np.mod(np.asarray(s, dtype=np.float64), self.length)
        i = np.clip(np.searchsorted(self._s0, s, side="right") - 1, 0, self._s0.size - 1)
        ds = s - self._s0[i]
        k, h0, p0 = self._kappa[i], self._h0[i], self._p0[i]
        h = h0 + k * ds
        straight = k == 0.0
        safe_k = np.where(straight, 1.0, k)
        px = np.where(straight, p0[:, 0] + ds * np.cos(h0),
                      p0[:, 0] + (np.sin(h) - np.sin(h0)) / safe_k)
        py = np.where(straight, p0[:, 1] + ds * np.sin(h0),
                      p0[:, 1] - (np.cos(h) - np.cos(h0)) / safe_k)
        return np.column_stack([px, py]), h, k


#: Wavelength (m) of the robot's sideways weave about its route. It is not commensurate with the
#: corridor loop, so a second lap sees places from slightly new viewpoints.
_WEAVE_WAVELENGTH = 9.7


def route_poses(world: World, arc_lengths: ArrayLike, *,
                weave_amplitude: float = 0.2) -> list[Pose2D]:
    """True robot poses ``T_world_robot`` at the given arc lengths (m) along ``world.route``.

    The robot follows the rounded route offset sideways by
    ``weave_amplitude * sin(2 pi s / 9.7 m)`` (left positive), heading along its own path.
    """
    amp = _check_finite("weave_amplitude", weave_amplitude, nonnegative=True)
    xy, theta = _weaved_path(world, arc_lengths, amp)
    return [Pose2D(float(x), float(y), float(t)) for (x, y), t in zip(xy, theta, strict=True)]


def _weaved_path(world: World, arc_lengths: ArrayLike,
                 amp: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Positions ``(n, 2)`` and headings ``(n,)`` of the weaving robot at route arc lengths."""
    if world.route is None:
        raise ScanError(f"world {world.name!r} has no route for the robot to follow")
    if amp >= world.route_corner_radius:
        raise ScanError("weave_amplitude must be smaller than the route's corner radius")
    route = _Route(world.route, world.route_corner_radius)
    s = np.asarray(arc_lengths, dtype=np.float64).reshape(-1)
    pos, h, k = route.at(s)
    w = 2.0 * math.pi / _WEAVE_WAVELENGTH
    off, doff = amp * np.sin(w * s), amp * w * np.cos(w * s)
    normal = np.column_stack([-np.sin(h), np.cos(h)])
    xy = pos + normal * off[:, None]
    theta = h + np.arctan2(doff, 1.0 - k * off)
    return xy, theta


def _distance_to_arc_length(world: World, distances: NDArray, amp: float) -> NDArray:
    """Route arc lengths (m) at which the weaving robot has travelled ``distances`` (m).

    The weave and the corners change the robot's path length relative to the route's, so the
    robot's own path is sampled every 5 mm and inverted by linear interpolation (error < 1e-5 m).
    """
    top = float(np.max(distances)) if distances.size else 0.0
    grid_max = 1.5 * top + 1.0  # the weaving path is at most ~1.25x the route's length
    grid = np.arange(int(grid_max / 0.005) + 2) * 0.005  # fixed nodes: runs share prefixes
    xy, _ = _weaved_path(world, grid, amp)
    travelled = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    return np.interp(distances, travelled, grid)


def simulate_run(*, seed: int = 0, n_scans: int | None = None, world: World | None = None,
                 laser: LaserModel | None = None, odometry: OdometryModel | None = None,
                 speed: float = 0.4, weave_amplitude: float = 0.2,
                 progress: Callable[[int, int], None] | None = None) -> SimulatedRun:
    """Drive a robot around ``world.route`` and record noisy scans, true poses and odometry.

    Parameters
    ----------
    seed : int
        Seeds everything random (>= 0): the people of the default world, the range noise and
        dropouts, the odometry noise (independent streams, so the first scans of a run do not
        depend on ``n_scans``).
    n_scans : int, optional
        Number of scans (>= 1); default: two laps of the route (701 scans for the corridor at the
        default speed and rate).
    world : World, optional
        Default ``corridor_world(seed=seed)``. It must have a ``route``.
    laser : LaserModel, optional
        Default ``LaserModel()`` (2 Hz).
    odometry : OdometryModel, optional
        Default ``OdometryModel()``.
    speed : float
        Robot speed along the route (m/s, > 0); scans are ``speed / rate_hz`` apart (0.2 m by
        default).
    weave_amplitude : float
        Sideways weave (m) about the route, so revisits see places from slightly new viewpoints.
    progress : callable, optional
        Called as ``progress(done, total)`` after each rendered scan (the CLI draws a progress
        line with it; the library itself never prints).

    Returns
    -------
    SimulatedRun

    Notes
    -----
    ``n_scans`` times :func:`render_scan`; about 0.6 s for the default 701-scan run (two laps
    of the corridor).
    """
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ScanError(f"seed must be a non-negative integer, got {seed!r}")
    world = corridor_world(seed=int(seed)) if world is None else world
    laser = LaserModel() if laser is None else laser
    odometry = OdometryModel() if odometry is None else odometry
    if not isinstance(world, World):
        raise ScanError(f"world must be a World, got {type(world).__name__}")
    speed = _check_finite("speed", speed, positive=True)
    if world.route is None:
        raise ScanError(f"world {world.name!r} has no route for the robot to follow")
    amp = _check_finite("weave_amplitude", weave_amplitude, nonnegative=True)
    step = speed / laser.rate_hz
    if n_scans is None:
        two_laps = 2.0 * _Route(world.route, world.route_corner_radius).length
        grid = np.linspace(0.0, two_laps, int(two_laps / 0.005) + 2)
        xy, _ = _weaved_path(world, grid, amp)
        n_scans = int(np.sum(np.hypot(*np.diff(xy, axis=0).T)) / step) + 1
    if not isinstance(n_scans, (int, np.integer)) or n_scans < 1:
        raise ScanError(f"n_scans must be a positive integer, got {n_scans!r}")
    laser_ss, odo_ss = np.random.SeedSequence([int(seed), 0x5CA4]).spawn(2)
    laser_rng, odo_rng = np.random.default_rng(laser_ss), np.random.default_rng(odo_ss)
    times = np.arange(n_scans) * laser.period
    arc = _distance_to_arc_length(world, times * speed, amp)
    true = route_poses(world, arc, weave_amplitude=amp)
    odo = odometry.integrate(true, odo_rng)
    scans = []
    for i, (t, pose, o) in enumerate(zip(times, true, odo, strict=True)):
        scans.append(render_scan(world, pose, laser, time=float(t), rng=laser_rng, index=i,
                                 odometry=o))
        if progress is not None:
            progress(i + 1, n_scans)
    logger.debug("simulated %d scans, %.1f m, seed %d", n_scans, step * (n_scans - 1), seed)
    return SimulatedRun(world=world, laser=laser, scans=scans, odometry_model=odometry,
                        seed=int(seed))


# ------------------------------------------------------------------------------------------
# ground truth
# ------------------------------------------------------------------------------------------
def visible_landmarks(world: World, pose: Pose2D, laser: LaserModel | None = None, *,
                      time: float = 0.0, edge_jump: float = 0.3) -> dict[str, NDArray]:
    """Ground truth: which static circles, people and wall end points the laser sees from ``pose``.

    Parameters
    ----------
    world : World
    pose : Pose2D
        Sensor pose ``T_world_sensor``.
    laser : LaserModel, optional
        Field of view, beam angles and range (default ``LaserModel()``); noise is not used.
    time : float
        Time (s) at which people are placed (they occlude).
    edge_jump : float
        Range jump (m) beside an end point that makes it a foreground edge.

    Returns
    -------
    dict of str to ndarray
        All positions are in the sensor frame (metres):

        ``circle_indices`` (k,), ``circle_centres`` (k, 2), ``circle_beams`` (k,)
            Static circles that at least one of the laser's beams hits first (a thin pole between
            two beams is not visible), the centres and the number of beams on each.
        ``people_indices`` (m,), ``people_centres`` (m, 2)
            Rows of ``world.people_at(time)`` hit by at least one beam.
        ``endpoint_indices`` (e,), ``endpoint_points`` (e, 2)
            Rows of ``world.endpoints`` within the field of view and range with a clear line of
            sight (the exact ray to the point is not blocked before it).
        ``edge_indices`` (g,), ``edge_points`` (g, 2)
            Visible end points that are foreground edges (§3): on one side the surface continues
            at the point's range, on the other the range jumps by more than ``edge_jump`` (or
            there is no return).
        ``jamb_indices`` (j,), ``jamb_points`` (j, 2), ``jamb_is_edge`` (j,)
            Rows of ``world.jambs`` that are visible end points, and whether each is an edge.

    Notes
    -----
    One fan of ``n_beams`` rays plus three exact rays per end point: O((n + 3E)(W + C + K)).
    """
    laser = LaserModel() if laser is None else laser
    time = _check_finite("time", time)
    edge_jump = _check_finite("edge_jump", edge_jump, positive=True)
    T_sensor_world = pose.inv()
    hits = trace_rays(world, pose, laser.angles, time=time, max_range=laser.max_range)

    def _hit_set(kind: int, centres: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        idx, counts = np.unique(hits.indices[hits.kinds == kind], return_counts=True)
        local = T_sensor_world.apply(centres[idx, :2]) if idx.size else np.zeros((0, 2))
        return idx.astype(np.int64), local, counts.astype(np.int64)

    c_idx, c_loc, c_cnt = _hit_set(HIT_CIRCLE, world.circles)
    p_idx, p_loc, _ = _hit_set(HIT_PERSON, world.people_at(time))

    ends = world.endpoints
    local = T_sensor_world.apply(ends) if ends.shape[0] else np.zeros((0, 2))
    dist = np.hypot(local[:, 0], local[:, 1])
    bearing = np.arctan2(local[:, 1], local[:, 0])
    half = laser.fov / 2.0 + 1e-12
    cand = np.flatnonzero((dist > 0) & (dist < laser.max_range) & (np.abs(bearing) <= half))
    visible = np.zeros(ends.shape[0], dtype=bool)
    edge = np.zeros(ends.shape[0], dtype=bool)
    if cand.size:
        d = dist[cand]
        delta = 2e-4  # rad either side of the point
        b = bearing[cand]
        rays = np.concatenate([b, b - delta, b + delta])
        r = raycast(world, pose, rays, time=time, max_range=laser.max_range)
        r0, r_minus, r_plus = np.split(r, 3)
        vis = r0 >= d * (1.0 - 1e-9) - 1e-9
        tol = np.maximum(0.05, 0.02 * d)
        near_minus, near_plus = np.abs(r_minus - d) <= tol, np.abs(r_plus - d) <= tol
        far_minus, far_plus = r_minus > d + edge_jump, r_plus > d + edge_jump
        is_edge = vis & ((near_minus & far_plus) | (near_plus & far_minus))
        visible[cand] = vis
        edge[cand] = is_edge
    e_idx, g_idx = np.flatnonzero(visible), np.flatnonzero(edge)

    j_idx, j_edge = [], []
    for j, p in enumerate(world.jambs):
        k = int(np.argmin(np.hypot(*(ends - p).T)))
        if visible[k]:
            j_idx.append(j)
            j_edge.append(bool(edge[k]))
    j_idx_arr = np.array(j_idx, dtype=np.int64)
    j_loc = (T_sensor_world.apply(world.jambs[j_idx_arr]) if j_idx_arr.size
             else np.zeros((0, 2)))
    return {
        "circle_indices": c_idx, "circle_centres": c_loc, "circle_beams": c_cnt,
        "people_indices": p_idx, "people_centres": p_loc,
        "endpoint_indices": e_idx.astype(np.int64), "endpoint_points": local[e_idx],
        "edge_indices": g_idx.astype(np.int64), "edge_points": local[g_idx],
        "jamb_indices": j_idx_arr, "jamb_points": j_loc,
        "jamb_is_edge": np.array(j_edge, dtype=bool),
    }


# ------------------------------------------------------------------------------------------
# objects: model instances at known poses (issue 11, item 5)
# ------------------------------------------------------------------------------------------
#: Extra margin (m) on the clearance test against obstacle points sampled 1 cm apart.
_OBSTACLE_SLACK = 0.005


def _sample_walls(walls: NDArray[np.float64], spacing: float) -> NDArray[np.float64]:
    """Points ``(m, 2)`` along every wall segment, at most ``spacing`` (m) apart, ends included."""
    pts = [np.zeros((0, 2))]
    for a, b in walls:
        n = max(2, int(math.ceil(float(np.hypot(*(b - a))) / spacing)) + 1)
        t = np.linspace(0.0, 1.0, n)[:, None]
        pts.append(a + t * (b - a))
    return np.vstack(pts)


def _sample_circles(circles: NDArray[np.float64], spacing: float) -> NDArray[np.float64]:
    """Points ``(m, 2)`` on every circle's rim, at most ``spacing`` (m) apart."""
    pts = []
    for x, y, r in circles:
        n = max(8, int(math.ceil(2 * math.pi * r / spacing)))
        a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
        pts.append(np.column_stack([x + r * np.cos(a), y + r * np.sin(a)]))
    return np.vstack(pts)


def _footprint(outline: NDArray[np.float64], spacing: float = 0.05) -> NDArray[np.float64]:
    """The outline plus a grid of points ``spacing`` (m) apart filling its convex hull."""
    from scipy.spatial import ConvexHull

    hull = outline[ConvexHull(outline).vertices]  # counter-clockwise
    lo, hi = outline.min(axis=0), outline.max(axis=0)
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0], spacing), np.arange(lo[1], hi[1], spacing))
    grid = np.column_stack([gx.ravel(), gy.ravel()])
    edge = np.roll(hull, -1, axis=0) - hull
    rel = grid[:, None, :] - hull[None, :, :]
    inside = np.all(edge[None, :, 0] * rel[..., 1] - edge[None, :, 1] * rel[..., 0] >= 0, axis=1)
    return np.vstack([outline, grid[inside]])


def place_objects(world: World, models, *, per_model: int = 3, seed: int = 0,
                  clearance: float = 0.3, route_clearance: float = 1.1,
                  max_lateral: float = 2.6, max_tries: int = 4000,
                  max_restarts: int = 8) -> World:
    """A copy of ``world`` with ``per_model`` instances of each model placed beside its route.

    Parameters
    ----------
    world : World
        Must have a ``route`` (the robot's); its walls and circles are kept, in order, and the
        objects' sides and round parts are appended (so ``world.walls[:W]`` and
        ``world.circles[:C]`` index as before).
    models : iterable of ObjectModel
        E.g. :func:`mcsmatch.objects.default_database`. Anything with ``name``, ``outline()``
        and ``primitives(T)`` works.
    per_model : int
        Instances of each model (>= 0).
    seed : int
        Seeds the placement (>= 0): the same seed gives the same poses.
    clearance : float
        Least distance (m) from an object's outline to any wall, circle or other object. 0.3 m:
        more than a model's own clearance (0.1 m), so a placed object never looks cluttered, and
        enough for the extraction to separate it from the wall behind it (``C1 + C2 r`` < 0.3 m
        within 5 m).
    route_clearance : float
        Least distance (m) from an object's footprint to the route. 1.1 m clears the robot's
        0.2 m weave and the people's lanes (0.8-0.9 m off the route, 0.2 m wide).
    max_lateral : float
        Objects stand at most this far (m) sideways of the route, in the corridor the route
        runs in (a wall never lies between them and the route).
    max_tries : int
        Random poses tried per object before this placement gives up.
    max_restarts : int
        When an object does not fit (the ones placed before it took its room), the whole
        placement is drawn again from a fresh random stream (``SeedSequence([seed, 0x0B1E,
        k])`` for restart ``k``), at most this many times (>= 0). A seed whose first placement
        succeeds uses the original stream and gives exactly the world it always gave (seeds
        0-11 and 13-30 of :func:`object_world`); seed 12's third table found no room in the
        first placement and is placed by restart 1. 8: restarts are rare (1 of the first 31
        seeds needs one) and each costs about a second.

    Returns
    -------
    World
        With ``objects`` listing each placed instance, its true pose and its primitives.

    Raises
    ------
    ScanError
        Bad arguments, a world without a route, or an object that does not fit after
        ``max_tries`` poses in the first placement and in each of the ``max_restarts``
        restarts (the message names the object and the number of placements tried): the
        objects asked for cannot all stand beside this route, nothing is returned.

    Notes
    -----
    Rejection sampling: a route arc length, a side, a sideways offset and a heading, all
    uniform; kept when the clearances hold for the object's whole footprint (its outline's
    convex hull: nothing stands between a table's legs) and the first wall sideways of the route
    lies behind the object within ``max_lateral + 2 clearance`` (so no object stands in a
    doorway, in a room or in the atrium behind the railing). The objects are placed one after
    another, so an early one can take the only room a later, larger one had: the placement is
    then restarted whole (``max_restarts``) rather than shrinking or skipping an object, so the
    world always has exactly ``per_model`` of each model and the truth counts stay comparable
    between seeds. Deterministic for a seed.
    Distances through KD-trees of the obstacles sampled 1 cm apart: O(max_tries F log M) per
    object in the worst case for F footprint points and M obstacle points.
    """
    if not isinstance(world, World):
        raise ScanError(f"world must be a World, got {type(world).__name__}")
    if world.route is None:
        raise ScanError(f"world {world.name!r} has no route to place objects beside")
    if not isinstance(per_model, (int, np.integer)) or per_model < 0:
        raise ScanError(f"per_model must be a non-negative integer, got {per_model!r}")
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ScanError(f"seed must be a non-negative integer, got {seed!r}")
    clearance = _check_finite("clearance", clearance, nonnegative=True)
    route_clearance = _check_finite("route_clearance", route_clearance, nonnegative=True)
    max_lateral = _check_finite("max_lateral", max_lateral, positive=True)
    for name, value, least in (("max_tries", max_tries, 1), ("max_restarts", max_restarts, 0)):
        if (isinstance(value, bool) or not isinstance(value, (int, np.integer))
                or value < least):
            raise ScanError(f"{name} must be an integer >= {least}, got {value!r}")
    models = list(models)
    failure = ""
    for restart in range(int(max_restarts) + 1):
        key = [int(seed), 0x0B1E] if restart == 0 else [int(seed), 0x0B1E, restart]
        placed, failure = _place_once(world, models, per_model=int(per_model),
                                      rng=np.random.default_rng(np.random.SeedSequence(key)),
                                      clearance=clearance, route_clearance=route_clearance,
                                      max_lateral=max_lateral, max_tries=int(max_tries))
        if placed is not None:
            if restart:
                logger.debug("placement of %r restarted %d time(s): %s", world.name, restart,
                             failure)
            return placed
    raise ScanError(f"could not place a {failure!r} beside the route of {world.name!r} in "
                    f"{max_tries} tries, in each of {int(max_restarts) + 1} placements "
                    f"(clearance {clearance} m)")


def _place_once(world: World, models: list, *, per_model: int, rng: np.random.Generator,
                clearance: float, route_clearance: float, max_lateral: float,
                max_tries: int) -> tuple[World | None, str]:
    """One placement of :func:`place_objects` from ``rng``: ``(world, "")``, or ``(None, name)``
    naming the first model that found no room in ``max_tries`` poses."""
    from scipy.spatial import cKDTree

    route = _Route(world.route, world.route_corner_radius)
    route_xy, _, _ = route.at(np.arange(0.0, route.length, 0.02))
    route_tree = cKDTree(route_xy)
    walls = [np.asarray(world.walls)]
    circles = [np.asarray(world.circles)]
    labels = list(world.circle_labels)
    n_walls, n_circles = world.walls.shape[0], world.circles.shape[0]
    placed: list[PlacedObject] = list(world.objects)
    # everything an object must keep ``clearance`` from, as points 1 cm apart (the distance is
    # then exact to 5 mm, which ``_OBSTACLE_SLACK`` covers)
    obstacles = _sample_walls(world.walls, 0.01)
    if world.circles.shape[0]:
        obstacles = np.vstack([obstacles, _sample_circles(world.circles, 0.01)])
    tree = cKDTree(obstacles)
    all_walls = world.walls
    shapes = [(np.asarray(m.outline(0.02)),) for m in models]
    shapes = [(o, _footprint(o)) for (o,) in shapes]
    for _ in range(int(per_model)):
        for model, (outline, footprint) in zip(models, shapes, strict=True):
            for _try in range(int(max_tries)):
                s = rng.uniform(0.0, route.length)
                side = 1.0 if rng.random() < 0.5 else -1.0
                lateral = rng.uniform(route_clearance, max_lateral)
                theta = rng.uniform(-math.pi, math.pi)
                p, h, _ = route.at(np.array([s]))
                normal = np.array([-math.sin(h[0]), math.cos(h[0])])
                # the object stands in the corridor the route runs in: the first wall sideways
                # of the route lies behind it (not in front; not a doorway or the atrium open
                # beyond the corridor)
                t = _segment_hits(float(p[0][0]), float(p[0][1]), np.array([side * normal[0]]),
                                  np.array([side * normal[1]]), all_walls)
                t_wall = float(np.min(t)) if t.size else math.inf
                if not lateral < t_wall <= max_lateral + 2 * clearance:
                    continue
                centre = p[0] + side * lateral * normal
                T = Pose2D(float(centre[0]), float(centre[1]), float(theta))
                pts = T.apply(footprint)
                if np.any(np.isfinite(route_tree.query(pts, distance_upper_bound=route_clearance
                                                       )[0])):
                    continue
                if np.any(np.isfinite(tree.query(pts, distance_upper_bound=clearance
                                                 + _OBSTACLE_SLACK)[0])):
                    continue
                break
            else:
                return None, model.name
            tree = cKDTree(np.vstack([tree.data, T.apply(outline)]))
            segs, circ = model.primitives(T)
            w0 = sum(w.shape[0] for w in walls)
            c0 = sum(c.shape[0] for c in circles)
            if segs.shape[0]:
                walls.append(segs)
                all_walls = np.concatenate(walls)
            if circ.shape[0]:
                circles.append(circ)
                labels += [f"object:{model.name}"] * circ.shape[0]
            placed.append(PlacedObject(model.name, T, np.arange(w0, w0 + segs.shape[0]),
                                       np.arange(c0, c0 + circ.shape[0])))
    logger.debug("placed %d objects in %r (%d walls, %d circles before)", len(placed),
                 world.name, n_walls, n_circles)
    return World(walls=np.concatenate(walls), circles=np.concatenate(circles),
                 circle_labels=tuple(labels), people=world.people,
                 jambs=world.jambs, route=world.route,
                 route_corner_radius=world.route_corner_radius, name=world.name,
                 objects=tuple(placed)), ""


def object_world(*, seed: int = 0, per_model: int = 3, n_people: int = 3,
                 database=None) -> World:
    """The corridor of :func:`corridor_world` with object models placed beside the route.

    ``place_objects(corridor_world(n_people=n_people, seed=seed), database, per_model=...,
    seed=seed)`` with the built-in :func:`mcsmatch.objects.default_database` by default: 12
    objects (three chairs, tables, pillars and bins), the people still walking. The corridor
    alone (``simulate_run()``'s default) has no objects, so every existing result is unchanged.

    Examples
    --------
    >>> w = object_world(seed=0)
    >>> len(w.objects), sorted({o.name for o in w.objects})
    (12, ['bin', 'chair', 'pillar', 'table'])
    """
    if database is None:
        from .objects import default_database

        database = default_database()
    return place_objects(corridor_world(n_people=n_people, seed=seed), database,
                         per_model=per_model, seed=seed)


def visible_objects(world: World, pose: Pose2D, laser: LaserModel | None = None, *,
                    time: float = 0.0) -> list[dict]:
    """Ground truth for detection: how many of the laser's beams land first on each object.

    Parameters
    ----------
    world : World
        With ``objects`` (:func:`place_objects`).
    pose : Pose2D
        Sensor pose ``T_world_sensor``.
    laser : LaserModel, optional
        Beam angles and maximum range (default ``LaserModel()``); noise is not used.
    time : float
        Time (s): the people at that time occlude.

    Returns
    -------
    list of dict
        One per object of ``world.objects``, in order: ``index`` (into ``world.objects``),
        ``name``, ``pose`` (``T_sensor_object``, a Pose2D), ``beams`` (beams whose first hit is
        one of the object's parts: 0 when hidden or out of view), ``parts_seen`` (parts hit
        by at least one beam), ``at_fov_edge`` (the first or the last beam lands on it: the
        field of view cuts it, so the scan cannot show it whole) and ``outside_fov`` (stop 20:
        some of its outline lies outside the field of view, more than half a beam past the
        first or the last beam, whatever those beams hit: a table whose first and last beams
        pass between its legs while a leg stands behind the scanner is cut too; always False
        for a laser covering the whole circle).

    Notes
    -----
    One fan of rays (:func:`trace_rays`): O(n (W + C + K)).
    """
    laser = LaserModel() if laser is None else laser
    hits = trace_rays(world, pose, laser.angles, time=time, max_range=laser.max_range)
    inv = pose.inv()
    angles = np.asarray(laser.angles, dtype=float)
    step = float(np.median(np.abs(np.diff(angles)))) if angles.size > 1 else 0.0
    width = float(angles.max() - angles.min()) if angles.size else 0.0
    whole_circle = width + step >= 2 * math.pi - 1e-9
    mid = float(angles.min()) + 0.5 * width if angles.size else 0.0
    out = []
    for k, obj in enumerate(world.objects):
        on_wall = (hits.kinds == HIT_WALL) & np.isin(hits.indices, obj.wall_indices)
        on_circle = (hits.kinds == HIT_CIRCLE) & np.isin(hits.indices, obj.circle_indices)
        parts = np.unique(hits.indices[on_circle]).size + int(np.any(on_wall))
        on = on_wall | on_circle
        outside = False
        if not whole_circle and angles.size > 1:
            lim = 0.5 * width + 0.5 * step
            ends = world.walls[obj.wall_indices].reshape(-1, 2)
            if ends.size:
                q = inv.apply(ends)
                rel = np.abs(wrap_angle(np.arctan2(q[:, 1], q[:, 0]) - mid))
                outside = bool(np.any(rel > lim))
            circ = world.circles[obj.circle_indices]
            if not outside and circ.size:
                c = inv.apply(circ[:, :2])
                d = np.hypot(c[:, 0], c[:, 1])
                half = np.arcsin(np.clip(circ[:, 2] / np.maximum(d, 1e-12), 0.0, 1.0))
                rel = np.abs(wrap_angle(np.arctan2(c[:, 1], c[:, 0]) - mid)) + half
                outside = bool(np.any((rel > lim) | (d <= circ[:, 2])))
        out.append({"index": k, "name": obj.name, "pose": inv @ obj.pose,
                    "beams": int(np.sum(on)), "parts_seen": int(parts),
                    "at_fov_edge": bool(on.size and (on[0] or on[-1])),
                    "outside_fov": outside})
    return out
