"""Topological maps of distinctive places and place recognition along a run (§6-§7, Bailey et al.).

A :class:`TopologicalMap` is a graph: its nodes are :class:`Place` objects (the features seen from
the place pose, an id, the pose when known), its edges are :class:`Edge` objects (the path between
two places that follow each other along the run that built the map: the odometry relative pose and
the path length). The paper's map has six nodes chosen by hand; here they can be chosen

* by the user, as scan indices (:meth:`TopologicalMap.from_run`);
* evenly by distance travelled (:func:`choose_places_evenly`, the paper's "arbitrary" places);
* automatically by **distinctiveness** (:func:`choose_places`), as §7 and §8 ask: one place per
  stretch of path, the scan whose features best constrain a pose, where each feature counts by how
  stably it is re-observed in the neighbouring scans (:func:`distinctiveness`).

Recognition (:func:`match_places`, :func:`recognise_run`) matches a scan's features against the
places (all of them, or those within an odometry ``window``) and accepts a match by the matcher's
rules plus one of three gates:

* ``"odometry"``: the matched pose must agree with the odometry-predicted pose of the scan in the
  place's frame within the matcher's gate (0.4 m, 0.1 rad by default; §4 step 5, §6);
* ``"anchored"``: the same gate, but the prediction starts from the last place recognised
  (:class:`OdometryAnchor`): the map's relative pose from that place to this one, composed with
  the odometry since that recognition. This is what the paper's remark that "the error
  accumulation between nodes would be small if distances between nodes were small" asks for:
  raw odometry drifts over a long loop, the odometry since the last node does not;
* ``"none"``: the matcher's rules only (at least ``N`` verified features);
* ``"mutual"``: the §6 alternative that needs no encoders: a place is accepted only when another
  place matched in the same scan agrees with it, i.e. the relative pose of the two places implied
  by the two matches agrees with their relative pose in the map within the gate
  (:func:`mutual_validation`).

Map files are versioned JSON (``.json``, or gzipped when the name ends in ``.gz``), validated on
load: a corrupt, foreign or future-version file raises :class:`~mcsmatch.errors.MapFormatError`.
"""

from __future__ import annotations

import gzip
import json
import logging
import math
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from .errors import MapFormatError, ScanError
from .features import FeatureSet
from .geometry import Pose2D, wrap_angle
from .scan import Scan

logger = logging.getLogger(__name__)

__all__ = [
    "MAP_FORMAT",
    "MAP_VERSION",
    "Place",
    "Edge",
    "TopologicalMap",
    "Distinctiveness",
    "PlaceMatch",
    "Gate",
    "distinctiveness",
    "information_matrix",
    "path_lengths",
    "choose_places_evenly",
    "choose_places",
    "predicted_pose",
    "match_places",
    "mutual_validation",
    "OdometryAnchor",
    "recognise_run",
]

MAP_FORMAT = "mcsmatch.topological_map"
MAP_VERSION = 1

Gate = Literal["odometry", "anchored", "none", "mutual"]
_GATES = ("odometry", "anchored", "none", "mutual")


