"""2D object models and the model database (seed 001, §III.F: "a database D containing models").

An :class:`ObjectModel` is what a 2D laser at a fixed height sees of an object: its **outline**
at laser height, made of circles (legs, round bodies) and closed polygons (boxes, pillars), in the
object's own frame (metres, origin at the object's centre, x along its first axis). From the
outline come

* its **features** (:meth:`ObjectModel.features`): what :func:`mcsmatch.extract_features` finds
  on it, so that the project's matchers can match model against scan. A model with several
  separate parts (a chair's legs) has one foreground POINT per part at the part's centre; a model
  that is one compact body (a bin, a pillar) is one small cluster in a scan, which the extraction
  reports as one POINT at its centre, so its model has one POINT at the origin;
* its **rendering** (:meth:`ObjectModel.render`): the exact range each beam of a sensor would
  measure to the outline at a given pose (ray casting; the parts occlude one another), the
  expected range image that :mod:`mcsmatch.detection` compares with a measured scan;
* its **clearance**: free space the object keeps around its outline (nothing else stands within
  ``clearance`` of a free-standing chair's legs at laser height). A measured return within it that
  the outline does not explain counts against the object.

A :class:`ModelDatabase` is a named set of models, saved and loaded as a small JSON file
(``mcsmatch detect --models DB``); :func:`default_database` is the built-in one (a chair, a table,
a pillar and a bin), whose shapes the simulator places in its corridor
(:func:`mcsmatch.simulator.object_world`).

JSON format (``version`` 1)::

    {"version": 1, "models": [
        {"name": "chair", "description": "...", "symmetry": 4, "clearance": 0.2,
         "circles": [[0.21, 0.21, 0.025], ...],          # [x, y, radius] (m)
         "polygons": [[[x, y], [x, y], [x, y], ...]]}]}  # closed, vertices in order (m)

Examples
--------
>>> db = default_database()
>>> db.names
('chair', 'table', 'pillar', 'bin')
>>> chair = db["chair"]
>>> chair.features().n_points, round(chair.radius, 3)
(4, 0.322)
>>> r = chair.render(Pose2D(2.0, 0.0, 0.0), [0.0, math.atan2(0.21, 1.79)])
>>> bool(np.isinf(r[0])), round(float(r[1]), 3)          # between the legs; onto a front leg
(True, 1.777)
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._arrays import frozen_array
from .errors import MCSMatchError
from .features import FeatureSet
from .geometry import Pose2D

__all__ = [
    "ModelFormatError",
    "ObjectModel",
    "ModelDatabase",
    "default_database",
    "model_from_readings",
    "DATABASE_VERSION",
]

#: Version written into (and required of) a model database's JSON file.
DATABASE_VERSION = 1


class ModelFormatError(MCSMatchError, ValueError):
    """A model or model database is malformed (bad JSON, a degenerate shape, a duplicate name)."""


def _segments_of(polygons: Sequence[NDArray[np.float64]]) -> NDArray[np.float64]:
    segs = [np.stack([p, np.roll(p, -1, axis=0)], axis=1) for p in polygons]
    return np.concatenate(segs) if segs else np.zeros((0, 2, 2))


def _segment_geometry(segs: NDArray[np.float64]
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """What :func:`_point_segment_distance` needs of segments ``(S, 2, 2)`` whatever the points:
    their starts ``(1, S, 2)``, directions ``(1, S, 2)`` and squared lengths ``(1, S)`` (at least
    1e-300). Kept by each :class:`ObjectModel` for its sides (stop 22)."""
    a = segs[None, :, 0, :]
    d = segs[None, :, 1, :] - a
    return a, d, np.maximum(np.sum(d * d, axis=-1), 1e-300)


def _point_segment_distance(points: NDArray[np.float64], segs: NDArray[np.float64],
                            geometry: tuple | None = None
                            ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Distances ``(n, S)`` from points ``(n, 2)`` to segments ``(S, 2, 2)`` and the closest
    points ``(n, S, 2)``. ``geometry`` is ``_segment_geometry(segs)`` when the caller keeps it
    (the same numbers, not computed again). O(n S).

    >>> d, cp = _point_segment_distance(np.array([[0.5, 1.0], [2.0, 0.0]]),
    ...                                 np.array([[[0.0, 0.0], [1.0, 0.0]]]))
    >>> d[:, 0].tolist(), cp[:, 0].tolist()
    ([1.0, 1.0], [[0.5, 0.0], [1.0, 0.0]])
    """
    a, d, len2 = _segment_geometry(segs) if geometry is None else geometry
    w = points[:, None, :] - a
    # the clip to [0, 1] as maximum then minimum, the bound first: np.clip's numbers bit for
    # bit, negative zeros and NaN included (checked on 10^6 values), without its dispatch
    t = np.minimum(1.0, np.maximum(0.0, np.sum(w * d, axis=-1) / len2))
    closest = a + t[..., None] * d
    diff = points[:, None, :] - closest
    return np.hypot(diff[..., 0], diff[..., 1]), closest


