"""Choosing the places of a map along a run (§7, §8 of Bailey et al.).

Places can be chosen

* by the user, as scan indices (:meth:`~mcsmatch.recognition.TopologicalMap.from_run`);
* evenly by distance travelled (:func:`choose_places_evenly`, the paper's "arbitrary" places);
* automatically by **distinctiveness** (:func:`choose_places`), as §7 and §8 ask: one place per
  stretch of path, the scan whose features best constrain a pose, where each feature counts by how
  stably it is re-observed in the neighbouring scans (:func:`distinctiveness`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ..errors import ScanError
from ..features import FeatureSet
from ..geometry import Pose2D, wrap_angle
from ..scan import Scan

logger = logging.getLogger(__name__)

__all__ = ["Distinctiveness", "information_matrix", "distinctiveness", "run_poses",
           "path_lengths", "choose_places_evenly", "choose_places"]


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


def run_poses(scans: Sequence[Scan]) -> list[Pose2D | None]:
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
    poses = run_poses(scans)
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
    poses = run_poses(scans)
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