# --------------------------------------------------------------------------------------------
# data types
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False, slots=True)
class Place:
    """A distinctive place: the features of the single scan taken from the place pose (§6).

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
        The defining scan (kept for plots; not needed for matching).
    """

    id: str
    scan_index: int
    features: FeatureSet
    pose: Pose2D | None = None
    odometry: Pose2D | None = None
    true_pose: Pose2D | None = None
    score: float = float("nan")
    scan: Scan | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not self.id:
            raise ScanError(f"Place.id must be a non-empty string, got {self.id!r}")
        if not isinstance(self.features, FeatureSet):
            raise ScanError("Place.features must be a FeatureSet")
        object.__setattr__(self, "scan_index", int(self.scan_index))
        object.__setattr__(self, "score", float(self.score))

    def __repr__(self) -> str:
        return (f"Place({self.id!r}, scan={self.scan_index}, {self.features!r}, "
                f"pose={self.pose})")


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
        if features is None:
            extract = extractor or _default_extractor()
        places = []
        for k, i in enumerate(idx):
            s = scans[i]
            f = features[i] if features is not None else extract(s)
            pose = s.odometry if pose_source == "odometry" else s.true_pose
            places.append(Place(
                id=ids[k] if ids is not None else f"p{k}", scan_index=i, features=f, pose=pose,
                odometry=s.odometry, true_pose=s.true_pose,
                score=scores[i] if scores is not None else float("nan"),
                scan=s if keep_scans else None))
        lengths = path_lengths(scans)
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
        return cls(tuple(places), tuple(edges), m)

    # file format --------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready document written by :meth:`save` (format ``MAP_FORMAT``, version 1)."""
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
        s = p.scan
        d["scan"] = {"ranges": _encode_floats(s.ranges), "angles": s.angles.tolist(),
                     "timestamp": s.timestamp, "max_range": s.max_range,
                     "min_range": s.min_range, "index": s.index}
    return d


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
        if not isinstance(sd, dict):
            raise MapFormatError(f"{what}: 'scan' must be an object or null")
        try:
            scan = Scan(ranges=_decode_floats(sd.get("ranges"), f"{what} scan ranges"),
                        angles=_decode_floats(sd.get("angles"), f"{what} scan angles"),
                        timestamp=_float(sd.get("timestamp", 0.0), f"{what} timestamp"),
                        max_range=_float(sd.get("max_range"), f"{what} max_range"),
                        min_range=_float(sd.get("min_range", 0.0), f"{what} min_range"),
                        odometry=_pose(d.get("odometry"), f"{what} odometry"),
                        true_pose=_pose(d.get("true_pose"), f"{what} true_pose"),
                        index=int(sd.get("index", -1)))
        except ScanError as exc:
            raise MapFormatError(f"{what}: bad scan ({exc})") from exc
    return Place(id=pid, scan_index=si, features=feats,
                 pose=_pose(d.get("pose"), f"{what} pose"),
                 odometry=_pose(d.get("odometry"), f"{what} odometry"),
                 true_pose=_pose(d.get("true_pose"), f"{what} true_pose"),
                 score=float("nan") if score is None else _float(score, f"{what} score"),
                 scan=scan)


def _default_extractor() -> Callable[[Scan], FeatureSet]:
    from .extraction import extract_features

    return extract_features


# --------------------------------------------------------------------------------------------
# distinctiveness and place selection (§7)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Distinctiveness:
    """How good a scan is as a distinctive place (§7's confidence measure).

    Attributes
    ----------
    n_features : int
        Point and line features in the scan.
    stability : float
        Mean re-observation weight of the features in the neighbouring scans, in [0, 1].
    min_eigenvalue : float
        Smallest eigenvalue of the stability-weighted information matrix of the pose
        (:func:`information_matrix`), in "features" (1/m^2 for unit noise): how well the stable
        features constrain x, y and theta (the GPS dilution-of-precision analogy of §7).
    score : float
        The selection score, ``min_eigenvalue``.
    """

    n_features: int
    stability: float
    min_eigenvalue: float
    score: float


def information_matrix(features: FeatureSet, weights: NDArray[np.float64] | None = None, *,
                       length_scale: float = 1.0) -> NDArray[np.float64]:
    """The 3x3 information matrix of a pose ``(x, y, theta)`` fitted to these features.

    Parameters
    ----------
    features : FeatureSet
        In the scan frame (metres).
    weights : ndarray, shape (P + L,), optional
        Per-feature weights (points first, then lines), e.g. re-observation rates; default 1.
    length_scale : float
        Metres per radian used to put ``theta`` on the scale of the translations (1 m: a rotation
        of 1 rad counts as 1 m at 1 m range).

    Returns
    -------
    ndarray, shape (3, 3)
        ``sum_i w_i J_i^T J_i`` for unit noise, in the coordinates ``(x, y, theta *
        length_scale)``. A point ``p`` has ``J = [[1, 0, -p_y / s], [0, 1, p_x / s]]``; a line
        with normal ``n`` has an offset row ``[n_x, n_y, 0]`` and an angle row ``[0, 0, 1 / s]``
        (``s = length_scale``). Parallel lines leave the direction along them unconstrained
        (a corridor), which the smallest eigenvalue shows. O(P + L).
    """
    n = features.n_features
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64).reshape(n)
    info = np.zeros((3, 3))
    P = features.n_points
    if P:
        x, y = features.points[:, 0] / length_scale, features.points[:, 1] / length_scale
        wp = w[:P]
        sw, sx, sy = wp.sum(), (wp * x).sum(), (wp * y).sum()
        info += np.array([[sw, 0.0, -sy], [0.0, sw, sx],
                          [-sy, sx, (wp * (x * x + y * y)).sum()]])
    if features.n_lines:
        nrm = features.line_normals
        wl = w[P:]
        info[:2, :2] += (nrm * wl[:, None]).T @ nrm
        info[2, 2] += wl.sum() / length_scale**2
    return info


