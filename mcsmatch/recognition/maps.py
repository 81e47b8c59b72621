"""The topological map (§6 of Bailey et al.): places, the paths between them, and its file format.

A :class:`TopologicalMap` is a graph: its nodes are :class:`Place` objects (the features seen from
the place pose, an id, the pose when known), its edges are :class:`Edge` objects (the path between
two places that follow each other along the run that built the map: the odometry relative pose and
the path length).

Map files are versioned JSON (``.json``, or gzipped when the name ends in ``.gz``), validated on
load: a corrupt, foreign or future-version file raises :class:`~mcsmatch.errors.MapFormatError`.
"""

from __future__ import annotations

import gzip
import json
import math
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from ..errors import MapFormatError, ScanError
from ..features import FeatureSet
from ..geometry import Pose2D
from ..scan import Scan
from .selection import path_lengths

__all__ = ["MAP_FORMAT", "MAP_VERSION", "Place", "Edge", "TopologicalMap", "default_extractor"]

MAP_FORMAT = "mcsmatch.topological_map"
#: Version 2 added ``views`` (the member scans of a submap place); version 1 files still load.
MAP_VERSION = 2


# --------------------------------------------------------------------------------------------
# data types
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False, slots=True)
class Place:
    """A distinctive place: the features seen from the place pose (§6), from one scan or several.

    A place is the single scan taken from its pose (the paper's), or a **local submap**: the
    scans of a short stretch of the run fused by the odometry between them (locally accurate),
    so that it can hold views in several directions and be recognised from either (issue 9,
    after the 360° scans of seed 001 §III.A). ``features`` are then the fused features and
    ``views`` the member scans with their poses in the place frame, whose rays the sensor-model
    score uses (:func:`mcsmatch.scoring.score_views`).

    Attributes
    ----------
    id : str
        Unique name of the place in its map.
    scan_index : int
        Position of the defining scan in the run the map was built from (-1 when unknown).
    features : FeatureSet
        The place's features, in the place's (sensor) frame, metres.
    pose : Pose2D or None
        ``T_map_place``: the place pose in the map frame (from odometry or the corrected poses,
        see :meth:`TopologicalMap.from_run`). Used by the mutual validation of §6.
    odometry : Pose2D or None
        ``T_odom_place``: raw odometry at the place, to predict a later scan's pose in the place
        frame from the same run's odometry.
    true_pose : Pose2D or None
        ``T_world_place`` ground truth, for evaluation only.
    score : float
        Distinctiveness of the place (:func:`distinctiveness`), NaN when not computed.
    scan : Scan or None
        The defining scan (kept for plots and for the sensor-model score).
    views : tuple of (Scan, Pose2D)
        Member scans of a submap place with ``T_place_view`` (the place frame is the defining
        scan's); empty for a single-scan place. See :attr:`rays`.
    """

    id: str
    scan_index: int
    features: FeatureSet
    pose: Pose2D | None = None
    odometry: Pose2D | None = None
    true_pose: Pose2D | None = None
    score: float = float("nan")
    scan: Scan | None = None
    views: tuple[tuple[Scan, Pose2D], ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not self.id:
            raise ScanError(f"Place.id must be a non-empty string, got {self.id!r}")
        if not isinstance(self.features, FeatureSet):
            raise ScanError("Place.features must be a FeatureSet")
        views = tuple(tuple(v) for v in self.views)
        for k, v in enumerate(views):
            if len(v) != 2 or not isinstance(v[0], Scan) or not isinstance(v[1], Pose2D):
                raise ScanError(f"Place.views[{k}] must be a (Scan, Pose2D) pair")
        object.__setattr__(self, "views", views)
        object.__setattr__(self, "scan_index", int(self.scan_index))
        object.__setattr__(self, "score", float(self.score))

    @property
    def rays(self) -> tuple[tuple[Scan, Pose2D], ...]:
        """The raw scans of the place with ``T_place_view``: its ``views``, else its own scan at
        the identity, else nothing (no sensor-model score possible)."""
        if self.views:
            return self.views
        if self.scan is not None:
            return ((self.scan, Pose2D.identity()),)
        return ()

    def __repr__(self) -> str:
        extra = f", {len(self.views)} views" if self.views else ""
        return (f"Place({self.id!r}, scan={self.scan_index}, {self.features!r}, "
                f"pose={self.pose}{extra})")


@dataclass(frozen=True, slots=True)
class Edge:
    """The path between two places that follow each other along the map's run.

    Attributes
    ----------
    a, b : str
        Place ids (``a`` first along the run).
    T_a_b : Pose2D
        Pose of place ``b`` in place ``a``'s frame, from odometry (or the map poses).
    length : float
        Path length travelled from ``a`` to ``b`` (m).
    """

    a: str
    b: str
    T_a_b: Pose2D
    length: float


@dataclass(frozen=True, eq=False)
class TopologicalMap:
    """A graph of distinctive places (nodes) and the paths between them (edges).

    Build one with :meth:`from_run` (scan indices along a run) and save/load it with
    :meth:`save`/:meth:`load`. Places are kept in the order given; ids are unique.

    Examples
    --------
    >>> from mcsmatch.synthetic import random_scene
    >>> a, b = random_scene(10, rng=0).ref, random_scene(10, rng=1).ref
    >>> m = TopologicalMap((Place("p0", 0, a, pose=Pose2D()), Place("p1", 5, b, pose=Pose2D(2, 0))))
    >>> len(m), m["p1"].scan_index, m.ids
    (2, 5, ('p0', 'p1'))
    """

    places: tuple[Place, ...]
    edges: tuple[Edge, ...] = ()
    meta: dict[str, Any] = field(default_factory=dict)
    _by_id: dict[str, int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        places = tuple(self.places)
        by_id: dict[str, int] = {}
        for k, p in enumerate(places):
            if not isinstance(p, Place):
                raise ScanError(f"TopologicalMap.places[{k}] is not a Place")
            if p.id in by_id:
                raise ScanError(f"TopologicalMap: duplicate place id {p.id!r}")
            by_id[p.id] = k
        edges = tuple(self.edges)
        for e in edges:
            if e.a not in by_id or e.b not in by_id:
                raise ScanError(f"TopologicalMap: edge {e.a!r}-{e.b!r} names an unknown place")
        object.__setattr__(self, "places", places)
        object.__setattr__(self, "edges", edges)
        object.__setattr__(self, "meta", dict(self.meta))
        object.__setattr__(self, "_by_id", by_id)

    # container protocol -------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.places)

    def __iter__(self) -> Iterator[Place]:
        return iter(self.places)

    def __getitem__(self, place_id: str) -> Place:
        try:
            return self.places[self._by_id[place_id]]
        except KeyError:
            raise KeyError(f"no place {place_id!r} in the map; ids are {list(self.ids)}") from None

    def __contains__(self, place_id: object) -> bool:
        return place_id in self._by_id

    @property
    def ids(self) -> tuple[str, ...]:
        return tuple(p.id for p in self.places)

    @property
    def scan_indices(self) -> tuple[int, ...]:
        return tuple(p.scan_index for p in self.places)

    def neighbours(self, place_id: str) -> list[str]:
        """Ids of the places joined to ``place_id`` by an edge."""
        self[place_id]
        return [e.b if e.a == place_id else e.a for e in self.edges if place_id in (e.a, e.b)]

    def to_networkx(self):
        """The map as a ``networkx.Graph`` (node attribute ``place``, edge attributes ``edge``,
        ``length``), for path planning and drawing."""
        import networkx as nx

        g = nx.Graph()
        for p in self.places:
            g.add_node(p.id, place=p)
        for e in self.edges:
            g.add_edge(e.a, e.b, edge=e, length=e.length)
        return g

    # construction -------------------------------------------------------------------------
    @classmethod
    def from_run(
        cls,
        scans: Sequence[Scan],
        indices: Iterable[int],
        *,
        features: Sequence[FeatureSet] | None = None,
        extractor: Callable[[Scan], FeatureSet] | None = None,
        pose_source: Literal["odometry", "true_pose"] = "odometry",
        scores: Sequence[float] | None = None,
        keep_scans: bool = True,
        ids: Sequence[str] | None = None,
        meta: dict[str, Any] | None = None,
        submap: bool = False,
        submap_radius: float | None = None,
        submap_min_turn: float | None = None,
        submap_max_views: int | None = None,
        submap_align: bool = True,
        submap_check: bool = True,
    ) -> TopologicalMap:
        """A map whose places are the given scans of a run, joined in run order by edges.

        Parameters
        ----------
        scans : sequence of Scan
            The run (positions in this sequence are the scan indices).
        indices : iterable of int
            Positions of the place scans; duplicates are dropped, the run order is kept.
        features : sequence of FeatureSet, optional
            Features of *every* scan of the run (``features[i]`` of ``scans[i]``); extracted with
            ``extractor`` (default :func:`mcsmatch.extraction.extract_features`) when absent.
        pose_source : {"odometry", "true_pose"}
            Where ``Place.pose`` (the map frame) comes from. ``"odometry"`` is what a robot has;
            ``"true_pose"`` is a surveyed or SLAM-corrected map. Missing poses stay ``None``.
        scores : sequence of float, optional
            Distinctiveness of every scan (``scores[i]``), stored on the places.
        keep_scans : bool
            Keep the defining scans on the places (for plots; they are saved too).
        ids : sequence of str, optional
            Place ids; default ``"p{k}"`` in run order.
        submap : bool
            Make every place a local submap (:mod:`mcsmatch.recognition.submaps`): the scans
            within ``submap_radius`` metres of path that add a heading (``submap_min_turn`` rad,
            at most ``submap_max_views``), fused by the run's odometry; defaults
            :data:`~mcsmatch.recognition.submaps.SUBMAP_RADIUS` (4 m),
            :data:`~mcsmatch.recognition.submaps.SUBMAP_MIN_TURN` (60°),
            :data:`~mcsmatch.recognition.submaps.SUBMAP_MAX_VIEWS` (6). ``False`` (default):
            single-scan places, the paper's.
        submap_align : bool
            Refine the views' odometry poses by registering their raw endpoints
            (:func:`~mcsmatch.recognition.submaps.align_views`; default True: odometry over a few
            metres is off by decimetres and a tenth of a radian on some logs, CSAIL).
        submap_check : bool
            Then check every view against the others with the sensor model and re-register or
            drop those that disagree (:func:`~mcsmatch.recognition.submaps.check_views`;
            default True: a view fused askew makes its place recognised consistently wrong,
            freiburg-101's place p0). Only with ``submap_align``.

        Raises
        ------
        ScanError
            On an index outside the run, or mismatched lengths.
        """
        idx = sorted(set(int(i) for i in indices))
        n = len(scans)
        for i in idx:
            if not 0 <= i < n:
                raise ScanError(f"place index {i} outside the run (0..{n - 1})")
        if features is not None and len(features) != n:
            raise ScanError(f"features has {len(features)} entries for {n} scans")
        if scores is not None and len(scores) != n:
            raise ScanError(f"scores has {len(scores)} entries for {n} scans")
        if ids is not None and len(ids) != len(idx):
            raise ScanError(f"{len(ids)} ids for {len(idx)} places")
        cache: dict[int, FeatureSet] = {}

        def feats(j: int) -> FeatureSet:
            if features is not None:
                return features[j]
            if j not in cache:
                cache[j] = (extractor or default_extractor())(scans[j])
            return cache[j]

        lengths = path_lengths(scans)
        if submap:
            from .selection import run_poses
            from .submaps import (
                SUBMAP_MAX_VIEWS,
                SUBMAP_MIN_TURN,
                SUBMAP_RADIUS,
                align_views,
                check_views,
                fuse_features,
                submap_members,
            )

            run = run_poses(scans)
            radius = SUBMAP_RADIUS if submap_radius is None else float(submap_radius)
            turn = SUBMAP_MIN_TURN if submap_min_turn is None else float(submap_min_turn)
            most = SUBMAP_MAX_VIEWS if submap_max_views is None else int(submap_max_views)
        places = []
        for k, i in enumerate(idx):
            s = scans[i]
            f = feats(i)
            views: tuple = ()
            if submap and run[i] is not None:
                members = submap_members(scans, i, lengths=lengths, radius=radius,
                                         min_turn=turn, max_views=most)
                if len(members) > 1:
                    Ts = [run[i].inv() @ run[j] for j in members]
                    if submap_align:
                        Ts = align_views([(scans[j], T) for j, T in zip(members, Ts)])
                        if submap_check:
                            checked = check_views([(scans[j], T)
                                                   for j, T in zip(members, Ts)])
                            members = [j for j, T in zip(members, checked) if T is not None]
                            Ts = [T for T in checked if T is not None]
                if len(members) > 1:
                    f = fuse_features([(feats(j), T) for j, T in zip(members, Ts)])
                    views = tuple((scans[j], T) for j, T in zip(members, Ts))
            pose = s.odometry if pose_source == "odometry" else s.true_pose
            places.append(Place(
                id=ids[k] if ids is not None else f"p{k}", scan_index=i, features=f, pose=pose,
                odometry=s.odometry, true_pose=s.true_pose,
                score=scores[i] if scores is not None else float("nan"),
                scan=s if keep_scans else None, views=views if keep_scans else ()))
        edges = []
        for pa, pb in zip(places[:-1], places[1:]):
            if pa.odometry is not None and pb.odometry is not None:
                T = pa.odometry.inv() @ pb.odometry
            elif pa.pose is not None and pb.pose is not None:
                T = pa.pose.inv() @ pb.pose
            else:
                continue
            edges.append(Edge(pa.id, pb.id, T,
                              float(lengths[pb.scan_index] - lengths[pa.scan_index])))
        m = dict(meta or {})
        m.setdefault("pose_source", pose_source)
        m.setdefault("n_scans", n)
        if submap:
            m.setdefault("submap", {"radius": radius, "min_turn": turn, "max_views": most,
                                    "aligned": bool(submap_align),
                                    "checked": bool(submap_align and submap_check)})
        return cls(tuple(places), tuple(edges), m)

    # file format --------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready document written by :meth:`save` (format ``MAP_FORMAT``, version 2)."""
        return {
            "format": MAP_FORMAT,
            "version": MAP_VERSION,
            "meta": _jsonable(self.meta),
            "places": [_place_to_dict(p) for p in self.places],
            "edges": [{"a": e.a, "b": e.b, "T_a_b": list(e.T_a_b.as_xytheta()),
                       "length": e.length} for e in self.edges],
        }

    @classmethod
    def from_dict(cls, doc: Any) -> TopologicalMap:
        """Validate and build a map from a :meth:`to_dict` document.

        Raises
        ------
        MapFormatError
            When the document is not a mcsmatch map, is of a newer version, or is malformed.
        """
        if not isinstance(doc, dict) or doc.get("format") != MAP_FORMAT:
            raise MapFormatError(f"not a mcsmatch topological map (expected format {MAP_FORMAT!r})")
        version = doc.get("version")
        if not isinstance(version, int) or isinstance(version, bool) or version < 1:
            raise MapFormatError(f"map version must be a positive integer, got {version!r}")
        if version > MAP_VERSION:
            raise MapFormatError(f"map version {version} is newer than this mcsmatch supports "
                                 f"({MAP_VERSION}); upgrade mcsmatch")
        places_doc, edges_doc = doc.get("places"), doc.get("edges", [])
        if not isinstance(places_doc, list) or not isinstance(edges_doc, list):
            raise MapFormatError("map 'places' and 'edges' must be lists")
        meta = doc.get("meta", {})
        if not isinstance(meta, dict):
            raise MapFormatError("map 'meta' must be an object")
        try:
            places = tuple(_place_from_dict(p, k) for k, p in enumerate(places_doc))
            edges = []
            for k, e in enumerate(edges_doc):
                if not isinstance(e, dict):
                    raise MapFormatError(f"edge {k} is not an object")
                edges.append(Edge(_str(e, "a", f"edge {k}"), _str(e, "b", f"edge {k}"),
                                  _pose(e.get("T_a_b"), f"edge {k} T_a_b", required=True),
                                  _float(e.get("length"), f"edge {k} length")))
            return cls(places, tuple(edges), meta)
        except MapFormatError:
            raise
        except (ScanError, TypeError, ValueError, KeyError) as exc:
            raise MapFormatError(f"malformed map: {exc}") from exc

    def save(self, path: str | os.PathLike) -> None:
        """Write the map as JSON; gzipped when ``path`` ends in ``.gz``."""
        text = json.dumps(self.to_dict(), separators=(",", ":"))
        path = os.fspath(path)
        if path.endswith(".gz"):
            with gzip.open(path, "wt", encoding="utf-8") as fh:
                fh.write(text)
        else:
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(text)

    @classmethod
    def load(cls, path: str | os.PathLike) -> TopologicalMap:
        """Read and validate a map file (plain or gzipped JSON, detected by its first bytes).

        Raises
        ------
        MapFormatError
            Corrupt (not JSON, truncated gzip), foreign or future-version file.
        OSError
            When the file cannot be read at all (missing, permissions).
        """
        path = os.fspath(path)
        with open(path, "rb") as fh:
            raw = fh.read()
        if raw[:4] == b"PK\x03\x04":  # a zip: the .npz global map of `localise --save-map`
            raise MapFormatError(
                f"{path}: a global map saved by `mcsmatch localise --save-map` (.npz), not a "
                "topological map: this command takes the .json[.gz] of `evaluate --save-map`")
        try:
            if raw[:2] == b"\x1f\x8b":
                raw = gzip.decompress(raw)
            doc = json.loads(raw.decode("utf-8"))
        except (OSError, EOFError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise MapFormatError(f"{path}: not a readable map file ({exc})") from exc
        try:
            return cls.from_dict(doc)
        except MapFormatError as exc:
            raise MapFormatError(f"{path}: {exc}") from exc

    def __repr__(self) -> str:
        return f"TopologicalMap({len(self.places)} places, {len(self.edges)} edges)"



# --------------------------------------------------------------------------------------------
# serialisation helpers
# --------------------------------------------------------------------------------------------
def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value, default=str))


def _encode_floats(a: NDArray[np.float64]) -> list:
    """Floats to JSON: NaN -> null, +inf -> "inf", -inf -> "-inf"."""
    out: list = []
    for v in a.tolist():
        if math.isfinite(v):
            out.append(v)
        elif math.isnan(v):
            out.append(None)
        else:
            out.append("inf" if v > 0 else "-inf")
    return out


def _decode_floats(values: Any, what: str) -> NDArray[np.float64]:
    if not isinstance(values, list):
        raise MapFormatError(f"{what} must be a list")
    out = np.empty(len(values))
    for k, v in enumerate(values):
        if v is None:
            out[k] = np.nan
        elif v in ("inf", "-inf"):
            out[k] = np.inf if v == "inf" else -np.inf
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out[k] = v
        else:
            raise MapFormatError(f"{what}[{k}] is not a number: {v!r}")
    return out


def _place_to_dict(p: Place) -> dict[str, Any]:
    f = p.features
    d: dict[str, Any] = {
        "id": p.id,
        "scan_index": p.scan_index,
        "pose": None if p.pose is None else list(p.pose.as_xytheta()),
        "odometry": None if p.odometry is None else list(p.odometry.as_xytheta()),
        "true_pose": None if p.true_pose is None else list(p.true_pose.as_xytheta()),
        "score": None if not math.isfinite(p.score) else p.score,
        "features": {
            "points": f.points.tolist(),
            "point_kinds": f.point_kinds.tolist(),
            "line_rho": f.line_rho.tolist(),
            "line_alpha": f.line_alpha.tolist(),
            "line_endpoints": f.line_endpoints.tolist(),
            "line_residual": f.line_residual.tolist(),
            "line_n_points": f.line_n_points.tolist(),
        },
        "scan": None,
    }
    if p.scan is not None:
        d["scan"] = _scan_to_dict(p.scan)
    if p.views:
        d["views"] = [{"scan": _scan_to_dict(v), "T_place_view": list(T.as_xytheta())}
                      for v, T in p.views]
    return d


def _scan_to_dict(s: Scan) -> dict[str, Any]:
    return {"ranges": _encode_floats(s.ranges), "angles": s.angles.tolist(),
            "timestamp": s.timestamp, "max_range": s.max_range, "min_range": s.min_range,
            "index": s.index,
            "odometry": None if s.odometry is None else list(s.odometry.as_xytheta()),
            "true_pose": None if s.true_pose is None else list(s.true_pose.as_xytheta())}


def _scan_from_dict(sd: Any, what: str, odometry: Pose2D | None = None,
                    true_pose: Pose2D | None = None) -> Scan:
    if not isinstance(sd, dict):
        raise MapFormatError(f"{what} must be an object")
    if "odometry" in sd:
        odometry = _pose(sd.get("odometry"), f"{what} odometry")
    if "true_pose" in sd:
        true_pose = _pose(sd.get("true_pose"), f"{what} true_pose")
    try:
        return Scan(ranges=_decode_floats(sd.get("ranges"), f"{what} ranges"),
                    angles=_decode_floats(sd.get("angles"), f"{what} angles"),
                    timestamp=_float(sd.get("timestamp", 0.0), f"{what} timestamp"),
                    max_range=_float(sd.get("max_range"), f"{what} max_range"),
                    min_range=_float(sd.get("min_range", 0.0), f"{what} min_range"),
                    odometry=odometry, true_pose=true_pose, index=int(sd.get("index", -1)))
    except ScanError as exc:
        raise MapFormatError(f"{what}: bad scan ({exc})") from exc


def _str(d: dict, key: str, what: str) -> str:
    v = d.get(key)
    if not isinstance(v, str) or not v:
        raise MapFormatError(f"{what}: '{key}' must be a non-empty string")
    return v


def _float(v: Any, what: str) -> float:
    if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
        raise MapFormatError(f"{what} must be a finite number, got {v!r}")
    return float(v)


def _pose(v: Any, what: str, *, required: bool = False) -> Pose2D | None:
    if v is None and not required:
        return None
    if not isinstance(v, list) or len(v) != 3:
        raise MapFormatError(f"{what} must be [x, y, theta]")
    return Pose2D(*(_float(x, what) for x in v))


def _place_from_dict(d: Any, k: int) -> Place:
    what = f"place {k}"
    if not isinstance(d, dict):
        raise MapFormatError(f"{what} is not an object")
    pid = _str(d, "id", what)
    si = d.get("scan_index")
    if not isinstance(si, int) or isinstance(si, bool):
        raise MapFormatError(f"{what}: 'scan_index' must be an integer")
    fd = d.get("features")
    if not isinstance(fd, dict):
        raise MapFormatError(f"{what}: 'features' must be an object")
    missing = {"points", "point_kinds", "line_rho", "line_alpha", "line_endpoints",
               "line_residual", "line_n_points"} - set(fd)
    if missing:
        raise MapFormatError(f"{what}: features lack {sorted(missing)}")
    try:
        feats = FeatureSet.from_arrays(**{key: fd[key] for key in (
            "points", "point_kinds", "line_rho", "line_alpha", "line_endpoints",
            "line_residual", "line_n_points")})
    except (ScanError, TypeError, ValueError) as exc:
        raise MapFormatError(f"{what}: bad features ({exc})") from exc
    score = d.get("score")
    scan = None
    sd = d.get("scan")
    if sd is not None:
        scan = _scan_from_dict(sd, f"{what} scan", _pose(d.get("odometry"), f"{what} odometry"),
                               _pose(d.get("true_pose"), f"{what} true_pose"))
    vd = d.get("views", [])
    if not isinstance(vd, list):
        raise MapFormatError(f"{what}: 'views' must be a list")
    views = []
    for j, v in enumerate(vd):
        if not isinstance(v, dict):
            raise MapFormatError(f"{what} view {j} is not an object")
        views.append((_scan_from_dict(v.get("scan"), f"{what} view {j} scan"),
                      _pose(v.get("T_place_view"), f"{what} view {j} T_place_view",
                            required=True)))
    return Place(id=pid, scan_index=si, features=feats,
                 pose=_pose(d.get("pose"), f"{what} pose"),
                 odometry=_pose(d.get("odometry"), f"{what} odometry"),
                 true_pose=_pose(d.get("true_pose"), f"{what} true_pose"),
                 score=float("nan") if score is None else _float(score, f"{what} score"),
                 scan=scan, views=tuple(views))


def default_extractor() -> Callable[[Scan], FeatureSet]:
    """:func:`mcsmatch.extraction.extract_features` with its default parameters (imported late:
    the map model does not need the extractor)."""
    from ..extraction import extract_features

    return extract_features

