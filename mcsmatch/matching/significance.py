"""Could this match be chance? An a-contrario test on the verified feature count (issue 10.4).

The paper accepts a match with ``N`` verified features (§4 step 5, N = 3 by default). In a dense
cloud one random pose "verifies" many features: with 150 random points in a 20 m square, about 15
query points fall within ``D_max = 0.3`` m of some ref point at *any* pose, so N = 3, or even 13,
is what chance gives. This module asks the question the fixed N cannot: how many matches at least
this good would two *unrelated* scans produce? That is the **number of false alarms** (NFA) of the
a-contrario framework (Moisan and Stival 2004, "A probabilistic criterion to detect rigid point
matches", ORSA): the number of pose hypotheses the search could have picked, times the chance
that one of them verifies at least ``K`` features. A match is accepted only when the NFA is at most
``AcceptanceParams.max_nfa`` (default 1, the a-contrario convention: at most one chance match this
good expected per scan pair; the bound is conservative, see below).

The null model (unrelated scans), computed from the two feature sets alone, O(P + L):

* a query **point** under a random pose lands within ``d_max`` of a ref point with probability
  ``p = 1 - exp(-lambda pi d_max^2)``, ``lambda`` = ref points per m^2 of the ref features'
  bounding box (dilated by ``d_max``);
* a query **line** matches one of the ``L_r`` ref lines with probability
  ``1 - (1 - (2 tol_angle / 2 pi) (2 d_max / span))^L_r``, ``span`` the ref box's diagonal;
* the verified count is then a sum of two binomials (points, lines); its tail is computed exactly
  in log space.

Two bounds on the number of hypotheses, each an upper bound on the expected number of chance
matches; the smaller is used:

* **cells**: poses that differ by less than ``d_max`` in translation and ``d_max / R`` in rotation
  (``R`` the query features' RMS radius) verify the same features, so the search chooses among
  ``N_t N_theta`` cells: the translations that overlap the two boxes, all rotations; with a
  predicted pose only the gate's ``(g_d / d_max)^2`` and ``2 g_a R / d_max`` cells. NFA =
  ``N_t N_theta P(X >= K)``.
* **pairs** (ORSA's minimal samples): any pose that aligns ``K >= 2`` features is fixed by two of
  them, so the search chooses among the ``2 C(P_r, 2) C(P_q, 2) f`` two-pair poses (``f``: the
  fraction of ref/query pair lengths that agree within the association tolerance, measured); the
  other ``K - 2`` verifications are chance. With a prediction, only the fraction of those poses
  that fall in the gate. NFA = ``H_2 P(X' >= K - 2)`` with two fewer query features.

The model is deliberately simple: features are treated as independent and uniform over the box
(real scenes are structured; the look-alikes a building makes, the railing poles of §6, are the
ambiguity check's business and the odometry gate's), and the one-to-one verification can only
lower a chance count, so the tail is an over-estimate (conservative). Measured
(``experiments/chance_matches.py``): over 100 unrelated random scene pairs of 20-80 points the
smallest NFA was 13 (triad) and 18 (MCS), so with ``max_nfa=1`` none is accepted; on the Intel log,
of the scan pairs more than 15 m apart that still produced a >= 3-feature pose (no gate), 1 of 23
(triad) and 3 of 61 (MCS) had NFA <= 1, 0 had NFA <= 0.01: real buildings repeat themselves more
than uniform clutter does.

Checked beside Intel on five logs it was not chosen on (``experiments/chance_on_logs.py``, no
gate: every 2nd consecutive keyframe pair, and 300 seeded pairs more than 15 m apart): with the
default the MCS matcher still accepts a wrong pose on 2 % (Intel), 3 % (Orebro, Edmonton), 6 %
(Freiburg 101, Belgioioso) and **12 % (Seattle)** of the far pairs, against 35-76 % without the
test, and keeps 91-99 % of its correct consecutive matches (Orebro 0.831 -> 0.754, Seattle
0.850 -> 0.817); triad accepts 0-2 % of the far pairs. Seattle is the weak case: 4.0 points and
5.4 lines per scan, and most of its chance matches are 1-2 points plus 2-3 walls. The line term
above treats each line's direction as independent of the others, while in a rectilinear
building one rotation aligns every wall direction at once, so the test under-estimates how often
walls agree by chance. (A structure-aware line term, the largest fraction of line pairs one
rotation aligns instead of ``tol / pi``, cut Seattle's far-pair acceptance from 37 to 15 of 300
but cost 5-14 points of consecutive recall on four of the six logs: not adopted.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..association import pair_indices
from ..features import FeatureSet

__all__ = ["ChanceModel", "chance_model", "binomial_sum_tail", "number_of_false_alarms"]

# tolerance (m) on pair lengths that makes two pairs "agree" in the pairs bound: the association
# graph's default absolute distance tolerance (AssociationParams.distance_tolerance)
_PAIR_TOLERANCE = 0.15
# the agreement fraction f is measured on the pairs of at most this many points per scan
_PAIR_SAMPLE_POINTS = 64


@dataclass(frozen=True, slots=True)
class ChanceModel:
    """The null model of one (ref, query) pair: per-feature chance probabilities and sizes.

    Attributes
    ----------
    p_point, p_line : float
        Chance that one query point / line verifies under a random pose.
    n_points, n_lines : int
        Query points and lines that verification may pair.
    area : float
        Translations (m^2) that make the two feature boxes overlap.
    radius : float
        RMS radius (m) of the query features about their centroid (the rotation lever arm).
    pair_agreement : float
        Fraction of (ref pair, query pair) length combinations that agree (the pairs bound's f).
    n_pairs_ref, n_pairs_query : int
        Point pairs of each scan.
    """

    p_point: float
    p_line: float
    n_points: int
    n_lines: int
    area: float
    radius: float
    pair_agreement: float
    n_pairs_ref: int
    n_pairs_query: int


def _positions(fs: FeatureSet) -> NDArray[np.float64]:
    if fs.n_lines:
        return np.vstack([fs.points, fs.line_endpoints.reshape(-1, 2)])
    return fs.points


def _box(xy: NDArray[np.float64], pad: float) -> tuple[float, float]:
    if xy.shape[0] == 0:
        return 2 * pad, 2 * pad
    w, h = (xy.max(axis=0) - xy.min(axis=0)).tolist()     # np.ptp, without its wrappers
    return w + 2 * pad, h + 2 * pad


def _pair_lengths(points: NDArray[np.float64]) -> NDArray[np.float64]:
    """Pairwise lengths of the points, or of an evenly spread, fixed subset of 64 of them."""
    n = points.shape[0]
    if n > _PAIR_SAMPLE_POINTS:
        points = points[np.linspace(0, n - 1, _PAIR_SAMPLE_POINTS).astype(np.int64)]
        n = _PAIR_SAMPLE_POINTS
    i, j = pair_indices(n)
    return np.hypot(*(points[j] - points[i]).T)


def chance_model(ref: FeatureSet, query: FeatureSet, d_max: float,
                 line_angle_tolerance: float) -> ChanceModel:
    """The null model of matching ``query`` against an unrelated ``ref`` (see the module notes).

    O(P + L) plus O(S log S) for the pair-length sample (S <= 2016 pairs per scan).
    """
    n_r, n_q = ref.n_points, query.n_points
    ref_xy, query_xy = _positions(ref), _positions(query)
    wr, hr = _box(ref_xy, d_max)
    wq, hq = _box(query_xy, d_max)
    p_point = 0.0
    if n_r:
        wp, hp = (wr, hr) if ref_xy is ref.points else _box(ref.points, d_max)
        density = n_r / (wp * hp)
        p_point = 1.0 - math.exp(-density * math.pi * d_max ** 2)
    p_line = 0.0
    if ref.n_lines:
        span = math.hypot(wr, hr)
        q = min(1.0, (line_angle_tolerance / math.pi) * min(1.0, 2 * d_max / span))
        p_line = 1.0 - (1.0 - q) ** ref.n_lines
    radius = d_max
    if query_xy.shape[0]:
        # the RMS distance from the centroid (np.mean's arithmetic: a sum, then one division)
        c = query_xy - np.add.reduce(query_xy, axis=0) / query_xy.shape[0]
        sq = np.add.reduce(c * c, axis=1)
        radius = max(d_max, math.sqrt(float(np.add.reduce(sq) / sq.shape[0])))
    dr, dq = _pair_lengths(ref.points), _pair_lengths(query.points)
    f = 0.0
    if dr.size and dq.size:
        dr.sort()
        lo = dr.searchsorted(dq - _PAIR_TOLERANCE, side="left")
        hi = dr.searchsorted(dq + _PAIR_TOLERANCE, side="right")
        f = int(np.add.reduce(hi - lo)) / (dr.size * dq.size)
    return ChanceModel(p_point=p_point, p_line=p_line, n_points=n_q, n_lines=query.n_lines,
                       area=(wr + wq) * (hr + hq), radius=radius, pair_agreement=f,
                       n_pairs_ref=n_r * (n_r - 1) // 2, n_pairs_query=n_q * (n_q - 1) // 2)


def _log_binomial_pmf(n: int, p: float) -> NDArray[np.float64]:
    k = np.arange(n + 1, dtype=np.float64)
    if p <= 0.0:
        out = np.full(n + 1, -np.inf)
        out[0] = 0.0
        return out
    if p >= 1.0:
        out = np.full(n + 1, -np.inf)
        out[n] = 0.0
        return out
    lg = _lgamma_table(n + 1)                   # lg[m] = lgamma(m + 1) = log(m!)
    return (lg[n] - lg[:n + 1] - lg[n::-1] + k * math.log(p)
            + (n - k) * math.log1p(-p))


_LGAMMA = np.zeros(1)


def _lgamma_table(size: int) -> NDArray[np.float64]:
    """``log(m!)`` for ``m < size`` (``math.lgamma(m + 1)``, the same values), grown on demand."""
    global _LGAMMA
    if _LGAMMA.shape[0] < size:
        table = np.array([math.lgamma(m + 1.0) for m in range(max(size, 2 * _LGAMMA.shape[0]))])
        table.setflags(write=False)
        _LGAMMA = table
    return _LGAMMA


def binomial_sum_tail(k: int, n1: int, p1: float, n2: int = 0, p2: float = 0.0) -> float:
    """``P(X1 + X2 >= k)`` for independent ``X1 ~ Bin(n1, p1)``, ``X2 ~ Bin(n2, p2)``.

    Exact (a convolution of the two pmfs), O(n1 n2) at worst.

    Examples
    --------
    >>> round(binomial_sum_tail(1, 2, 0.5), 6)
    0.75
    >>> round(binomial_sum_tail(2, 1, 0.5, 1, 0.5), 6)
    0.25
    """
    if k <= 0:
        return 1.0
    if k > n1 + n2:
        return 0.0
    pmf = np.exp(_log_binomial_pmf(max(n1, 0), p1))
    if n2 > 0:
        pmf = np.convolve(pmf, np.exp(_log_binomial_pmf(n2, p2)))
    return float(min(1.0, max(0.0, pmf[k:].sum())))


def number_of_false_alarms(model: ChanceModel, n_points: int, n_lines: int, d_max: float, *,
                           gate: tuple[float, float] | None = None) -> float:
    """Expected number of chance matches as good as ``n_points + n_lines`` verified features.

    Parameters
    ----------
    model : ChanceModel
    n_points, n_lines : int
        The verified point and line pairs.
    d_max : float
        Verification distance (m).
    gate : (distance m, angle rad), optional
        The odometry gate, when the pose must fall inside it (a prediction was given).

    Returns
    -------
    float
        The smaller of the cells and pairs bounds (module notes). At most ``max_nfa``: not
        chance.
    """
    k = n_points + n_lines
    if k <= 0:
        return math.inf
    lever = d_max / model.radius                       # rotation that moves a feature by d_max
    if gate is None:
        cells_t = max(1.0, model.area / (math.pi * d_max ** 2))
        cells_r = max(1.0, 2 * math.pi / lever)
        frac_gate = 1.0
    else:
        g_d, g_a = gate
        cells_t = max(1.0, (g_d / d_max) ** 2)
        cells_r = max(1.0, 2 * g_a / lever)
        frac_gate = min(1.0, math.pi * g_d ** 2 / model.area) * min(1.0, g_a / math.pi)
    tail = binomial_sum_tail(k, model.n_points, model.p_point, model.n_lines, model.p_line)
    nfa_cells = cells_t * cells_r * tail
    nfa_pairs = math.inf
    if n_points >= 2 and model.n_points >= 2:
        h2 = 2.0 * model.n_pairs_ref * model.n_pairs_query * model.pair_agreement * frac_gate
        nfa_pairs = h2 * binomial_sum_tail(k - 2, model.n_points - 2, model.p_point,
                                           model.n_lines, model.p_line)
    return float(min(nfa_cells, nfa_pairs))