def _reobserved(f: FeatureSet, g_in_f: FeatureSet, radius: float,
                angle_tol: float) -> NDArray[np.bool_]:
    """``(P + L,)`` bool: features of ``f`` with a counterpart in ``g`` (already in f's frame)."""
    out = np.zeros(f.n_features, dtype=bool)
    if f.n_points and g_in_f.n_points:
        d = np.hypot(f.points[:, None, 0] - g_in_f.points[None, :, 0],
                     f.points[:, None, 1] - g_in_f.points[None, :, 1])
        out[:f.n_points] = d.min(axis=1) < radius
    if f.n_lines and g_in_f.n_lines:
        da = np.abs(wrap_angle(f.line_alpha[:, None] - g_in_f.line_alpha[None, :]))
        dr = np.abs(f.line_rho[:, None] - g_in_f.line_rho[None, :])
        out[f.n_points:] = np.any((da < angle_tol) & (dr < radius), axis=1)
    return out


def distinctiveness(features: Sequence[FeatureSet], poses: Sequence[Pose2D | None], k: int, *,
                    neighbours: int = 2, radius: float = 0.5,
                    angle_tol: float = 0.1) -> Distinctiveness:
    """Distinctiveness of scan ``k`` of a run (§7: count, stability and geometry of features).

    Parameters
    ----------
    features : sequence of FeatureSet
        Features of every scan of the run.
    poses : sequence of Pose2D or None
        A pose per scan in one frame (odometry is enough: only neighbouring scans are compared).
    k : int
        The scan to score.
    neighbours : int
        How many scans on each side are checked for re-observation.
    radius, angle_tol : float
        A point is re-observed when a neighbour's feature mapped into scan ``k``'s frame lies
        within ``radius`` (m); a line when normals agree within ``angle_tol`` (rad) and offsets
        within ``radius``.

    Returns
    -------
    Distinctiveness
        ``score`` is the smallest eigenvalue of :func:`information_matrix` with each feature
        weighted by its re-observation rate (the fraction of neighbours that see it again).

    Notes
    -----
    Implements the confidence measure §7 proposes for automatic place generation. Without poses
    (or neighbours) every feature has weight 1. O(neighbours * P^2) per scan.
    """
    f = features[k]
    n = f.n_features
    if n == 0:
        return Distinctiveness(0, 0.0, 0.0, 0.0)
    counts = np.zeros(n)
    seen = 0
    for j in range(max(0, k - neighbours), min(len(features), k + neighbours + 1)):
        if j == k or poses[k] is None or poses[j] is None:
            continue
        T_k_j = poses[k].inv() @ poses[j]
        counts += _reobserved(f, features[j].transformed(T_k_j), radius, angle_tol)
        seen += 1
    w = counts / seen if seen else np.ones(n)
    lam = float(np.linalg.eigvalsh(information_matrix(f, w))[0])
    lam = max(lam, 0.0)
    return Distinctiveness(n, float(w.mean()), lam, lam)


def _run_poses(scans: Sequence[Scan]) -> list[Pose2D | None]:
    """Odometry where every scan has it, else the true poses where every scan has them."""
    if all(s.odometry is not None for s in scans):
        return [s.odometry for s in scans]
    if all(s.true_pose is not None for s in scans):
        return [s.true_pose for s in scans]
    return [s.odometry for s in scans]