_UNIT_X = np.array([1.0, 0.0])
_UNIT_X.setflags(write=False)

#: The last read-only polygon's next vertices (:func:`_inside_polygon`): ``(polygon,
#: rolled)``; the detector asks about the same few model polygons thousands of times a scan.
_ROLLED: list = [None, None]


def _inside_polygon(points: NDArray[np.float64], poly: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Even-odd rule: which points ``(n, 2)`` lie strictly inside the closed polygon."""
    x, y = points[:, 0:1], points[:, 1:2]
    x0, y0 = poly[None, :, 0], poly[None, :, 1]
    if poly.flags.writeable:            # not a model's (frozen) polygon: nothing kept
        nxt = np.roll(poly, -1, axis=0)
    else:
        if _ROLLED[0] is not poly:
            _ROLLED[0], _ROLLED[1] = poly, np.roll(poly, -1, axis=0)
        nxt = _ROLLED[1]
    x1, y1 = nxt[None, :, 0], nxt[None, :, 1]
    crosses = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return np.sum(crosses & (x < xc), axis=1) % 2 == 1


@dataclass(frozen=True, eq=False, slots=True)
class ObjectModel:
    """The 2D outline of an object at laser height, in the object's own frame.

    Parameters
    ----------
    name : str
        A short unique name (``"chair"``).
    circles : array_like, shape (C, 3)
        Round parts ``[x, y, radius]`` (m): legs, round bodies.
    polygons : sequence of array_like, each shape (V, 2), V >= 3
        Closed polygons (m), vertices in order, not self-intersecting: boxes, square pillars.
    symmetry : int
        Rotational symmetry order ``k``: the outline looks the same turned by ``2 pi / k`` (1: no
        symmetry, 2: a rectangle, 4: a square); 0 for any rotation (a single circle). Headings are
        compared modulo ``2 pi / k`` (:meth:`heading_error`).
    clearance : float
        Free space (m) the object keeps around its outline at laser height (default 0.2 m: a
        free-standing chair or bin; the simulator keeps 0.3 m between objects, so it never
        invents a violation). A return measured within it that the outline does not explain is
        a conflict in the detection score: the wider, the more beams beside a look-alike that
        is part of a larger surface (a pilaster, a cabinet's corner) count against it.
    description : str
        Free text.

    Attributes
    ----------
    segments : ndarray, shape (S, 2, 2)
        The polygons' sides.
    radius : float
        Bounding radius (m) about the origin.

    Raises
    ------
    ModelFormatError
        Empty outline, non-finite numbers, a non-positive radius, a polygon with fewer than three
        vertices or no area, a negative clearance, a bad symmetry order.
    """

    name: str
    circles: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    polygons: tuple[NDArray[np.float64], ...] = ()
    symmetry: int = 1
    clearance: float = 0.2
    description: str = ""
    segments: NDArray[np.float64] = field(init=False, repr=False)
    radius: float = field(init=False, repr=False)
    # the sides' _segment_geometry, for closest_points (called thousands of times a scan)
    _sides: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        name = str(self.name).strip()
        if not name:
            raise ModelFormatError("an object model needs a name")
        try:
            circles = frozen_array(np.asarray(self.circles, dtype=np.float64).reshape(-1, 3)
                                   if np.size(self.circles) else np.zeros((0, 3)),
                                   name=f"model {name!r} circles", shape=(None, 3))
            polys = []
            for k, p in enumerate(self.polygons):
                arr = frozen_array(p, name=f"model {name!r} polygon {k}", shape=(None, 2))
                polys.append(arr)
        except (ValueError, TypeError) as exc:
            raise ModelFormatError(str(exc)) from exc
        if not np.all(np.isfinite(circles)) or np.any(circles[:, 2] <= 0):
            raise ModelFormatError(f"model {name!r}: circles must be finite with positive radii")
        for k, p in enumerate(polys):
            if p.shape[0] < 3 or not np.all(np.isfinite(p)):
                raise ModelFormatError(f"model {name!r}: polygon {k} needs at least three "
                                       "finite vertices")
            area = 0.5 * abs(float(np.sum(p[:, 0] * np.roll(p[:, 1], -1)
                                          - np.roll(p[:, 0], -1) * p[:, 1])))
            if area <= 1e-9:
                raise ModelFormatError(f"model {name!r}: polygon {k} has no area")
        if circles.shape[0] == 0 and not polys:
            raise ModelFormatError(f"model {name!r} has an empty outline (no circles, no "
                                   "polygons)")
        sym = self.symmetry
        if isinstance(sym, bool) or not isinstance(sym, (int, np.integer)) or sym < 0:
            raise ModelFormatError(f"model {name!r}: symmetry must be an integer >= 0, got "
                                   f"{sym!r}")
        try:
            clearance = float(self.clearance)
        except (TypeError, ValueError) as exc:
            raise ModelFormatError(f"model {name!r}: clearance must be a number") from exc
        if not (math.isfinite(clearance) and clearance >= 0):
            raise ModelFormatError(f"model {name!r}: clearance must be finite and >= 0")
        segs = _segments_of(polys)
        segs.setflags(write=False)
        reach = [np.hypot(circles[:, 0], circles[:, 1]) + circles[:, 2]]
        reach += [np.hypot(p[:, 0], p[:, 1]) for p in polys]
        radius = float(np.max(np.concatenate(reach)))
        for key, value in (("name", name), ("circles", circles), ("polygons", tuple(polys)),
                           ("symmetry", int(sym)), ("clearance", clearance),
                           ("description", str(self.description)), ("segments", segs),
                           ("radius", radius), ("_sides", _segment_geometry(segs))):
            object.__setattr__(self, key, value)
        for arr in self._sides:
            arr.setflags(write=False)

    # ---------------------------------------------------------------------------- shape
    @property
    def n_parts(self) -> int:
        """Separate parts of the outline: circles plus polygons."""
        return int(self.circles.shape[0] + len(self.polygons))

    def parts_centres(self) -> NDArray[np.float64]:
        """``(n_parts, 2)`` centres (m): circle centres, then polygon vertex means."""
        cents = [self.circles[:, :2]] + [p.mean(axis=0, keepdims=True) for p in self.polygons]
        return np.concatenate(cents)

    def features(self) -> FeatureSet:
        """The model's point features, in its own frame (what a scan of it shows).

        Several parts: one POINT per part at its centre (a leg is a small foreground cluster, and
        the extraction places a round cluster's point at its centre). One part: a single POINT
        at the origin (the whole object is one small cluster, up to ``point_max_extent`` =
        0.7 m).
        """
        if self.n_parts == 1:
            return FeatureSet.from_points(np.zeros((1, 2)))
        return FeatureSet.from_points(self.parts_centres())

    def primitives(self, T_frame_object: Pose2D) -> tuple[NDArray[np.float64],
                                                           NDArray[np.float64]]:
        """The outline mapped into another frame: segments ``(S, 2, 2)`` and circles ``(C, 3)``."""
        segs = (T_frame_object.apply(self.segments.reshape(-1, 2)).reshape(-1, 2, 2)
                if self.segments.shape[0] else np.zeros((0, 2, 2)))
        circ = self.circles.copy()
        if circ.shape[0]:
            circ[:, :2] = T_frame_object.apply(circ[:, :2])
        return segs, circ

    def outline(self, spacing: float = 0.01) -> NDArray[np.float64]:
        """Points ``(m, 2)`` along the whole outline, about ``spacing`` (m) apart (object frame)."""
        pts = []
        for x, y, r in self.circles:
            n = max(8, int(math.ceil(2 * math.pi * r / spacing)))
            a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
            pts.append(np.column_stack([x + r * np.cos(a), y + r * np.sin(a)]))
        for a, b in self.segments:
            n = max(2, int(math.ceil(float(np.hypot(*(b - a))) / spacing)))
            t = np.linspace(0.0, 1.0, n, endpoint=False)[:, None]
            pts.append(a + t * (b - a))
        return np.concatenate(pts)

    def outline_parts(self, T_frame_object: Pose2D | None = None,
                      spacing: float = 0.01) -> list[NDArray[np.float64]]:
        """One closed polyline ``(m, 2)`` per part (circles, then polygons), for drawing.

        In the object's frame, or mapped by ``T_frame_object``.
        """
        parts = []
        for x, y, r in self.circles:
            n = max(12, int(math.ceil(2 * math.pi * r / spacing)))
            a = np.linspace(0.0, 2 * math.pi, n + 1)
            parts.append(np.column_stack([x + r * np.cos(a), y + r * np.sin(a)]))
        parts += [np.vstack([p, p[:1]]) for p in self.polygons]
        if T_frame_object is not None:
            parts = [T_frame_object.apply(p) for p in parts]
        return parts

    def closest_points(self, points: ArrayLike) -> tuple[NDArray[np.float64],
                                                         NDArray[np.float64]]:
        """Nearest outline point ``(n, 2)`` to each point ``(n, 2)`` and the distance ``(n,)``.

        Both in the object's frame (m). O(n (C + S)).
        """
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if not self.circles.shape[0]:
            # sides only (a polygon model): the nearest side's point, unless a distance is not
            # below inf (a non-finite point: then, as below, inf and the origin)
            d, cp = _point_segment_distance(p, self.segments, self._sides)
            k = np.argmin(d, axis=1)
            rows = np.arange(p.shape[0])
            dk = d[rows, k]
            take = dk < np.inf
            if take.all():
                return cp[rows, k], dk
            return (np.where(take[:, None], cp[rows, k], 0.0),
                    np.where(take, dk, np.inf))
        # circles (legs, a round body): the nearest circle's point; a point at a centre takes
        # the circle's point along +x
        c = self.circles
        v = p[:, None, :] - c[None, :, :2]
        norm = np.hypot(v[..., 0], v[..., 1])
        safe = np.where(norm > 0, norm, 1.0)
        unit = np.where(norm[..., None] > 0, v / safe[..., None], _UNIT_X)
        cp = c[None, :, :2] + unit * c[None, :, 2:3]
        d = np.abs(norm - c[None, :, 2])
        if c.shape[0] == 1:          # one circle (a round model): it is the nearest
            best_d, best = d[:, 0], cp[:, 0]
        else:
            k = np.argmin(d, axis=1)
            rows = np.arange(p.shape[0])
            best_d, best = d[rows, k], cp[rows, k]
        if self.segments.shape[0]:
            d, cp = _point_segment_distance(p, self.segments, self._sides)
            k = np.argmin(d, axis=1)
            rows = np.arange(p.shape[0])
            take = d[rows, k] < best_d
            best_d = np.where(take, d[rows, k], best_d)
            best = np.where(take[:, None], cp[rows, k], best)
        return best, best_d

    def contains(self, points: ArrayLike) -> NDArray[np.bool_]:
        """Which points ``(n, 2)`` (object frame) lie inside a part (a circle or a polygon)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        inside = np.zeros(p.shape[0], dtype=bool)
        for x, y, r in self.circles:
            inside |= np.hypot(p[:, 0] - x, p[:, 1] - y) < r
        for poly in self.polygons:
            inside |= _inside_polygon(p, poly)
        return inside

    # ---------------------------------------------------------------------------- rendering
    def render(self, T_sensor_object: Pose2D, angles: ArrayLike) -> NDArray[np.float64]:
        """Expected ranges ``(n,)`` (m) of beams at ``angles`` (rad, sensor frame) to the outline.

        ``inf`` where a beam misses the object. The object stands at ``T_sensor_object`` (its
        pose in the sensor frame); its parts occlude one another (first hit wins). Exact
        ray-circle and ray-segment intersections, O(n (C + S)), vectorised.
        """
        from .simulator import _circle_hits, _segment_hits

        a = np.asarray(angles, dtype=np.float64).reshape(-1)
        dx, dy = np.cos(a), np.sin(a)
        segs, circ = self.primitives(T_sensor_object)
        if not circ.shape[0]:        # sides only, or circles only: the one table's minimum
            t = _segment_hits(0.0, 0.0, dx, dy, segs)
        elif not segs.shape[0]:
            t = _circle_hits(0.0, 0.0, dx, dy, circ)
        else:
            t = np.hstack([_segment_hits(0.0, 0.0, dx, dy, segs),
                           _circle_hits(0.0, 0.0, dx, dy, circ)])
        return t.min(axis=1) if t.shape[1] else np.full(a.size, np.inf)

    def heading_error(self, theta_a: float, theta_b: float) -> float:
        """Smallest heading difference (rad) modulo the model's symmetry (0 when ``symmetry=0``)."""
        if self.symmetry == 0:
            return 0.0
        period = 2 * math.pi / self.symmetry
        d = (float(theta_a) - float(theta_b)) % period
        return float(min(d, period - d))

    def canonical_heading(self, theta: float) -> float:
        """``theta`` reduced to ``[0, 2 pi / symmetry)`` (0 for ``symmetry=0``)."""
        if self.symmetry == 0:
            return 0.0
        return float(float(theta) % (2 * math.pi / self.symmetry))

    # ---------------------------------------------------------------------------- JSON
    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (the database file's format, module docstring)."""
        return {"name": self.name, "description": self.description, "symmetry": self.symmetry,
                "clearance": self.clearance, "circles": self.circles.tolist(),
                "polygons": [p.tolist() for p in self.polygons]}

    @classmethod
    def from_dict(cls, data: Any) -> ObjectModel:
        """Build from :meth:`to_dict`'s form; unknown keys are an error (a typo must not pass)."""
        if not isinstance(data, dict):
            raise ModelFormatError(f"an object model must be a JSON object, got "
                                   f"{type(data).__name__}")
        known = {"name", "description", "symmetry", "clearance", "circles", "polygons"}
        extra = sorted(set(data) - known)
        if extra:
            raise ModelFormatError(f"model {data.get('name', '?')!r}: unknown keys {extra}")
        if "name" not in data:
            raise ModelFormatError("an object model needs a 'name'")
        polys = data.get("polygons", [])
        if not isinstance(polys, list):
            raise ModelFormatError(f"model {data['name']!r}: 'polygons' must be a list")
        try:
            return cls(name=data["name"], circles=np.asarray(data.get("circles", []),
                                                             dtype=np.float64),
                       polygons=tuple(np.asarray(p, dtype=np.float64) for p in polys),
                       symmetry=data.get("symmetry", 1), clearance=data.get("clearance", 0.2),
                       description=data.get("description", ""))
        except (TypeError, ValueError) as exc:
            if isinstance(exc, ModelFormatError):
                raise
            raise ModelFormatError(f"model {data['name']!r}: {exc}") from exc


@dataclass(frozen=True, eq=False, slots=True)
class ModelDatabase:
    """A set of object models with unique names (seed 001's database ``D``).

    Examples
    --------
    >>> import tempfile, os
    >>> db = default_database()
    >>> path = os.path.join(tempfile.mkdtemp(), "models.json")
    >>> db.save(path)
    >>> ModelDatabase.load(path).names == db.names
    True
    """

    models: tuple[ObjectModel, ...]

    def __post_init__(self) -> None:
        models = tuple(self.models)
        if not models:
            raise ModelFormatError("a model database needs at least one model")
        for m in models:
            if not isinstance(m, ObjectModel):
                raise ModelFormatError(f"a model database holds ObjectModel objects, got "
                                       f"{type(m).__name__}")
        names = [m.name for m in models]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ModelFormatError(f"duplicate model names {dup}")
        object.__setattr__(self, "models", models)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.models)

    def __len__(self) -> int:
        return len(self.models)

    def __iter__(self) -> Iterator[ObjectModel]:
        return iter(self.models)

    def __getitem__(self, name: str) -> ObjectModel:
        for m in self.models:
            if m.name == name:
                return m
        raise KeyError(f"no model {name!r}; the database has {list(self.names)}")

    def to_dict(self) -> dict[str, Any]:
        return {"version": DATABASE_VERSION, "models": [m.to_dict() for m in self.models]}

    @classmethod
    def from_dict(cls, data: Any) -> ModelDatabase:
        if not isinstance(data, dict) or "models" not in data:
            raise ModelFormatError("a model database is a JSON object with a 'models' list")
        if data.get("version", DATABASE_VERSION) != DATABASE_VERSION:
            raise ModelFormatError(f"model database version {data.get('version')!r} is not "
                                   f"supported (this mcsmatch reads version {DATABASE_VERSION})")
        if not isinstance(data["models"], list):
            raise ModelFormatError("'models' must be a list")
        return cls(tuple(ObjectModel.from_dict(m) for m in data["models"]))

    def save(self, path: str | Path) -> None:
        """Write the database as JSON (the module docstring's format)."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> ModelDatabase:
        """Read a database written by :meth:`save` (or by hand).

        Raises
        ------
        ModelFormatError
            Missing or unreadable file, invalid JSON, or a malformed model (the message names
            the file and what is wrong).
        """
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except OSError as exc:
            raise ModelFormatError(f"{p}: cannot read the model database ({exc.strerror or exc})"
                                   ) from exc
        except UnicodeDecodeError as exc:
            raise ModelFormatError(f"{p}: not a model database (binary data, not JSON text)"
                                   ) from exc
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ModelFormatError(f"{p}: not valid JSON ({exc})") from exc
        try:
            return cls.from_dict(data)
        except ModelFormatError as exc:
            raise ModelFormatError(f"{p}: {exc}") from exc


def _rect(half_x: float, half_y: float) -> NDArray[np.float64]:
    return np.array([[-half_x, -half_y], [half_x, -half_y], [half_x, half_y], [-half_x, half_y]])


def _legs(half_x: float, half_y: float, r: float) -> NDArray[np.float64]:
    return np.array([[sx * half_x, sy * half_y, r] for sx in (1, -1) for sy in (1, -1)])


def model_from_readings(points: ArrayLike, name: str, *, clearance: float = 0.2,
                        min_depth: float = 0.05, description: str = "") -> ObjectModel:
    """An object model cut out of a scan: the box that one object's readings outline.

    Issue 11 item 5: models "made from the simulator's object shapes or cut out of a real
    scan". A 2D laser sees one or two faces of a box-shaped object (a pillar, a bin, a
    cabinet); seen across a corner, its two faces fix the whole rectangle. The readings (in
    beam order) are split at the corner, the reading farthest from the chord of the two ends
    (at least 3 cm from it, with two readings either side); each face's direction is its
    readings' main axis, and the box's heading their length-weighted mean (the second face
    turned by a quarter turn, weighted by the inverse variance of each fitted direction).
    Each face is its readings' fitted line, and each side runs from the other face's line to
    the face's far end reading plus half the readings' spacing there (the face ends somewhere
    between its last reading and the next beam; raw extents would also add the range noise on
    both sides). The model is that rectangle centred on the origin, its x axis along the
    longer side; symmetry 4 when the sides differ by less than 2 cm (the noise and the
    sampling of the corner), else 2.

    Parameters
    ----------
    points : array_like, shape (n, 2)
        One object's readings in beam order (m, any frame: the sensor's), n >= 5, from a scan
        that sees two of its faces.
    name : str
    clearance : float
        As :class:`ObjectModel` (default 0.2 m, the built-in models').
    min_depth : float
        The shorter side must be at least this (m; default 5 cm, three times a SICK's range
        noise plus the corner's sampling): a model that thin would be claimed on every piece
        of wall.
    description : str

    Returns
    -------
    ObjectModel
        One rectangle (4 vertices) in the object's frame; ``description`` gives its sides
        when none is given.

    Raises
    ------
    ModelFormatError
        Fewer than 5 finite readings; no corner (one face seen: the depth is unknown); the
        shorter side under ``min_depth``.

    Notes
    -----
    O(n). Not a round object: a round model would match every round thing of its size
    (:func:`default_database`). A side is known to half a beam spacing along its face (1 cm
    at 2 m for 0.5 degree beams and 45 degrees of incidence, more for a face seen at a
    grazing angle) plus the noise: cut the model from a view that sees both faces at a
    moderate angle, at a few metres (``tests/test_objects_cut.py``: within 3 cm).

    Examples
    --------
    Two faces seen, 0.4 and 0.3 m to their last readings, 2 cm apart (each side gains the
    1 cm to where the next beam would have been):

    >>> corner = np.array([[1.0, y] for y in np.linspace(0.4, 0.0, 21)]
    ...                   + [[x, 0.0] for x in np.linspace(1.0, 1.3, 16)[1:]])
    >>> m = model_from_readings(corner, "box")
    >>> [round(float(v), 3) for v in np.ptp(m.polygons[0], axis=0)], m.symmetry
    ([0.41, 0.31], 2)
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2) if np.size(points) else \
        np.zeros((0, 2))
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    n = pts.shape[0]
    if n < 5:
        raise ModelFormatError(f"{name}: {n} readings to cut a model from; need at least 5")
    chord = pts[-1] - pts[0]
    L = float(np.hypot(*chord))
    off = (np.abs(chord[0] * (pts[:, 1] - pts[0, 1]) - chord[1] * (pts[:, 0] - pts[0, 0]))
           / max(L, 1e-12))
    k = int(np.argmax(off))
    if L < 1e-9 or off[k] < 0.03 or not 2 <= k <= n - 3:
        raise ModelFormatError(
            f"{name}: the readings show one face (no corner 3 cm off their chord): cut the "
            "model from a scan that sees a corner (two faces) of the object")

    def axis(seg: NDArray[np.float64]) -> tuple[float, float]:
        c = seg - seg.mean(axis=0)
        w, v = np.linalg.eigh(c.T @ c)
        d = v[:, int(np.argmax(w))]
        # weight: the inverse variance of a fitted direction, n L^2 / sigma^2
        return math.atan2(d[1], d[0]), seg.shape[0] * float(np.sum((seg[-1] - seg[0]) ** 2))

    (t1, w1), (t2, w2) = axis(pts[:k + 1]), axis(pts[k:])
    # headings modulo a quarter turn, averaged on the circle of 4 theta
    z = w1 * complex(math.cos(4 * t1), math.sin(4 * t1)) + \
        w2 * complex(math.cos(4 * t2), math.sin(4 * t2))
    th = math.atan2(z.imag, z.real) / 4
    c, s_ = math.cos(th), math.sin(th)
    q = pts @ np.array([[c, -s_], [s_, c]])            # the readings in the box's axes
    f1, f2 = q[:k + 1], q[k:]
    a = int(np.argmax(np.ptp(f1, axis=0)))             # the axis the first face runs along
    b = 1 - a
    # each face is its fitted line (the mean offset of its readings: the noise averages out);
    # each side's length runs from the other face's line to the face's far end reading
    # plus half a beam spacing along the face: the face's end lies between its last reading
    # and the next beam, which missed it (the readings' spacing there, median of the last 3)
    gap1 = float(np.median(np.abs(np.diff(f1[:4, a])))) if f1.shape[0] >= 2 else 0.0
    gap2 = float(np.median(np.abs(np.diff(f2[-4:, b])))) if f2.shape[0] >= 2 else 0.0
    size = np.array([abs(float(f1[0, a]) - float(f2[:, a].mean())) + 0.5 * gap1,
                     abs(float(f2[-1, b]) - float(f1[:, b].mean())) + 0.5 * gap2])
    if size[1] > size[0]:
        size = size[::-1]
    if size[1] < min_depth:
        raise ModelFormatError(
            f"{name}: the readings are {size[0]:.2f} m long and {size[1] * 100:.1f} cm deep, "
            f"under {min_depth * 100:.0f} cm: not a box")
    hx, hy = 0.5 * float(size[0]), 0.5 * float(size[1])
    square = abs(size[0] - size[1]) < 0.02
    if square:
        hx = hy = 0.5 * (hx + hy)
    return ObjectModel(name, polygons=(_rect(hx, hy),), symmetry=4 if square else 2,
                       clearance=clearance,
                       description=description or f"cut from a scan: {2 * hx:.3f} x "
                       f"{2 * hy:.3f} m")

def default_database() -> ModelDatabase:
    """The built-in models: a chair, a table, a pillar and a bin (office furniture at 0.2-0.4 m).

    * ``chair``: four legs of 2.5 cm radius on a 0.42 m square (an office chair's seat frame);
      symmetry 4;
    * ``table``: four legs of 3 cm radius on a 1.0 x 0.6 m rectangle; symmetry 2;
    * ``pillar``: a square pillar 0.45 m on a side (its diagonal, 0.64 m, stays within the
      extraction's ``point_max_extent`` of 0.7 m, so it is one point feature); symmetry 4;
    * ``bin``: a rectangular waste bin 0.40 x 0.28 m; symmetry 2.

    (Earlier docs said 0.48 m and 0.32 x 0.22 m; the shapes were always the ones above, and
    every measurement was made with them. The bin's long face is only 5 cm shorter than the
    pillar's: seen face-on by one face, far away or half hidden, the two are told apart by a
    beam or two, and :func:`mcsmatch.detection.detect_objects` claims neither unless one
    explains the readings clearly better, ``docs/objects.md``.)

    Every model keeps a clearance of 0.2 m (nothing stands that close to a free-standing
    object at laser height); the simulator places them 0.3 m from everything.

    Sizes are those of common office furniture. They were chosen unlike the simulator's round
    clutter (poles, round bins, plants, columns of 0.05-0.3 m radius): a round model would match
    every round object of its size, which a 2D laser cannot tell apart.
    """
    return ModelDatabase((
        ObjectModel("chair", circles=_legs(0.21, 0.21, 0.025), symmetry=4, clearance=0.2,
                    description="four chair legs, 0.42 m square, 2.5 cm radius"),
        ObjectModel("table", circles=_legs(0.5, 0.3, 0.03), symmetry=2, clearance=0.2,
                    description="four table legs, 1.0 x 0.6 m, 3 cm radius"),
        ObjectModel("pillar", polygons=(_rect(0.225, 0.225),), symmetry=4, clearance=0.2,
                    description="a square pillar, 0.45 m"),
        ObjectModel("bin", polygons=(_rect(0.2, 0.14),), symmetry=2, clearance=0.2,
                    description="a rectangular waste bin, 0.40 x 0.28 m"),
    ))