def path_lengths(scans: Sequence[Scan]) -> NDArray[np.float64]:
    """Cumulative distance travelled (m) at each scan, from odometry (else the true poses).

    Shape ``(n,)``, starting at 0. Scans without any pose add no distance.
    """
    poses = _run_poses(scans)
    out = np.zeros(len(scans))
    for i in range(1, len(scans)):
        a, b = poses[i - 1], poses[i]
        step = 0.0 if a is None or b is None else math.hypot(b.x - a.x, b.y - a.y)
        out[i] = out[i - 1] + step
    return out


def choose_places_evenly(scans: Sequence[Scan], n: int) -> list[int]:
    """``n`` place indices spread evenly by distance travelled (the paper's six "arbitrary" places).

    The k-th place is the first scan past ``(k + 0.5) / n`` of the path length. O(len(scans)).

    Examples
    --------
    >>> scans = [Scan.from_fov([1.0] * 3, odometry=Pose2D(float(i), 0.0, 0.0)) for i in range(10)]
    >>> choose_places_evenly(scans, 3)
    [2, 5, 8]
    """
    if n < 1:
        raise ValueError("n must be at least 1")
    if not scans:
        return []
    L = path_lengths(scans)
    total = L[-1]
    if total <= 0:
        return sorted(set(np.linspace(0, len(scans) - 1, n).round().astype(int).tolist()))
    targets = (np.arange(n) + 0.5) / n * total
    idx = np.searchsorted(L, targets, side="left")
    return sorted(set(np.minimum(idx, len(scans) - 1).tolist()))


def choose_places(
    scans: Sequence[Scan],
    features: Sequence[FeatureSet],
    *,
    spacing: float = 4.0,
    method: Literal["distinctive", "distance"] = "distinctive",
    min_separation: float | None = None,
    same_heading: float | None = None,
    min_features: int = 6,
    neighbours: int = 2,
    return_scores: bool = False,
) -> list[int] | tuple[list[int], list[float]]:
    """Choose distinctive places automatically along a run (§7, §8).

    The run is cut into stretches of ``spacing`` metres travelled (odometry); each stretch gets at
    most one place: with ``method="distinctive"`` the scan of highest :func:`distinctiveness`
    score, with ``method="distance"`` its first scan. A candidate is skipped when it has fewer than
    ``min_features`` features, or when it lies within ``min_separation`` (default
    ``spacing / 2``) of a place already chosen *and* faces within ``same_heading`` of it, by the
    run's poses (odometry): a revisit is the same place, to be recognised, not a new node. A
    place is a pose, position and orientation (§1), and a 180° laser passing the other way sees
    other features: with ``same_heading`` (rad, e.g. ``pi / 2``) a revisit facing more than that
    away from every nearby place makes a new place. The default ``None`` compares positions only
    (on Intel ``pi / 2`` makes 86 places instead of 53 and the run 60% longer).

    Parameters
    ----------
    scans, features : sequences of the same length
        The run and the features of every scan.
    spacing : float
        Stretch length in metres.
    return_scores : bool
        Also return the score of every scan (for :meth:`TopologicalMap.from_run`).

    Returns
    -------
    list of int, or (list of int, list of float)
        Place indices in run order (and the per-scan scores).

    Notes
    -----
    O(n * neighbours * P^2) for n scans of P features. The poses used are the run's odometry
    (the true poses only when odometry is absent): drift can at worst duplicate a place.
    """
    if len(scans) != len(features):
        raise ScanError(f"{len(features)} feature sets for {len(scans)} scans")
    if not spacing > 0:
        raise ValueError("spacing must be positive")
    if method not in ("distinctive", "distance"):
        raise ValueError(f"method must be 'distinctive' or 'distance', got {method!r}")
    sep = spacing / 2.0 if min_separation is None else float(min_separation)
    poses = _run_poses(scans)
    L = path_lengths(scans)
    if method == "distinctive":
        scores = [distinctiveness(features, poses, k, neighbours=neighbours).score
                  for k in range(len(scans))]
    else:
        scores = [float(f.n_features) for f in features]
    chosen: list[int] = []
    stretch = np.floor(L / spacing).astype(int)
    for s in np.unique(stretch):
        members = np.nonzero(stretch == s)[0]
        members = [int(i) for i in members if features[i].n_features >= min_features]
        if method == "distinctive":
            members.sort(key=lambda i: -scores[i])
        for i in members:
            p = poses[i]
            if p is not None and any(
                    poses[c] is not None and math.hypot(p.x - poses[c].x, p.y - poses[c].y) < sep
                    and (same_heading is None
                         or abs(float(wrap_angle(p.theta - poses[c].theta))) <= same_heading)
                    for c in chosen):
                continue
            chosen.append(i)
            break
    chosen.sort()
    logger.debug("chose %d places over %.1f m (spacing %.1f m)", len(chosen), L[-1] if len(L)
                 else 0.0, spacing)
    return (chosen, scores) if return_scores else chosen


# --------------------------------------------------------------------------------------------
# recognition (§4 step 5, §6)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False, slots=True)
class PlaceMatch:
    """The outcome of matching one scan against one place.

    Attributes
    ----------
    place_id : str
    result : MatchResult
        The matcher's result (``result.T_ref_query`` is ``T_place_scan``).
    predicted : Pose2D or None
        Odometry-predicted ``T_place_scan`` (when both have odometry).
    candidate : bool
        At least ``N`` verified features (the matcher's rule before any gate).
    accepted : bool
        Recognised under the chosen gate.
    validated_by : tuple of str
        With the mutual gate, the ids of the places that agree with this match.
    """

    place_id: str
    result: Any
    predicted: Pose2D | None
    candidate: bool
    accepted: bool
    validated_by: tuple[str, ...] = ()

    def __bool__(self) -> bool:
        return self.accepted


def predicted_pose(place: Place, odometry: Pose2D | None) -> Pose2D | None:
    """Odometry prediction of a scan's pose in a place's frame: ``T_odom_place^-1 @ T_odom_scan``.

    Valid when the place was taken from the same run (one odometry frame); ``None`` without
    odometry on either side.
    """
    if place.odometry is None or odometry is None:
        return None
    return place.odometry.inv() @ odometry


def mutual_validation(matches: Sequence[PlaceMatch], tmap: TopologicalMap, *,
                      gate_distance: float = 0.4, gate_angle: float = 0.1,
                      min_support: int = 1) -> dict[str, tuple[str, ...]]:
    """The §6 check that needs no encoders: places recognised in one scan validate each other.

    Two candidate matches of one scan to places ``A`` and ``B`` give ``T_A_s`` and ``T_B_s``, so
    ``T_A_B = T_A_s @ T_B_s^-1``; they agree when that is within the gate of the map's
    ``T_map_A^-1 @ T_map_B`` (both places need a map pose).

    Returns
    -------
    dict
        For each candidate place id, the ids that agree with it; a place is validated when it has
        at least ``min_support`` of them (only validated places are keys). O(C^2) for C candidates.
    """
    cands = [m for m in matches if m.candidate and m.result.T_ref_query is not None
             and tmap[m.place_id].pose is not None]
    support: dict[str, list[str]] = {m.place_id: [] for m in cands}
    for i, a in enumerate(cands):
        for b in cands[i + 1:]:
            T_A_B_seen = a.result.T_ref_query @ b.result.T_ref_query.inv()
            T_A_B_map = tmap[a.place_id].pose.inv() @ tmap[b.place_id].pose
            d = math.hypot(T_A_B_seen.x - T_A_B_map.x, T_A_B_seen.y - T_A_B_map.y)
            ang = abs(float(wrap_angle(T_A_B_seen.theta - T_A_B_map.theta)))
            if d <= gate_distance and ang <= gate_angle:
                support[a.place_id].append(b.place_id)
                support[b.place_id].append(a.place_id)
    return {k: tuple(v) for k, v in support.items() if len(v) >= min_support}


class OdometryAnchor:
    """Predicts a scan's pose in a place from the last place recognised (the ``anchored`` gate).

    After a recognition of place ``a`` at scan ``k`` (pose ``T_a_k``), the pose of a later scan
    ``i`` in place ``p`` is predicted as ``T_p_a @ T_a_k @ T_k_i``, where ``T_p_a`` comes from the
    map poses of the two places and ``T_k_i`` from the odometry since scan ``k``. Before the
    first recognition (or for places without a map pose) it falls back to
    :func:`predicted_pose` (raw odometry in one frame). O(1) per prediction.

    Odometry error grows with the distance travelled, so with ``lengths`` (the cumulative path
    length of every scan of the run, :func:`path_lengths`; the map built from the same run) and
    ``current`` (the index of the scan being predicted) it takes whichever prediction rests on
    less odometry: the raw one (path between the place's scan and this one) or the anchored one
    (path since the anchor plus the path between the two places when the map was built).

    Examples
    --------
    >>> f = FeatureSet.from_points([[1.0, 0.0], [0.0, 1.0], [2.0, 2.0]])
    >>> m = TopologicalMap((Place("a", 0, f, pose=Pose2D(0, 0, 0), odometry=Pose2D(0, 0, 0)),
    ...                     Place("b", 5, f, pose=Pose2D(4, 0, 0), odometry=Pose2D(4, 0, 0))))
    >>> anchor = OdometryAnchor(m)
    >>> anchor.update("a", Pose2D(0.5, 0.0, 0.0), odometry=Pose2D(30.0, 1.0, 0.0))  # drifted
    >>> anchor.predict(m["b"], Pose2D(33.0, 1.0, 0.0)).as_xytheta()  # 3 m further by odometry
    (-0.5, 0.0, 0.0)
    """

    def __init__(self, tmap: TopologicalMap, lengths: Sequence[float] | None = None) -> None:
        self.tmap = tmap
        self.lengths = None if lengths is None else np.asarray(lengths, dtype=float)
        self.current: int | None = None
        self.anchor: tuple[str, Pose2D, Pose2D, int | None] | None = None

    def _length(self, i: int | None) -> float:
        L = self.lengths
        if L is None or i is None or not 0 <= i < len(L):
            return math.nan
        return float(L[i])

    def predict(self, place: Place, odometry: Pose2D | None) -> Pose2D | None:
        """Predicted ``T_place_scan`` for a scan with this odometry (``None`` if unknown)."""
        raw = predicted_pose(place, odometry)
        if self.anchor is None or odometry is None:
            return raw
        a_id, T_a_k, odom_k, k = self.anchor
        a = self.tmap[a_id]
        if a.pose is None or place.pose is None:
            return raw
        anchored = (place.pose.inv() @ a.pose) @ T_a_k @ (odom_k.inv() @ odometry)
        if raw is None or self.lengths is None:
            return anchored
        here, at_p = self._length(self.current), self._length(place.scan_index)
        raw_cost = abs(here - at_p)
        anc_cost = abs(here - self._length(k)) + abs(self._length(a.scan_index) - at_p)
        if math.isnan(raw_cost) or math.isnan(anc_cost):
            return anchored
        return anchored if anc_cost < raw_cost else raw

    def update(self, place_id: str, T_place_scan: Pose2D, odometry: Pose2D | None) -> None:
        """Anchor on a recognition of ``place_id`` at a scan with this odometry."""
        if odometry is not None:
            self.anchor = (place_id, T_place_scan, odometry, self.current)

    def update_from(self, matches: Sequence[PlaceMatch], odometry: Pose2D | None) -> None:
        """Anchor on the accepted match with the most features, if any."""
        best = max((m for m in matches if m.accepted and m.result.T_ref_query is not None),
                   key=lambda m: m.result.n_matched, default=None)
        if best is not None:
            self.update(best.place_id, best.result.T_ref_query, odometry)


def match_places(
    features: FeatureSet,
    tmap: TopologicalMap,
    matcher: Any,
    *,
    odometry: Pose2D | None = None,
    gate: Gate = "odometry",
    window: float | None = None,
    exclude: Iterable[str] = (),
    predict: Callable[[Place, Pose2D | None], Pose2D | None] | None = None,
) -> list[PlaceMatch]:
    """Match one scan's features against the places of a map (§4 step 5, §6).

    Parameters
    ----------
    features : FeatureSet
        The scan's features (sensor frame).
    tmap : TopologicalMap
    matcher : Matcher
        Any registered matcher (``matcher.match(ref, query, predicted=...)``).
    odometry : Pose2D, optional
        The scan's raw odometry, in the same frame as the places' (same run).
    gate : {"odometry", "none", "mutual"}
        See the module docstring. ``"odometry"`` needs odometry on the scan and the place; a
        place without a prediction is matched without the gate.
    window : float, optional
        Only places whose odometry-predicted distance from the scan is at most this (m) are
        tried (places without a prediction are always tried). ``None`` tries every place.
    exclude : iterable of str
        Place ids not to try (e.g. the place defined by this very scan).
    predict : callable, optional
        ``predict(place, odometry) -> T_place_scan`` replacing :func:`predicted_pose` (e.g.
        :meth:`OdometryAnchor.predict`); ``gate="anchored"`` without it is the odometry gate.

    Returns
    -------
    list of PlaceMatch
        One per place tried, in map order; ``[m for m in out if m]`` are the recognised places.
        O(places * matcher cost).
    """
    if gate not in _GATES:
        raise ValueError(f"gate must be one of {_GATES}, got {gate!r}")
    skip = set(exclude)
    min_n = matcher.acceptance.min_matches
    out: list[PlaceMatch] = []
    for place in tmap.places:
        if place.id in skip:
            continue
        pred = (predict or predicted_pose)(place, odometry)
        # the window is always measured with the raw odometry, as evaluate_run does, so the
        # sequential and the parallel runs try the same places
        raw = pred if predict is None else predicted_pose(place, odometry)
        if window is not None and raw is not None and raw.distance > window:
            continue
        res = matcher.match(place.features, features,
                            predicted=pred if gate in ("odometry", "anchored") else None)
        candidate = res.T_ref_query is not None and res.n_matched >= min_n
        accepted = bool(res.accepted) if gate != "mutual" else False
        out.append(PlaceMatch(place.id, res, pred, candidate, accepted))
    if gate == "mutual":
        acc = matcher.acceptance
        valid = mutual_validation(out, tmap, gate_distance=acc.gate_distance,
                                  gate_angle=acc.gate_angle)
        out = [PlaceMatch(m.place_id, m.result, m.predicted, m.candidate,
                          m.place_id in valid, valid.get(m.place_id, ())) for m in out]
    return out


def recognise_run(
    scans: Sequence[Scan],
    tmap: TopologicalMap,
    matcher: Any,
    *,
    features: Sequence[FeatureSet] | None = None,
    gate: Gate = "odometry",
    window: float | None = None,
    exclude_own: bool = True,
) -> list[list[PlaceMatch]]:
    """Recognise places along a run: :func:`match_places` for every scan, sequentially.

    ``features`` (one per scan) are extracted once when absent. With ``exclude_own`` the place
    defined by scan ``i`` (``place.scan_index == i``) is not matched against scan ``i``; this
    assumes the map was built from this run. For evaluation against ground truth and parallel
    runs use :func:`mcsmatch.evaluation.evaluate_run`.
    """
    if features is None:
        extract = _default_extractor()
        features = [extract(s) for s in scans]
    if len(features) != len(scans):
        raise ScanError(f"{len(features)} feature sets for {len(scans)} scans")
    own: dict[int, list[str]] = {}
    if exclude_own:
        for p in tmap.places:
            own.setdefault(p.scan_index, []).append(p.id)
    anchor = OdometryAnchor(tmap, path_lengths(scans)) if gate == "anchored" else None
    out = []
    for i, (s, f) in enumerate(zip(scans, features)):
        if anchor is not None:
            anchor.current = i
        pms = match_places(f, tmap, matcher, odometry=s.odometry, gate=gate, window=window,
                           exclude=own.get(i, ()),
                           predict=None if anchor is None else anchor.predict)
        if anchor is not None:
            anchor.update_from(pms, s.odometry)
        out.append(pms)
    return out
