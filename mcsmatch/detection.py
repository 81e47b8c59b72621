"""Object detection against a model database, scored by rendering (seed 001, §III.F and §IV.B).

The seed detects chairs in 3D scans "similar to the case of place recognition": features of the
scan are matched with the features of each model in a database, each match gives a candidate
pose, and "given a candidate transformation ... we can calculate an expected range image of the
object", compared with the measured one pixel by pixel; an object is detected when the score is
above a threshold. In 2D, per scan and per model:

1. **Candidate poses.** The scan's point features (:func:`mcsmatch.extract_features`) against the
   model's (:meth:`~mcsmatch.objects.ObjectModel.features`):

   * a model of several parts (a chair's or table's legs) goes through the project's MCS matcher
     (``mcsmatch.get_matcher("mcs")``, §5 of Bailey et al.): its association graph between the
     model's few points and the scan's points, and up to ``n_cliques`` maximal cliques, each a
     pose (a second chair in the same scan is a second clique); and, since the matcher offers
     no clique under three, every pair of the other scan points whose distance matches two of
     the model's parts (a chair square to the beam shows two legs, the others hidden behind
     them), reported only when nothing contradicts it and nothing else hides the rest;
   * a one-part model (a bin, a pillar: one small cluster in a scan) is put on every cluster
     (:func:`mcsmatch.extraction.cluster_scan`) of at least three readings that fits inside it
     and does not touch the field of view's limit, turned in eighth turns from the readings'
     main direction (one heading for a round model); and, when a nearer thing hides one end of
     the cluster (its centre is then not the object's), with a corner of the model on the
     seen corner or on a seen end of a face, that side of the model along the face
     (:func:`_anchored_poses`: a box seen end-on or half hidden); and the same anchored poses
     on every other cluster too (a free end of a face is the object's corner: it places a
     face seen head-on along itself, which ICP from the readings' centre cannot).

2. **Refinement.** Each candidate is refined by point-to-outline ICP against the raw readings
   near it (closest points on the outline, a least-squares rigid fit; a clique's own pose is
   kept when it scores better), the best per clique or cluster kept, and the promising ones
   (and every clique) polished by a coordinate ascent of the score (1 and 0.5 cm, 10 and
   5 mrad): ICP cannot place a face seen head-on along itself, nor a leg seen by one beam.

3. **Score** (:func:`score_object`): the model is rendered at the pose into the scan's own beams
   (ray casting, the parts occluding one another) and each beam's expected range compared with
   the measured one, with the project's sensor model (:class:`mcsmatch.scoring.SensorModelParams`:
   tolerance ``k sigma_0``, hit and conflict log-likelihood ratios; the defaults in
   :class:`DetectionParams`):

   * **hit**: the beam measured the rendered surface (within the tolerance), worth
     ``log(p_hit / p_chance) + 1/2 - z^2 / 2`` nats for a residual of ``z`` sigmas (a Gaussian
     log-density relative to its mean: a flat side fitted to an arc leaves residuals of one to
     two sigmas on most beams, the true side half a sigma);
   * **conflict**: the beam measured clearly beyond the rendered surface (or no return): it saw
     through where the object should be, so the object is not there;
     ``log((1 - p_hit) / (1 - p_chance))`` nats;
   * **occluded**: something nearer stopped the beam: it counts for neither side (an object
     hidden behind another is not evidence against it, and no evidence for it either);
   * **clutter** (a conflict too): a beam that measured a return within the model's
     ``clearance`` of the outline (and not on the outline itself), whether it missed the
     rendered outline or was stopped in front of it: something stands where the object keeps
     free space (a nearer thing touching it is not a neutral occluder: the wall that an
     object-sized piece of it goes on as, behind a person, is one).

   The score is the total (nats), not a per-beam mean: evidence grows with the beams an object
   covers, so a far chair seen by five beams cannot outscore a near one seen by thirty.

4. **Standing free, and better than the look-alikes.** A candidate is reported only when
   (:func:`stands_free`) on neither side of its silhouette does a surface go on within the
   clearance (:attr:`ObjectScore.attached_sides`: a wall's corner, a pilaster, a cabinet's
   end), and either on both sides the beam just beside it sees beyond it
   (:attr:`ObjectScore.free_sides`), or one side is hidden by a nearer thing
   (:attr:`ObjectScore.occluded_sides`: occlusion is neutral here too) and then the first
   beam past the nearer thing's shadow sees beyond the object's edge by the clearance, the
   free side's beam beyond the object's whole depth plus the clearance
   (:attr:`ObjectScore.clear_sides`), the readings past the shadow do not go on along the
   line of the face the silhouette ends on (:attr:`ObjectScore.continued_sides`: one straight
   surface running behind the nearer thing), and a one-part model's readings show
   a corner (two faces) besides the free end: a wall's end between an opening and a person
   shows one straight face, a pilaster a recessed wall just behind it, a wall going on behind
   a person resumes at the object's range. A one-part model must also beat, by
   ``min_margin`` nats, every other one-part model at the same place that the scan does not
   contradict (a side attached or continued rules a rival out), itself at any other
   pose on the same cluster (``pose_distinct``: which face of a box is the one seen), the
   best round object of its size (a round bin, a plant pot, a person's torso; fitted to the
   same readings as the model, by ICP and by least squares on the geometric distance, and
   polished like it), which a 2D laser cannot tell from a box of the same width unless the
   shape shows.

5. **Suppression.** Overlapping candidates (centres closer than half the sum of their bounding
   radii, whatever the model: two objects cannot stand in one place) keep the best score.

:func:`evaluate_detection` judges detections against a simulated run's ground truth
(:func:`mcsmatch.simulator.visible_objects`) and gives the precision-recall curve over the score,
the recall at zero false positives and its threshold (``mcsmatch detect``).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import ScanError
from .extraction import Beyond
from .features import FeatureSet
from .geometry import Pose2D, wrap_angle
from .objects import ModelDatabase, ObjectModel, _point_segment_distance, default_database
from .pose import fit_rigid_transform
from .scan import Scan
from .scoring import RangeImage, SensorModelParams, as_range_image

__all__ = [
    "DetectionParams",
    "ObjectScore",
    "Detection",
    "score_object",
    "stands_free",
    "refine_pose",
    "detect_objects",
    "detect_scans",
    "DetectionEvaluation",
    "evaluate_detection",
    "track_detections",
    "plot_detections",
    "plot_precision_recall",
    "precision_recall_zoom",
    "mark_zoom",
]

logger = logging.getLogger(__name__)


def _object_sensor_model() -> SensorModelParams:
    return SensorModelParams(sigma_0=0.015, sigma_rel=0.0, k=2.0, window=0, p_hit=0.99,
                             p_chance=0.2)


@dataclass(frozen=True, slots=True)
class DetectionParams:
    """Parameters of :func:`detect_objects`; each default says how it was chosen.

    Attributes
    ----------
    sensor : SensorModelParams
        The per-beam sensor model (:mod:`mcsmatch.scoring`), with ``sigma_0 = 0.015`` m,
        ``sigma_rel = 0`` and ``window = 0``: a rendered object is compared with the very beam it
        was rendered into, after a local fit, so the tolerance (``k sigma_0`` = 3 cm) is the
        laser's range noise (1 cm for a SICK LMS, the simulator's) plus the fitted pose's error
        (about 1 cm), not the scan-to-scan pose error the place score allows for. A wider
        tolerance cannot tell a flat side from a round body of the same width (a person's
        torso, a round bin): at 6 cm a 0.4 m face fits a 0.2 m-radius circle on 70 % of its
        width. ``p_hit = 0.99``: at the true pose a beam rendered on the object sees through it
        (a conflict) only by a dropout or a mixed pixel, about 1 %, so a conflict weighs
        ``log(0.01 / 0.8) = -4.4`` nats; ``p_chance = 0.2`` is the place score's (a hit by
        chance), so a hit weighs ``log(0.99 / 0.2) = 1.6`` nats (graded by its residual, see
        :func:`score_object`).
    min_score : float
        Detection threshold (nats). 8.0: about five clean hits more than conflicts, a
        likelihood ratio of e^8 ~ 3000 for "the object is there" (beams taken as independent,
        which overstates the evidence; hence more than the ~7 nats, a ratio of 1000, a single
        decision would need). Not fitted: ``mcsmatch detect`` reports the whole
        precision-recall curve and the threshold at zero false positives next to it.
    max_range : float
        Candidates farther than this (m) are not tried. 8.0: a 5 cm leg is hit by one 0.5°
        beam at most beyond 5.7 m, so beyond 8 m a chair cannot gather ``min_score``.
    n_cliques : int
        Cliques (candidate poses) asked of the MCS matcher per several-part model and scan. 4:
        up to four chairs in one scan, or the right one among a few look-alikes.
    distance_tolerance : float
        The MCS association graph's point-point tolerance (m), 0.08 instead of the place
        matcher's 0.15: a leg's point is good to about 2 cm, and the models' own spacings
        (0.42 m, 0.6 m, 1.0 m) must stay apart.
    icp_iterations : int
        Point-to-outline ICP iterations (10; it converges in 3-5 from a feature pose).
    icp_gate : float
        Readings within this (m) of the outline take part in the first ICP iteration; the gate
        shrinks by 0.7 per iteration down to 0.05 m. 0.2: the error of a candidate pose from leg
        centres or a cluster's arc centre.
    time_limit : float
        Seconds for one MCS clique search (0.2; the graphs are tiny).
    min_margin : float
        A one-part model (a bin, a pillar) is reported only when it explains its place better
        than every other one-part model of the database there (candidates closer than half
        the sum of the bounding radii) and than the best-fitting round object of its size by
        at least this (nats). 3.0: "strong"
        evidence on Kass and Raftery's scale of Bayes factors (``2 ln B > 6``); with a smaller
        margin the choice between a box and a cylinder seen by a handful of beams far away is
        left to the noise.
    pose_distinct : (float, float)
        Two poses of one model on one cluster are different answers when they differ by more
        than this in position (m) or heading (rad, modulo the symmetry); the best must then
        beat the other by ``min_margin`` too. (0.2 m, 0.3 rad): the tolerances by which
        :func:`evaluate_detection` calls a detection right, so a pose the margin lets through
        is one the scan tells from every wrong one. Without it, a bin seen by one face with its
        other end hidden behind a person was reported turned by a quarter turn (the face taken
        for the other one), seed 1's two highest false positives.
    """

    sensor: SensorModelParams = field(default_factory=_object_sensor_model)
    min_score: float = 8.0
    max_range: float = 8.0
    n_cliques: int = 4
    distance_tolerance: float = 0.08
    icp_iterations: int = 10
    icp_gate: float = 0.2
    time_limit: float = 0.2
    min_margin: float = 3.0
    pose_distinct: tuple[float, float] = (0.2, 0.3)

    def __post_init__(self) -> None:
        if not isinstance(self.sensor, SensorModelParams):
            raise ScanError("DetectionParams.sensor must be a SensorModelParams")
        for name in ("min_score", "max_range", "distance_tolerance", "icp_gate", "time_limit",
                     "min_margin"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ScanError(f"DetectionParams.{name} must be a finite number, got {v!r}")
        for name in ("max_range", "distance_tolerance", "icp_gate", "time_limit"):
            if not getattr(self, name) > 0:
                raise ScanError(f"DetectionParams.{name} must be positive")
        pd = self.pose_distinct
        if (not isinstance(pd, tuple) or len(pd) != 2
                or not all(isinstance(v, (int, float)) and math.isfinite(v) and v > 0
                           for v in pd)):
            raise ScanError("DetectionParams.pose_distinct must be two positive numbers "
                            f"(m, rad), got {pd!r}")
        for name in ("n_cliques", "icp_iterations"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < (1 if name == "n_cliques"
                                                                       else 0):
                raise ScanError(f"DetectionParams.{name} must be a whole number "
                                f"{'>= 1' if name == 'n_cliques' else '>= 0'}, got {v!r}")


@dataclass(frozen=True, slots=True)
class ObjectScore:
    """The beam-by-beam comparison of a rendered model with a scan (see the module docstring).

    Attributes
    ----------
    score : float
        Total log-likelihood ratio (nats); higher is better.
    hits, conflicts, occluded, unknown, clutter : int
        Beams of each outcome. Of the ``rendered`` beams (those the rendered outline covers),
        ``hits`` measured it, ``conflicts`` saw beyond it, ``occluded`` were stopped in front
        of it by something farther than the clearance from it, ``unknown`` had no usable
        reading (NaN, error code); a beam stopped in front of it within the clearance is
        ``clutter``, as is a beam that missed it but measured a return within the clearance.
    rendered : int
        Beams the rendered outline covers.
    free_sides : int
        Sides (0, 1 or 2) of the rendered silhouette where the beam just outside it saw beyond
        the object (by more than the clearance): the object stands free there. With 0 the
        object could be part of a larger surface seen between two nearer things (a piece of
        wall between two people), which no beam of this scan can rule out:
        :func:`detect_objects` does not report it.
    attached_sides : int
        Sides where the beam just outside the silhouette measured a surface within the model's
        clearance of its outline: the surface goes on past the object's edge (a box that is a
        wall's corner, a bin that is the end of a cabinet), so it does not stand free there.
        :func:`detect_objects` does not report a candidate with an attached side.
    occluded_sides : int
        Sides where the beam just outside the silhouette measured a surface nearer than the
        object's edge (not within the clearance): something in front hides that side. Counted
        only when the first beam past that nearer thing's shadow (walking out beam by beam
        while the readings stay nearer than the object's edge) sees beyond the object's edge
        by the clearance, as a free side's beam must; a wall going on behind the nearer thing
        resumes at the object's range and is not counted, nor is a shadow wider than the
        object's diameter plus the clearance (at the object's range), past which the scan says
        nothing about whether a surface ends behind the nearer thing. :func:`detect_objects`
        reports a
        candidate with one free side and one such occluded side (:func:`stands_free`) when the
        free side is also clear.
    clear_sides : int
        Free sides where the beam beside the silhouette sees beyond the object's farthest
        outline point plus the clearance: nothing stands behind the object within its own depth
        there. A pilaster or a wall's step, seen with one end hidden behind a person, has the
        recessed wall a few decimetres behind its face on its free side: free, not clear.
    continued_sides : int
        Sides hidden by a nearer thing (as for ``occluded_sides``) where the readings past the
        shadow go on along the straight line of the face the silhouette ends on
        (:func:`_face_continues`): one straight surface runs behind the nearer thing, so the
        object could be a piece of it (a wall's corner the object's size). Counted instead of an
        occluded side; :func:`stands_free` rejects a candidate with one.
    """

    score: float
    hits: int
    conflicts: int
    occluded: int
    unknown: int
    clutter: int
    rendered: int
    free_sides: int = 0
    attached_sides: int = 0
    occluded_sides: int = 0
    clear_sides: int = 0
    continued_sides: int = 0

    def to_dict(self) -> dict[str, float | int]:
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


_ZERO = ObjectScore(0.0, 0, 0, 0, 0, 0, 0)


def stands_free(ev: ObjectScore) -> bool:
    """Whether the silhouette's sides let the object stand free (step 4 of the module docstring).

    No side attached (a surface going on within the clearance), and either both sides free
    (the beam beside each sees beyond the object by the clearance), or one side occluded
    (hidden by something nearer: neutral, like an occluded beam inside the silhouette) and the
    other *clear*, the beam beside it seeing beyond the object's whole depth plus the clearance
    (:attr:`ObjectScore.clear_sides`). The stricter test on the one side left is what tells a
    free-standing object half hidden by a person from a pilaster half hidden by one: the
    pilaster's free side shows the recessed wall just behind its face (seed 0, every 5th scan:
    with "free" instead of "clear" there, 61 false positives, nearly all of them pilasters and
    wall steps of the pillar's width). With both sides occluded, or one occluded and the other
    at the field of view's limit, the scan shows a piece of surface between nearer things,
    which a longer wall explains as well: not reported.

    >>> stands_free(ObjectScore(20.0, 11, 0, 3, 0, 0, 14, free_sides=1, occluded_sides=1,
    ...                         clear_sides=1))
    True
    >>> stands_free(ObjectScore(20.0, 11, 0, 3, 0, 0, 14, free_sides=1, occluded_sides=1))
    False
    >>> stands_free(ObjectScore(20.0, 11, 0, 3, 0, 0, 14, occluded_sides=2))
    False
    """
    if ev.attached_sides or ev.continued_sides:
        return False
    return ev.free_sides >= 2 or (ev.clear_sides >= 1 and ev.free_sides + ev.occluded_sides >= 2)


@dataclass(frozen=True, eq=False, slots=True)
class Detection:
    """One detected object: which model, where, and how well the scan supports it.

    Attributes
    ----------
    model : str
        The model's name.
    pose : Pose2D
        ``T_sensor_object``: the object's pose in the scan's sensor frame (m, rad).
    score : float
        :attr:`ObjectScore.score` at that pose (nats).
    evidence : ObjectScore
    support : int
        Feature correspondences behind the candidate (clique size; 1 for a one-part model).
    """

    model: str
    pose: Pose2D
    score: float
    evidence: ObjectScore
    support: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {"model": self.model, "pose": list(self.pose.as_xytheta()),
                "score": self.score, "support": self.support,
                "evidence": self.evidence.to_dict()}


def score_object(scan: Scan | RangeImage, model: ObjectModel, T_sensor_object: Pose2D,
                 params: DetectionParams | None = None) -> ObjectScore:
    """Score ``model`` standing at ``T_sensor_object`` against the measured beams of ``scan``.

    Parameters
    ----------
    scan : Scan or RangeImage
        The measured scan (a :class:`~mcsmatch.scoring.RangeImage` when scored many times).
    model : ObjectModel
    T_sensor_object : Pose2D
        Candidate pose of the object in the sensor frame.
    params : DetectionParams, optional

    Returns
    -------
    ObjectScore
        All zero when the sensor is inside the model's bounding circle or no beam covers it.

    Notes
    -----
    Seed 001 §III.F: the expected range image of the object at the candidate pose, compared
    pixel by pixel with the measured one. Only the beams within the model's angular extent
    (bounding radius plus clearance) are rendered: O(b (C + S)) for ``b`` such beams.

    Examples
    --------
    >>> from mcsmatch.objects import default_database
    >>> from mcsmatch.simulator import World, render_scan
    >>> pillar = default_database()["pillar"]
    >>> at = Pose2D(3.0, 0.5, 0.3)
    >>> segs, _ = pillar.primitives(at)
    >>> scan = render_scan(World(walls=segs, circles=np.zeros((0, 3)), circle_labels=()),
    ...                    Pose2D(), rng=0)
    >>> good, bad = score_object(scan, pillar, at), score_object(scan, pillar, Pose2D(3.0, 1.5, 0))
    >>> good.hits > 10, good.conflicts, bad.score < 0 < good.score
    (True, 0, True)
    """
    params = params or DetectionParams()
    if not isinstance(model, ObjectModel):
        raise ScanError(f"model must be an ObjectModel, got {type(model).__name__}")
    if not isinstance(T_sensor_object, Pose2D):
        raise ScanError("T_sensor_object must be a Pose2D")
    image = as_range_image(scan)
    d = T_sensor_object.distance
    if d <= model.radius or image.n_beams == 0:
        return _ZERO
    bearing = math.atan2(T_sensor_object.y, T_sensor_object.x)
    reach = min(1.0, (model.radius + model.clearance) / d)
    step = _median_step(image)
    rel = np.abs(wrap_angle(image.angles - bearing))
    sel = np.flatnonzero(rel <= math.asin(reach) + step)
    if sel.size == 0:
        return _ZERO
    angles = image.angles[sel]
    expected = model.render(T_sensor_object, angles)
    surface, free = image.surface[sel], image.free_range[sel]
    sp = params.sensor
    rendered = np.isfinite(expected) & (expected < image.max_range)
    exp_r = np.where(rendered, expected, 0.0)
    tol = sp.k * (sp.sigma_0 + sp.sigma_rel * exp_r)
    with np.errstate(invalid="ignore"):
        hit = rendered & (np.abs(surface - exp_r) <= tol)
        conflict = rendered & ~hit & (free > exp_r + tol)
        occluded = rendered & ~hit & (free < exp_r - tol)
    unknown = rendered & ~(hit | conflict | occluded)
    # returns the outline does not explain: beams that miss it, and beams stopped in front of
    # it (occluded); within the clearance they are clutter, not a neutral occluder: a thing
    # touching the object's free space (the wall an object-sized piece of it goes on as, a
    # person beside a bin) is evidence against a free-standing object, not a hiding place
    others = (~rendered | occluded) & np.isfinite(surface)
    clutter = 0
    inv = T_sensor_object.inv()
    if np.any(others) and model.clearance > 0:
        r, a = surface[others], angles[others]
        local = inv.apply(np.column_stack([r * np.cos(a), r * np.sin(a)]))
        _, dist = model.closest_points(local)
        # on the outline within sigma_0: the object's own edge, missed by the rendering by the
        # fitted pose's error (about 1 cm after ICP and the polish; neither side); beyond it but
        # within the clearance: clutter. (It was k sigma_0 = 3 cm, the hit tolerance, until
        # this stop: a bin then left a pillar's face's last reading either side unexplained at
        # no cost and every pillar seen face-on beyond 4.5 m scored within the rival margin of
        # a bin; seed 0, every 5th scan: 31/35 pillars found, 35/35 with sigma_0)
        edge_tol = sp.sigma_0
        inside = model.contains(local)
        bad = (dist > edge_tol) & ((dist <= model.clearance) | inside)
        clutter = int(np.count_nonzero(bad))
        near_occluder = np.zeros_like(occluded)
        near_occluder[np.flatnonzero(others)[bad]] = True
        occluded = occluded & ~near_occluder
    # (beam counts by count_nonzero: the same integers as a boolean sum, without its dispatch)
    n_hit, n_conf = int(np.count_nonzero(hit)), int(np.count_nonzero(conflict))
    # a hit is worth more the closer it is: the Gaussian log-density of its residual, relative
    # to its mean (a hit at one sigma is worth the sensor model's hit weight, a perfect one half
    # a nat more, one at the tolerance k = 2 sigmas 1.5 nats less)
    z2 = ((surface[hit] - exp_r[hit]) / sp.sigma_0) ** 2
    score = (float(np.sum(sp.hit_weight + 0.5 - 0.5 * z2))
             + sp.conflict_weight * (n_conf + clutter))
    # the silhouette: the beams just outside the rendered outline, either side
    free_sides = attached_sides = occluded_sides = clear_sides = continued_sides = 0
    far = None
    idx = np.flatnonzero(rendered)
    if idx.size:
        edge_tol = sp.sigma_0
        # the distances to the outline of the (up to four) readings just outside the
        # silhouette, in one call (the same numbers as one call per reading)
        beside = [int(sel[end]) + direction * k for end, direction in ((idx[0], -1),
                                                                       (idx[-1], 1))
                  for k in (1, 2)]
        beside = [nb for nb in beside
                  if 0 <= nb < image.n_beams and np.isfinite(image.surface[nb])]
        beside_dist: dict[int, float] = {}
        if beside:
            xy = [[image.surface[nb] * math.cos(image.angles[nb]),
                   image.surface[nb] * math.sin(image.angles[nb])] for nb in beside]
            _, db = model.closest_points(inv.apply(xy))
            beside_dist = dict(zip(beside, db.tolist(), strict=True))
        for end, direction in ((idx[0], -1), (idx[-1], 1)):
            # walk out past one reading on the object's own outline (a rendering that misses
            # its edge by the pose error); the first reading off it decides
            for step_out in (1, 2):
                nb = int(sel[end]) + direction * step_out
                if not 0 <= nb < image.n_beams:
                    break
                if np.isfinite(image.surface[nb]):
                    dist0 = beside_dist[nb]
                    if dist0 <= edge_tol and step_out == 1:
                        continue
                    if dist0 <= model.clearance:
                        attached_sides += 1
                        break
                if image.free_range[nb] > expected[end] + max(model.clearance, tol[end]):
                    inner = end - direction  # the last rendered beam but one, if any
                    if not (0 <= inner < sel.size and rendered[inner]):
                        inner = end
                    if _RUN_ON_FREE and _face_runs_on(
                            image, model, T_sensor_object, int(sel[inner]),
                            float(expected[inner]), nb, direction, 2.0 * float(tol[end]),
                            model.clearance, inv):
                        # the beam beside sees far, but along the face's own line: a surface
                        # seen at a grazing angle goes on past the object's corner
                        continued_sides += 1
                        break
                    free_sides += 1
                    if far is None:
                        far = _far_range(model, T_sensor_object)
                    clear_sides += image.free_range[nb] > far + model.clearance
                elif image.free_range[nb] < expected[end] - tol[end]:
                    # something nearer stops the beam beside the silhouette: this side is
                    # hidden. Past the nearer thing's shadow, the first beam that reaches the
                    # object's range decides: it must see beyond the object's edge by the
                    # clearance (a wall going on behind a person resumes on the face's line)
                    # the shadow may be no wider than the object's own size plus the
                    # clearance: the hidden part of a surface that ends within it is object
                    # sized; a longer one (a wall running towards the robot) says nothing
                    reach_out = int(math.ceil((2 * model.radius + model.clearance) / d
                                              / max(step, 1e-9)))
                    nb2 = nb + direction
                    while (0 <= nb2 < image.n_beams and abs(nb2 - nb) <= reach_out
                           and image.free_range[nb2] < expected[end] - tol[end]):
                        nb2 += direction
                    if (0 <= nb2 < image.n_beams and abs(nb2 - nb) <= reach_out
                            and image.free_range[nb2] > expected[end] + max(model.clearance,
                                                                            tol[end])):
                        # ...unless the readings there go on along the line of the face
                        # the silhouette ends on: then one straight surface runs behind the
                        # nearer thing (a wall's corner, a piece of wall), not an object
                        if _face_continues(image, model, T_sensor_object, int(sel[end]),
                                           float(expected[end]), nb2, direction,
                                           2.0 * float(tol[end]), model.clearance, inv):
                            continued_sides += 1
                        else:
                            occluded_sides += 1
                break
    return ObjectScore(float(score), n_hit, n_conf, int(np.count_nonzero(occluded)),
                       int(np.count_nonzero(unknown)), clutter, int(np.count_nonzero(rendered)),
                       free_sides, attached_sides, occluded_sides,
                       int(clear_sides), continued_sides)


#: The last image's median beam spacing (:func:`_median_step`): ``(image, step)``.
_STEP_CACHE: list = [None, 0.0]


def _median_step(image: RangeImage) -> float:
    """Median spacing (rad) of ``image``'s beam angles (0 for one beam), kept for the image last
    asked about: :func:`score_object` is called hundreds of times per scan on the same image.
    O(n log n) once per image."""
    if _STEP_CACHE[0] is not image:
        _STEP_CACHE[0] = image
        _STEP_CACHE[1] = (float(np.median(np.diff(image.angles))) if image.n_beams > 1
                          else 0.0)
    return _STEP_CACHE[1]


class _Memo:
    """One scan's scores and ICP fits by their exact inputs, within one :func:`detect_objects`
    call (stop 22): both are pure functions of the scan's image, the model's shape, the pose
    (and, for ICP, the readings) and the parameters, so a repeated call gives the very same
    result, bit for bit, and is looked up instead of computed again.

    Repeats are common: a polish move followed by the opposite one from the new pose lands on
    the old pose exactly when the float sums cancel (about one polish score in six), and the
    round alternatives of two one-part models on one cluster fit and score the same circles
    (radii 5, 10, ... cm, from the same readings). Seeds 0 and 9, every 35th scan: about a
    fifth of the scores. Keys: the model's content (name, symmetry, clearance, parts), so a
    circle model built again for the same radius shares them; the pose's ``x, y, theta`` as
    floats (``Pose2D`` holds no negative zero); the readings' bytes. O(1) per look-up, the
    memory O(scores) for one scan.
    """

    __slots__ = ("image", "params", "scores", "fits", "models")

    def __init__(self, image: RangeImage, params: DetectionParams) -> None:
        self.image, self.params = image, params
        self.scores: dict[tuple, ObjectScore] = {}
        self.fits: dict[tuple, Pose2D] = {}
        # content keys of the models asked about, by identity (each model is held here, so its
        # id is not reused while the memo lives)
        self.models: dict[int, tuple[ObjectModel, tuple]] = {}

    def _key(self, model: ObjectModel) -> tuple:
        got = self.models.get(id(model))
        if got is None:
            got = (model, (model.name, model.symmetry, model.clearance, model.circles.tobytes(),
                           tuple(p.tobytes() for p in model.polygons)))
            self.models[id(model)] = got
        return got[1]

    def score(self, model: ObjectModel, T: Pose2D) -> ObjectScore:
        """:func:`score_object` of ``model`` at ``T`` on the memo's image and parameters."""
        key = (self._key(model), T.x, T.y, T.theta)
        ev = self.scores.get(key)
        if ev is None:
            ev = self.scores[key] = score_object(self.image, model, T, self.params)
        return ev

    def refine(self, model: ObjectModel, T0: Pose2D, points: NDArray[np.float64]) -> Pose2D:
        """:func:`refine_pose` of ``model`` from ``T0`` against ``points`` ``(n, 2)``."""
        pts = np.ascontiguousarray(points, dtype=np.float64)
        key = (self._key(model), T0.x, T0.y, T0.theta, pts.shape, pts.tobytes())
        T = self.fits.get(key)
        if T is None:
            T = self.fits[key] = refine_pose(model, T0, pts, self.params)
        return T


#: Readings past a nearer thing's shadow that must lie on the line of the object's face for
#: that face to count as going on behind it (:func:`_face_continues`): three, the fewest
#: readings the detector calls a surface (a cluster; :func:`_candidates`).
_CONTINUE_READINGS = 3


def _face_line(image: RangeImage, model: ObjectModel, T: Pose2D, beam: int, rng: float,
               inv: Pose2D | None = None
               ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None:
    """The outline's face nearest the rendered point of ``beam`` (range ``rng``, m) as a line
    in the sensor frame: ``(point, unit direction, unit normal)``; a polygon's side, or a
    circle's tangent. None for a degenerate face. ``inv`` is ``T.inv()`` when the caller has
    it. O(C + S)."""
    a = float(image.angles[beam])
    p = np.array([rng * math.cos(a), rng * math.sin(a)])
    local = (T.inv() if inv is None else inv).apply(p[None, :])[0]
    best, u = math.inf, None
    if model.segments.shape[0]:
        seg = model.segments
        d = _point_segment_distance(local[None, :], seg, model._sides)[0][0]
        k = int(np.argmin(d))
        best, u = float(d[k]), seg[k, 1] - seg[k, 0]
    for x, y, r in model.circles:
        dc = abs(math.hypot(local[0] - x, local[1] - y) - r)
        if dc < best:
            best, u = dc, np.array([-(local[1] - y), local[0] - x])
    if u is None or float(np.hypot(*u)) < 1e-12:
        return None
    u = Pose2D(0.0, 0.0, T.theta).apply((u / float(np.hypot(*u)))[None, :])[0]
    return p, u, np.array([-u[1], u[0]])


#: Past a shadow, a face counts as going on only when the readings on its line run along it
#: over the clearance, or until a nearer thing cuts them (:func:`_face_continues`, stop 20);
#: a switch for the test that checks the rule matters.
_CONTINUE_RUN = True


def _face_continues(image: RangeImage, model: ObjectModel, T: Pose2D, end_beam: int,
                    end_range: float, first: int, direction: int, band: float,
                    min_run: float = 0.0, inv: Pose2D | None = None) -> bool:
    """Whether the readings past a shadow continue the straight face a silhouette ends on.

    ``end_beam`` is the last beam of the rendered silhouette (expected range ``end_range``, m),
    ``first`` the first beam past the nearer thing's shadow, ``direction`` +1 or -1 (outwards).
    The face is the outline's edge nearest the rendered point of ``end_beam`` (a polygon's
    side, or a circle's tangent), taken as an infinite line in the sensor frame. True when the
    first :data:`_CONTINUE_READINGS` finite readings from ``first`` outwards all lie within
    ``band`` (m) of that line: the surface seen beside the object and the one resuming past
    the shadow are one straight surface, and the part between them is hidden, so the scan
    cannot tell an object from a piece of that surface (seed 5, scan 305 of the corridor: a
    wall's corner the pillar's size, the wall going on behind a nearer pillar, scored 31 nats).
    ``band`` is twice the hit tolerance: the readings' noise and the fitted heading's error
    (about 10 mrad after the polish) over the metre or so between the corner and the resumed
    wall.

    **Stop 20** (:data:`_CONTINUE_RUN`): the readings must also *run along* the line, as for
    a free side (:func:`_face_runs_on`): taken from ``first`` outwards while they lie within
    the band and their offsets from the line spread over no more than the band, they must
    spread along it over at least ``min_run`` (m; the model's clearance), unless a nearer
    thing cuts the run short (its first reading off the line is nearer than the line by more
    than the band, or the field of view ends): then the scan cannot tell and the side stays
    continued, as before. A surface behind that *crosses* the line at an angle beta stays
    within the band over about ``2 band / tan(beta)`` along it and then leaves it on the
    same surface: seed 26 scan 140 (held out at stop 19), a true bin at 2.5 m, past a nearer
    thing's 17-beam shadow a wall crossing its face's line at about 45 degrees, three readings
    within the band over 3.4 cm, the next ones drifting across: the side was called
    continued, the bin (36.2 nats) dropped and a pillar fitted over it (31.7) claimed, the
    run's one false positive. O(C + S + readings beside).
    """
    line = _face_line(image, model, T, end_beam, end_range, inv)
    if line is None:
        return False
    p, u, _ = line
    # the first readings past the shadow must all lie on the line
    seen, _ = _walk_line(image, line, first, direction, band, parallel=False,
                         max_readings=_CONTINUE_READINGS)
    if len(seen) < _CONTINUE_READINGS:
        return False
    if not _CONTINUE_RUN or min_run <= 0:
        return True
    # walk the run along the line: while the readings keep within the band and do not drift
    along, stop = _walk_line(image, line, first, direction, band, parallel=True)
    if stop is None:
        return True                       # the field of view ends on the line: cannot tell
    # the run ends at beam ``stop``: on a nearer thing (cut short, the scan cannot tell) or on
    # the surface leaving the line (it crosses it: not the face going on)
    r, a = float(image.surface[stop]), float(image.angles[stop])
    d = np.array([math.cos(a), math.sin(a)])
    cross = float(d[0] * u[1] - d[1] * u[0])
    if abs(cross) > 1e-9:
        on_line = float(p[0] * u[1] - p[1] * u[0]) / cross
        if 0 < on_line and r < on_line - band:
            return True
    return max(along) - min(along) >= min_run


def _walk_line(image: RangeImage, line: tuple[NDArray[np.float64], NDArray[np.float64],
                                              NDArray[np.float64]],
               first: int, direction: int, band: float, *, parallel: bool,
               max_readings: int | None = None) -> tuple[list[float], int | None]:
    """Walk the finite readings from beam ``first`` in ``direction`` (+1 or -1) along a face's
    ``line`` (``(point, unit direction, unit normal)`` of :func:`_face_line`, sensor frame)
    while they lie within ``band`` (m) of it and, with ``parallel``, their offsets from it
    spread over no more than ``band`` (they do not drift across it).

    Returns the positions along the line (m, from its point) of the readings walked, and the
    beam of the first finite reading that ended the walk (None when the field of view ended
    it, or ``max_readings`` readings were walked). Shared by :func:`_face_continues` and
    :func:`_face_runs_on`. O(readings walked).
    """
    p, u, normal = line
    along: list[float] = []
    lo, hi = math.inf, -math.inf
    nb = first
    while 0 <= nb < image.n_beams and (max_readings is None or len(along) < max_readings):
        r = image.surface[nb]
        if np.isfinite(r):
            q = np.array([r * math.cos(image.angles[nb]), r * math.sin(image.angles[nb])])
            off = float((q - p) @ normal)
            if abs(off) > band or (parallel and max(hi, off) - min(lo, off) > band):
                return along, nb
            lo, hi = min(lo, off), max(hi, off)
            along.append(float((q - p) @ u))
        nb += direction
    return along, None


#: Whether a free side whose beams beside the silhouette go on along the face's line counts
#: as continued (:func:`_face_runs_on`); a switch for the test that checks the rule matters.
_RUN_ON_FREE = True
#: Polish: slide a polygon model left with a conflict by up to a beam spacing (``_polish``;
#: module switch for the tests, which turn it off to show what it fixes).
_LONG_SLIDES = True
#: Polish: turn a polygon model left with a conflict by up to the turn that moves its
#: farthest outline point a beam spacing (``_polish``, stop 20); a switch for the tests.
_LONG_TURNS = True
#: Run-on: the readings beside a free side must also keep their offset from the face's line
#: within the band (:func:`_face_runs_on`); a switch for the test.
_RUN_ON_PARALLEL = True


def _face_runs_on(image: RangeImage, model: ObjectModel, T: Pose2D, face_beam: int,
                  face_range: float, first: int, direction: int, band: float,
                  min_run: float, inv: Pose2D | None = None) -> bool:
    """Whether the readings just beside a *free* side go on along the face it ends on.

    A free side's beam sees beyond the object by the clearance, but a wall seen at a grazing
    angle is sampled sparsely: its readings lie 0.3 m apart along it at 2.5 m and 4-5 degrees
    of incidence, so a wall that goes on straight past an object-sized step of it leaves its
    first reading beyond the step outside the clearance and the side looks free (seed 14, scan
    5 of the run: a wall's outer corner seen as a 0.45 m face and a 1 m face running away from
    the sensor, scored 38.4 nats as a pillar, the run's one false positive above 20 nats).
    The face is the outline's edge nearest the rendered point of ``face_beam`` (range
    ``face_range``; the last rendered beam but one, so that it lies on the last face seen and
    not on the corner), taken as a line in the sensor frame. True when the finite readings
    from beam ``first`` outwards, taken while they lie within ``band`` (m) of that line, are
    at least two and spread along it over at least ``min_run`` (m; the model's clearance: the
    surface goes on for as far as the object must stand clear). The spread is what tells a
    surface running along the line from a wall behind crossing it: the readings of a wall
    crossing the line at an angle beta lie within the band over ``2 band / tan(beta)`` along
    it, less than 0.2 m for beta above 31 degrees. ``band`` is twice the hit tolerance, as in
    :func:`_face_continues`.

    The run also stops where its readings' offsets from the line spread over more than
    ``band`` (stop 19): a surface going on along the line keeps its offset (the noise and the
    fitted heading's error move it by a hit tolerance or so), while readings crossing the line
    drift across it by ``tan(beta)`` per metre along. Without it two surfaces crossing the
    line one after the other (each within the band for a few centimetres, at 33 and 43
    degrees) made one 0.96 m "run" beside a true pillar at 5.6 m (seed 9, scan 605), which
    called its side continued and let tracking remove the same pillar's detection two views
    later. With it a crossing must be shallower than ``atan(band / min_run)`` (17 degrees for
    the 6 cm band and 0.2 m) to pass for the surface going on. O(C + S + readings beside).
    """
    line = _face_line(image, model, T, face_beam, face_range, inv)
    if line is None:
        return False
    # stopped where the readings leave the band or drift across the line (a surface crossing it)
    along, _ = _walk_line(image, line, first, direction, band, parallel=_RUN_ON_PARALLEL)
    return len(along) >= 2 and max(along) - min(along) >= min_run


#: Whether a candidate whose outline reaches outside the field of view is dropped
#: (:func:`_cut_by_fov`); a switch for the test.
_FOV_CUT = True


def _cut_by_fov(image: RangeImage, outline: NDArray[np.float64], T: Pose2D) -> bool:
    """Whether the model's ``outline`` ``(m, 2)`` (object frame) at pose ``T`` reaches outside
    the scan's field of view (by more than half a beam past its first or last beam).

    Part of such a candidate is where no beam looks, so the scan shows only the parts inside
    and cannot tell the object from whatever else puts those parts there: two chair legs at
    the side of a 180-degree scan were claimed as the near half of a table (seeds 12, 15, 17,
    20 and 22, the corridor every 5th scan: tables and a chair at 13-17.5 nats beside the
    robot, the other legs behind the scanner, none with a conflict). The one-part models were
    already kept off clusters touching the field of view's limit, and since stop 20 the ground
    truth applies the same test to the true outline (``outside_fov`` of
    :func:`mcsmatch.simulator.visible_objects`; :func:`evaluate_detection`'s ``in_view``). A
    scan covering the whole circle cuts nothing. O(m).
    """
    a = image.angles
    if a.size < 2:
        return False
    step = float(np.median(np.abs(np.diff(a))))
    width = float(a.max() - a.min())
    if width + step >= 2 * math.pi - 1e-9:
        return False
    mid = float(a.min()) + 0.5 * width
    q = T.apply(outline)
    rel = np.abs(wrap_angle(np.arctan2(q[:, 1], q[:, 0]) - mid))
    return bool(np.any(rel > 0.5 * width + 0.5 * step))


def _far_range(model: ObjectModel, T: Pose2D) -> float:
    """Range (m) of the model's farthest outline point from the sensor at pose ``T``."""
    far = 0.0
    for poly in model.polygons:
        far = max(far, float(np.max(np.hypot(*T.apply(poly).T))))
    if len(model.circles):
        c = T.apply(model.circles[:, :2])
        far = max(far, float(np.max(np.hypot(*c.T) + model.circles[:, 2])))
    return far


def _shift(src: NDArray[np.float64], dst: NDArray[np.float64]) -> Pose2D:
    """The translation ``T`` with ``T.apply(src) ~ dst`` in the least-squares sense."""
    t = dst.mean(axis=0) - src.mean(axis=0)
    return Pose2D(float(t[0]), float(t[1]), 0.0)


def refine_pose(model: ObjectModel, T_sensor_object: Pose2D, points: NDArray[np.float64],
                params: DetectionParams | None = None) -> Pose2D:
    """Point-to-outline ICP of ``model`` against readings ``points`` ``(n, 2)`` (sensor frame).

    Each iteration pairs every reading within the gate (``icp_gate``, shrinking by 0.7 down to
    0.05 m) with its closest outline point and fits the rigid motion by least squares; a round
    one-part model (``symmetry = 0``) only moves. Stops when fewer than three readings are within
    the gate or the step is below 1 mm and 1 mrad. O(iterations n (C + S)).
    """
    params = params or DetectionParams()
    T = T_sensor_object
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    rotate = model.symmetry != 0
    for it in range(params.icp_iterations):
        gate = max(0.05, params.icp_gate * 0.7 ** it)
        T_inv = T.inv()
        local = T_inv.apply(pts)
        cp, dist = model.closest_points(local)
        m = dist < gate
        if np.count_nonzero(m) < 3:
            break
        # ref = the readings, query = the outline points (pose.fit_rigid_transform); it gives
        # None only for coincident points, whose best fit is the shift alone
        T_new = (fit_rigid_transform(pts[m], cp[m]) if rotate else None) or _shift(cp[m], pts[m])
        step = T_inv @ T_new
        T = T_new
        if step.distance < 1e-3 and abs(step.theta) < 1e-3:
            break
    return T


def _polish(image: RangeImage, model: ObjectModel, T: Pose2D, ev: ObjectScore,
            params: DetectionParams, memo: _Memo | None = None) -> tuple[Pose2D, ObjectScore]:
    """Coordinate ascent of the score over small moves of the pose (1 and 0.5 cm, 10 and 5
    mrad, in the object's frame): ICP cannot place a face seen head-on along itself, the
    silhouette's beams can. At most 4 rounds of 6 moves per step size.

    The score is flat along a face seen head-on and changes in steps where a silhouette edge
    crosses a beam: a polygon model left with a conflict (its outline overhangs a beam that saw
    beyond it) or clutter (a reading of its own face left just outside its outline) may need to
    slide by up to one beam spacing at its range (``d dphi``: 3.2 cm at 3.7 m for 0.5 degree
    beams) before the beam is explained, every shorter slide scoring a little less (the hits'
    residuals grow). So while such a pose keeps a conflict or clutter, moves of 2, 3, ...
    cm along each of the object's axes are tried beside the step's, up to one beam spacing
    plus 1 cm (at most 6 cm), and the best improving move taken, at either step size (stop 19: seed
    22 scan 90's pillar stuck 2.1 cm along its face with a conflict at 19.8 nats, its true pose
    23.9, which let a bin fitted to its face be claimed at 23.9; seed 24 scan 655's the same
    at 1.7 cm, seed 20 scan 580's at 2.3 cm and 0.03 rad, where 1 cm and 10 mrad moves improved
    a little round after round and the rounds ran out first; seed 22 scan 145: a true bin at
    6.5 m left 3 cm along its face with a clutter reading, 9.6 nats and not standing free, so
    a pillar with a conflict was claimed at 11.6; at its fitted pose the bin scores 15.4).
    Costs nothing when there is neither; at most 20 scores more per round. ``memo`` (a
    :class:`_Memo` of ``image`` and ``params``) looks up the poses scored before."""
    spacing = (float(np.median(np.abs(np.diff(image.angles)))) if image.n_beams > 1 else 0.0)
    score = ((lambda m, T: score_object(image, m, T, params)) if memo is None  # noqa: E731
             else memo.score)
    for step, turn in ((0.01, 0.01), (0.005, 0.005)):
        for _ in range(4):
            best = None
            for dx, dy, dt in ((step, 0, 0), (-step, 0, 0), (0, step, 0), (0, -step, 0),
                               (0, 0, turn), (0, 0, -turn)):
                if dt and model.symmetry == 0:
                    continue
                cand = T @ Pose2D(dx, dy, dt)
                e = score(model, cand)
                if e.score > (best[1].score if best else ev.score) + 1e-9:
                    best = (cand, e)
            if _LONG_SLIDES and (ev.conflicts or ev.clutter) and model.polygons:
                reach = min(6, math.ceil(T.distance * spacing / 0.01) + 1)
                for m in range(2, reach + 1):
                    for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                        cand = T @ Pose2D(dx * m * 0.01, dy * m * 0.01, 0.0)
                        e = score(model, cand)
                        if e.score > (best[1].score if best else ev.score) + 1e-9:
                            best = (cand, e)
                if _LONG_TURNS and model.symmetry != 0:
                    # turns of 2, 3, ... steps, up to the turn that moves the outline's
                    # farthest point by one beam spacing at the object's range (at most 0.1
                    # rad): a face seen head-on far away fixes its heading poorly, and a
                    # heading a few centiradians off leaves a corner over a beam that saw past
                    # it, every shorter turn scoring less
                    far_turn = min(0.1, T.distance * spacing / max(model.radius, 1e-9))
                    for m in range(2, int(far_turn / 0.01 + 1e-9) + 1):
                        for sgn in (1, -1):
                            cand = T @ Pose2D(0.0, 0.0, sgn * m * 0.01)
                            e = score(model, cand)
                            if e.score > (best[1].score if best else ev.score) + 1e-9:
                                best = (cand, e)
            if best is None:
                break
            T, ev = best
    return T, ev


def _round_alternative(image: RangeImage, cluster, model: ObjectModel,
                       params: DetectionParams, T_model: Pose2D | None = None,
                       memo: _Memo | None = None) -> float:
    """Score of the best round object (radius up to the model's) explaining a cluster.

    A 2D laser sees a round bin, a plant pot or a person's torso as an arc; a flat-sided model
    of the same width fits much of an arc within the tolerance. The model is only kept when it
    explains the cluster better than the best of the circles of radius 5, 10, 15... cm up to
    the model's bounding radius and of the one fitted to it (algebraic fit), each placed by
    ICP: the likelihood ratio of "this model" against "a round thing of its size".

    Since stop 21 each circle is also fitted by least squares on the geometric distance
    (:func:`_fit_circle_centre`, from the ICP's centre) and the better of the two kept:
    point-to-outline ICP moves a circle by the mean residual, which along a short arc barely
    constrains the tangent, and stopped 2.5 cm short on seed 17 scan 90 (every 5th scan):
    a bin claimed at 18.3 nats on a 0.2 m round object half hidden by a person, the true
    circle scoring 16.9 there and the round alternative 14.5 (the run's highest false
    positive at stop 20; fitted by least squares, 16.8, within the margin).

    With ``T_model`` (the model's refined pose), the circles are fitted the way the model was:
    from the readings the model's ICP used (those within its radius plus ``icp_gate`` of its
    centre, not only the cluster's: an arc broken by a nearer leg is several clusters, each
    too short to fit a circle to, while the model's ICP saw them all), started from those
    readings as well as from the cluster, and the best circle polished like the model
    (:func:`_polish`, moves only). A likelihood ratio of a polished model against an
    unpolished alternative favours the model: seed 2, every 5th scan, a bin at 11 nats on a
    0.2 m plant pot whose arc two chair legs cut into three clusters, the best circle from one
    of them scoring -1 and the true one 20.

    ``memo`` (a :class:`_Memo` of ``image`` and ``params``) looks up the fits and scores made
    before: two one-part models on one cluster try the same circles.
    """
    if memo is None:
        memo = _Memo(image, params)
    pts = cluster.points
    fit_sets = [pts]
    if T_model is not None:
        c = np.array([T_model.x, T_model.y])
        near = image.points[np.hypot(*(image.points - c).T)
                            <= model.radius + params.icp_gate]
        # (the same readings as the cluster's, often: the same fits, not made twice)
        if near.shape[0] >= 3 and not (near.shape == pts.shape and np.array_equal(near, pts)):
            fit_sets.append(near)
    best, best_T, best_circle = -math.inf, None, None
    best_g: tuple[float, Pose2D | None, ObjectScore | None, ObjectModel | None] = (
        -math.inf, None, None, None)
    for fit in fit_sets:
        A = np.column_stack([fit, np.ones(fit.shape[0])])
        rhs = np.sum(fit * fit, axis=1)
        try:
            sol, *_ = np.linalg.lstsq(A, rhs, rcond=None)
        except np.linalg.LinAlgError:  # pragma: no cover - degenerate cluster
            continue
        centre = 0.5 * sol[:2]
        r2 = sol[2] + float(centre @ centre)
        mean = fit.mean(axis=0)
        out_dir = mean / max(float(np.hypot(*mean)), 1e-9)
        radii = {float(np.clip(math.sqrt(max(r2, 0.0)), 0.02, model.radius)), model.radius}
        radii |= {float(r) for r in np.arange(0.05, model.radius, 0.05)}
        for radius in sorted(radii):
            circle = ObjectModel("round", circles=[[0.0, 0.0, radius]], symmetry=0,
                                 clearance=model.clearance)
            c0 = centre if (r2 > 0 and float((centre - mean) @ out_dir) > 0
                            and abs(math.sqrt(r2) - radius) < 1e-9) else mean + radius * out_dir
            T = memo.refine(circle, Pose2D(float(c0[0]), float(c0[1]), 0.0), fit)
            ev = memo.score(circle, T)
            if ev.score > best:
                best, best_T, best_circle = ev.score, (T, ev), circle
            if _ROUND_GEOMETRIC:
                # ICP with closest points creeps along a short arc (the tangent is barely
                # constrained), so its circle can stop centimetres short of the best one: fit
                # the circle's centre to the same readings by least squares on the geometric
                # distance, and keep whichever scores better
                Tg = _fit_circle_centre(fit, radius, T)
                if Tg is not None:
                    eg = memo.score(circle, Tg)
                    if eg.score > best_g[0]:
                        best_g = (eg.score, Tg, eg, circle)
    if T_model is not None and best_T is not None:
        best = max(best, _polish(image, best_circle, best_T[0], best_T[1], params,
                                 memo)[1].score)
    if best_g[1] is not None and best_g[0] > -math.inf:
        score_g = best_g[0]
        if T_model is not None:
            score_g = _polish(image, best_g[3], best_g[1], best_g[2], params, memo)[1].score
        best = max(best, score_g)
    return best


#: Whether :func:`_round_alternative` also fits each circle by least squares on the geometric
#: distance (:func:`_fit_circle_centre`, stop 21); a switch for the test that checks it matters.
_ROUND_GEOMETRIC = True


def _fit_circle_centre(pts: NDArray[np.float64], radius: float, T0: Pose2D,
                       gate: float = 0.05, iterations: int = 20) -> Pose2D | None:
    """The centre of the circle of ``radius`` (m) nearest the readings ``pts`` ``(n, 2)`` in
    the least-squares sense of the geometric distance ``| |p - c| - radius |``, from the centre
    ``T0`` (the ICP result; heading 0).

    Readings within ``gate`` (m; the ICP's last gate) of the circle at ``T0`` take part;
    Gauss-Newton steps (Levenberg-damped by 1e-6) until the step is below 0.1 mm. None when
    fewer than three readings take part or the fit leaves the readings' side of the sensor
    (a centre nearer the sensor than the readings: the arc's other side). O(iterations n).
    """
    c = np.array([T0.x, T0.y], dtype=np.float64)
    d = np.hypot(*(pts - c).T)
    use = pts[np.abs(d - radius) < gate]
    if use.shape[0] < 3:
        return None
    for _ in range(iterations):
        v = use - c
        n = np.hypot(v[:, 0], v[:, 1])
        if np.any(n < 1e-9):
            return None
        J = -v / n[:, None]
        e = n - radius
        A = J.T @ J + 1e-6 * np.eye(2)
        step = np.linalg.solve(A, -J.T @ e)
        c = c + step
        if float(np.hypot(*step)) < 1e-4:
            break
    if not np.all(np.isfinite(c)) or float(c @ c) <= float(np.min(np.sum(use * use, axis=1))):
        return None
    return Pose2D(float(c[0]), float(c[1]), 0.0)


def _dominant_direction(pts: NDArray[np.float64]) -> float:
    """Direction (rad) of the principal axis of points ``(n, 2)`` (0 for fewer than 2)."""
    if pts.shape[0] < 2:
        return 0.0
    c = pts - pts.mean(axis=0)
    _, v = np.linalg.eigh(c.T @ c)
    return float(math.atan2(v[1, 1], v[0, 1]))


#: Whether another model the scan contradicts (a side attached or continued) is no rival
#: (step 4 of the module docstring); a switch for the tests that check the rule matters.
_VIABLE_RIVALS = True
#: Whether tracking removes a detection a neighbouring view shows a side of going on
#: ("sides") or sees through ("free") (:func:`track_detections`); switches for the tests.
_REMOVE_SIDES = True
_REMOVE_FREE = True
#: The carried pose's uncertainty (:func:`track_detections`): turns about the sensor up to
#: this (rad) and shifts (m) of the view's frame. The simulator's odometry over the window's
#: 2 m of travel is off by its 1.5 % scale bias (3 cm) and noise (1.4 cm), and turned by its
#: 3 % turn bias and noise: 0.05 rad over a quarter turn, so 0.06. A leg of 2.5-3 cm radius at
#: 2-3 m is missed by the beams at the carried pose (seed 17, scan 275: a true table's three
#: leg beams all conflicts, 6.5 cm off), and a pillar at 4.3 m is carried 0.2 m beside itself
#: in a turn (seed 17, scan 530).
_ODOMETRY_TURN = 0.06
_ODOMETRY_SHIFTS = ((0.0, 0.0), (0.04, 0.0), (-0.04, 0.0), (0.0, 0.04), (0.0, -0.04))
#: Whether every cluster gets the anchored candidates (step 1), not only one with a hidden
#: end (as before this stop); a switch for the tests.
_ANCHOR_ALL = True

_MATCHERS: dict[tuple[float, int, float], Any] = {}


def _mcs(params: DetectionParams):
    key = (params.distance_tolerance, params.n_cliques, params.time_limit)
    if key not in _MATCHERS:
        from .matching.registry import get_matcher

        _MATCHERS[key] = get_matcher("mcs", use_lines=False,
                                     distance_tolerance=params.distance_tolerance,
                                     n_hypotheses=params.n_cliques,
                                     time_limit=params.time_limit, max_nfa=None)
    return _MATCHERS[key]


def _pair_candidates(model: ObjectModel, fs: FeatureSet, used: set[int],
                     params: DetectionParams) -> list[tuple[Pose2D, int, int]]:
    """Poses from two scan points matching two parts of a several-part model.

    The MCS matcher offers cliques of at least three; a chair seen with two legs hiding the
    other two shows only two. Every pair of scan points not in a clique whose distance matches
    a pair of the model's parts (within ``distance_tolerance``) gives a pose per assignment,
    poses equal up to the model's symmetry counted once. Groups ``-1000 - n``.
    """
    parts = model.parts_centres()
    pts = fs.points
    free = [i for i in range(fs.n_points) if i not in used]
    if len(free) < 2:
        return []
    # (part a, part b, their distance, the bearing of b from a) of every ordered pair of parts
    model_pairs = [(a, b, float(np.hypot(*(parts[b] - parts[a]))),
                    math.atan2(*(parts[b] - parts[a])[::-1]))
                   for a in range(len(parts)) for b in range(len(parts)) if a != b]
    out: list[tuple[Pose2D, int, int]] = []
    seen: set[tuple[float, float, float]] = set()
    for ii, i in enumerate(free):
        for j in free[ii + 1:]:
            d = float(np.hypot(*(pts[j] - pts[i])))
            bearing = math.atan2(*(pts[j] - pts[i])[::-1])
            for a, _, dm, model_bearing in model_pairs:
                if abs(d - dm) > params.distance_tolerance:
                    continue
                th = bearing - model_bearing
                c, s_ = math.cos(th), math.sin(th)
                ma = parts[a]
                t = pts[i] - np.array([c * ma[0] - s_ * ma[1], s_ * ma[0] + c * ma[1]])
                key = (round(float(t[0]), 2), round(float(t[1]), 2),
                       round(model.canonical_heading(th), 1))
                if key in seen:
                    continue
                seen.add(key)
                out.append((Pose2D(float(t[0]), float(t[1]), th), 2, -1000 - len(out)))
    return out


def _candidates(model: ObjectModel, fs: FeatureSet, clusters: list,
                params: DetectionParams) -> list[tuple[Pose2D, int, int]]:
    """Candidate poses ``T_sensor_object`` with their support and group, before refinement.

    A group is one clique (``-1 - k``) or one cluster (its index): the candidates of a group
    are alternatives of which only the best is kept.
    """
    out: list[tuple[Pose2D, int, int]] = []
    if model.n_parts >= 2:
        if fs.n_points < 2:
            return out
        cands = _mcs(params).candidates(model.features(), fs)
        used: set[int] = set()
        for k, h in enumerate(cands.hypotheses):
            if h.correspondences.shape[0] >= 2:
                out.append((h.T_ref_query.inv(), int(h.correspondences.shape[0]), -1 - k))
                used |= set(h.correspondences[:, 1].tolist())
        out += _pair_candidates(model, fs, used, params)
        return out
    centre0 = model.parts_centres()[0]
    span = 2.0 * model.radius + 0.05
    for i, cl in enumerate(clusters):
        # a free-standing one-part object is a cluster of its own that fits inside the model
        if cl.n_readings < 3 or cl.extent > span:
            continue
        # ...whose ends are seen: at the field of view's limit the surface may continue outside
        if Beyond.BOUNDARY in (cl.left, cl.right):
            continue
        pts = cl.points
        c = pts.mean(axis=0)
        c = c + (math.pi / 4) * 0.5 * cl.extent * c / max(float(np.hypot(*c)), 1e-9)
        if model.symmetry == 0:
            headings = [0.0]
        else:  # from the readings' main direction, in eighth turns over the symmetry period
            # (the main direction of a box seen across a corner is 45 degrees off its sides;
            # ICP takes the rest)
            phi = _dominant_direction(pts)
            period = 2 * math.pi / model.symmetry
            headings = [phi + k * math.pi / 4 for k in range(round(period / (math.pi / 4)))]
        for th in headings:
            off = Pose2D(0.0, 0.0, th).apply(centre0[None, :])[0]
            out.append((Pose2D(float(c[0] - off[0]), float(c[1] - off[1]), th), 1, i))
        if model.polygons and (_ANCHOR_ALL or Beyond.NEARER in (cl.left, cl.right)):
            # partly hidden: its centre is not where the readings' centre says; the seen
            # corner, or the seen end of a face, fixes the pose up to which face it is. And
            # seen whole: a free end of a face is the object's corner, which places a face
            # seen head-on along itself (ICP from the centre cannot: it slides)
            out += [(T, 1, i) for T in _anchored_poses(model, pts)]
    return out


def _anchored_poses(model: ObjectModel, pts: NDArray[np.float64]) -> list[Pose2D]:
    """Poses of a polygon model with one of its corners on a seen corner or a cluster's end.

    A box partly hidden by a nearer thing shows one face, or a corner and part of two faces.
    The readings ``pts`` ``(n, 2)`` (sensor frame, in beam order) are split at the reading
    farthest from the chord of its ends when that is more than 3 cm (two faces, the corner
    between them); each seen face's direction then gives, for every corner of the model's
    polygons and either of its two sides, the pose putting that corner on the seen corner (or
    on the end reading of the face) and that side along the face, the body behind it (away
    from the sensor). Poses equal up to the symmetry are given once. O(n + V) per cluster for
    V polygon vertices; at most ``4 V`` poses.
    """
    n = pts.shape[0]
    if n < 3 or float(np.hypot(*(pts[-1] - pts[0]))) < 1e-9:
        return []
    a, b = pts[0], pts[-1]
    k = _corner_index(pts)
    # (anchor point, direction along the seen face away from the anchor)
    anchors: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []
    if k is not None:
        corner = pts[k]
        for seg, end in ((pts[:k + 1], pts[0]), (pts[k:], pts[-1])):
            u = _face_direction(seg, corner)
            anchors += [(corner, u), (end, -u)]
    # and the readings taken as one face whatever the split says: a face seen by a handful of
    # beams with one reading past a hidden corner looks like a corner a few readings in
    # (the 3 cm test is met by the noise about once in 400 readings, and by the last reading
    # round the real corner, which is then too near the end to split at)
    u = _face_direction(pts, a)
    anchors += [(a, u), (b, -u)]
    out: list[Pose2D] = []
    seen: set[tuple[float, float, float]] = set()
    for anchor, u in anchors:
        phi = math.atan2(u[1], u[0])
        for poly in model.polygons:
            m = poly.shape[0]
            for i in range(m):
                for j in (i + 1, i - 1):
                    d = poly[j % m] - poly[i]
                    th = phi - math.atan2(d[1], d[0])
                    t = anchor - Pose2D(0.0, 0.0, th).apply(poly[i][None, :])[0]
                    # the body behind the face: its centre farther from the sensor than the face
                    if float(t @ t) <= float(anchor @ anchor):
                        continue
                    key = (round(float(t[0]), 2), round(float(t[1]), 2),
                           round(model.canonical_heading(th), 1))
                    if key not in seen:
                        seen.add(key)
                        out.append(Pose2D(float(t[0]), float(t[1]), th))
    return out


def _corner_index(pts: NDArray[np.float64], min_offset: float = 0.03) -> int | None:
    """Index of the corner in readings ``pts`` ``(n, 2)`` (beam order): the reading farthest
    from the chord of the two ends, when it is more than ``min_offset`` (m) from it and has at
    least two readings on either side; None when the readings are one straight face. 3 cm:
    three times the range noise of the simulator and of a SICK LMS (1 cm), so a straight face
    is taken for a corner about once in 400 readings. O(n)."""
    n = pts.shape[0]
    if n < 5:
        return None
    a, chord = pts[0], pts[-1] - pts[0]
    L = float(np.hypot(*chord))
    if L < 1e-9:
        return None
    off = np.abs(chord[0] * (pts[:, 1] - a[1]) - chord[1] * (pts[:, 0] - a[0])) / L
    k = int(np.argmax(off))
    return k if off[k] > min_offset and 2 <= k <= n - 3 else None


def _face_direction(seg: NDArray[np.float64], anchor: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit direction of the readings ``seg`` ``(k, 2)``'s main axis, pointing away from
    ``anchor`` (one of its end readings)."""
    phi = _dominant_direction(seg)
    u = np.array([math.cos(phi), math.sin(phi)])
    if float((seg.mean(axis=0) - anchor) @ u) < 0:
        u = -u
    return u


def detect_objects(scan: Scan, database: ModelDatabase | Iterable[ObjectModel] | None = None,
                   params: DetectionParams | None = None, *, features: FeatureSet | None = None,
                   min_score: float | None = None, explain: list | None = None
                   ) -> list[Detection]:
    """Detect the database's objects in one scan (seed 001 §III.F; steps in the module docstring).

    Parameters
    ----------
    scan : Scan
    database : ModelDatabase or iterable of ObjectModel, optional
        Default :func:`mcsmatch.objects.default_database`.
    params : DetectionParams, optional
    features : FeatureSet, optional
        The scan's features if already extracted (``extract_features(scan)``).
    min_score : float, optional
        Keep detections scoring at least this (default ``params.min_score``); ``-inf`` keeps
        every candidate that survives suppression (for a precision-recall curve).
    explain : list, optional
        When given, one dict per model and candidate group (a clique, a pair, a cluster) is
        appended: ``model``, ``group``, ``pose`` and ``evidence`` (its best, polished),
        ``support`` and ``verdict``, the check that dropped it or ``"candidate"`` (then subject
        to suppression and the threshold): why an object was not reported.

    Returns
    -------
    list of Detection
        Best score first, at most one per place (suppression across models).

    Notes
    -----
    Per model: up to ``n_cliques`` MCS cliques and the two-part pairs (a several-part model),
    or, for a one-part model, a few headings on each small cluster of at least three readings
    that fits inside it and is not cut by the field of view; each candidate is refined and
    scored (module docstring). About 0.5-0.7 s CPU per scan of the simulated corridor with the
    four built-in models (``docs/objects.md``).

    Examples
    --------
    >>> from mcsmatch.simulator import World, render_scan
    >>> db = default_database()
    >>> at = Pose2D(2.0, -0.5, 0.4)
    >>> segs, legs = db["chair"].primitives(at)
    >>> w = World(walls=[[[6.0, -5.0], [6.0, 5.0]]], circles=legs, circle_labels=("leg",) * 4)
    >>> best = detect_objects(render_scan(w, Pose2D(), rng=1), db)[0]
    >>> best.model, round(best.pose.x, 2), round(best.pose.y, 2)
    ('chair', 2.0, -0.5)
    >>> db["chair"].heading_error(best.pose.theta, at.theta) < 0.02   # modulo a quarter turn
    True
    """
    from .extraction import cluster_scan, extract_features

    if not isinstance(scan, Scan):
        raise ScanError(f"detect_objects needs a Scan, got {type(scan).__name__}")
    params = params or DetectionParams()
    models = list(default_database() if database is None else database)
    threshold = params.min_score if min_score is None else float(min_score)
    fs = extract_features(scan) if features is None else features
    keep = np.hypot(fs.points[:, 0], fs.points[:, 1]) <= params.max_range if fs.n_points \
        else np.zeros(0, bool)
    fs = fs.subset(np.flatnonzero(keep), ()) if fs.n_points else fs.points_only()
    image = RangeImage(scan)
    memo = _Memo(image, params)  # the scores and fits repeated within this scan
    readings = image.points
    clusters = [c for c in cluster_scan(scan)
                if float(np.min(c.ranges)) <= params.max_range]
    cands: list[Detection] = []
    # every model's best refined candidate per group (a clique, or a cluster for the
    # one-part models), polished when promising
    best: dict[tuple[str, int], tuple[Pose2D, ObjectScore, int]] = {}
    # every refined pose of a one-part model per cluster: the same model at another pose is a
    # rival too (a box seen by one face, its other end hidden: which face is it?)
    others: dict[tuple[str, int], list[tuple[Pose2D, float]]] = {}
    for model in models:
        for T0, support, group in _candidates(model, fs, clusters, params):
            c = T0.translation
            near = readings[np.hypot(*(readings - c).T) <= model.radius + params.icp_gate]
            T = memo.refine(model, T0, near)
            if T.distance > params.max_range + model.radius:
                continue
            ev = memo.score(model, T)
            if group < 0:  # a clique's pose from leg centres can beat ICP on one-beam legs
                ev0 = memo.score(model, T0)
                if ev0.score > ev.score:
                    T, ev = T0, ev0
            key = (model.name, group)
            if group >= 0:
                others.setdefault(key, []).append((T, ev.score))
            if key not in best or ev.score > best[key][1].score:
                best[key] = (T, ev, support)
    by_name = {m.name: m for m in models}
    for key, (T, ev, support) in list(best.items()):
        # polish the promising ones, and every clique (a handful): thin legs seen by one or
        # two beams each score badly until the pose is right to a centimetre
        if ev.score >= 0.5 * params.min_score or -1000 < key[1] < 0:
            T, ev = _polish(image, by_name[key[0]], T, ev, params, memo)
            best[key] = (T, ev, support)
    round_scores: dict[tuple[int, str], float] = {}
    outlines = {m.name: m.outline(0.02) for m in models}
    for (name, group), (T, ev, support) in best.items():
        model = by_name[name]

        def why(reason: str, name=name, group=group, T=T, ev=ev, support=support) -> None:
            if explain is not None:
                explain.append({"model": name, "group": group, "pose": T, "evidence": ev,
                                "verdict": reason, "support": support})

        if _FOV_CUT and _cut_by_fov(image, outlines[name], T):
            why("cut by the field of view")
            continue
        if not stands_free(ev):
            why("does not stand free")
            continue
        if group >= 0 and ev.free_sides < 2 and _corner_index(clusters[group].points) is None:
            # one side hidden, and one straight face seen: one end of a wall between a nearer
            # thing and an opening looks just like it; a seen corner as well as the free end
            # shows two of the object's corners
            why("one side hidden and no corner seen")
            continue
        if group <= -1000 and (ev.occluded or ev.conflicts or ev.clutter):
            # two parts seen: the others must be hidden by the object itself, not behind
            # something else, and nothing may contradict it
            why("two parts seen and something contradicts or hides the rest")
            continue
        if group >= 0:
            # a one-part model must explain its place clearly better than the other one-part
            # models there (from any cluster) and than a round thing of its size: otherwise the
            # scan cannot tell which. Another model is no rival where the scan contradicts it
            # at its best (polished) pose: a side of its silhouette shows the surface going on
            # past its outline within its clearance (a bin fitted to part of a pillar's face,
            # the rest of the face beside it) or along its face behind a nearer thing. Only
            # that positive evidence counts: a side merely not shown free (a shadow wider than
            # the rival's own size allows) says nothing against it (seed 0, scan 86: a true
            # bin whose hidden side the larger pillar's shadow allowance accepted)
            rivals = [b[1].score for (n, g), b in best.items() if g >= 0 and n != name
                      and math.hypot(b[0].x - T.x, b[0].y - T.y)
                      < 0.5 * (by_name[n].radius + model.radius)
                      and not (_VIABLE_RIVALS
                               and (b[1].attached_sides or b[1].continued_sides))]
            rivals += [sc for T2, sc in others.get((name, group), ())
                       if math.hypot(T2.x - T.x, T2.y - T.y) > params.pose_distinct[0]
                       or model.heading_error(T2.theta, T.theta) > params.pose_distinct[1]]
            rk = (group, model.name)
            if rk not in round_scores:
                round_scores[rk] = _round_alternative(image, clusters[group], model, params, T,
                                                      memo)
            if ev.score - max([round_scores[rk], *rivals]) < params.min_margin:
                why(f"within the margin of a rival: best rival "
                    f"{max(rivals, default=-math.inf):.2f}, round {round_scores[rk]:.2f}")
                continue
        why("candidate")
        cands.append(Detection(name, T, ev.score, ev, support))
    radius = {m.name: m.radius for m in models}
    cands.sort(key=lambda d: -d.score)
    kept: list[Detection] = []
    for d in cands:
        if all(math.hypot(d.pose.x - k.pose.x, d.pose.y - k.pose.y)
               >= 0.5 * (radius[d.model] + radius[k.model]) for k in kept):
            kept.append(d)
    return [d for d in kept if d.score >= threshold]


# ------------------------------------------------------------------------------------------
# tracking over neighbouring views (seed 001 §IV.B)
# ------------------------------------------------------------------------------------------
#: Verdicts of :func:`detect_objects` that say "this scan cannot tell", not "this scan says
#: no": a rival within the margin, one side hidden with no corner seen, a side neither free
#: nor an accepted shadow. A candidate dropped by one of them can be settled by another view
#: of the same place (:func:`track_detections`); "does not stand free" only when no side is
#: attached or continued (those sides show a surface going on past the object: a "no").
_UNDECIDED = ("within the margin of a rival", "one side hidden and no corner seen",
              "does not stand free")


def _undecided(rec: dict) -> bool:
    ev = rec["evidence"]
    if ev.attached_sides or ev.continued_sides or ev.score <= 0:
        return False
    return rec["verdict"].startswith(_UNDECIDED)


def track_detections(detections: Sequence[Sequence[Detection]], explains: Sequence[list],
                     poses: Sequence[Pose2D], database: ModelDatabase | Iterable[ObjectModel]
                     | None = None, params: DetectionParams | None = None, *,
                     window: int = 2, scans: Sequence[Scan] | None = None,
                     removed: list | None = None) -> list[list[Detection]]:
    """Detections settled by neighbouring views of the same object (seed 001 §IV.B).

    Seed 001 proposes "tracking found objects until they were seen from more than one
    perspective": one view of a box with one side hidden cannot tell a pillar from a bin, nor
    a free-standing pillar from a wall's end, when the part that would tell is behind the
    nearer thing; a view a metre further on often shows it. Per scan ``k`` this keeps its own
    detections and adds each candidate of ``explains[k]`` that :func:`detect_objects` dropped
    only because the scan could not tell (a rival within the margin, one side hidden and no
    corner seen, a side neither free nor an accepted shadow; never a side attached or
    continued, nor a score <= 0) when, over the views ``j`` within ``window`` scans of ``k``
    (the candidate's pose carried into scan ``j`` by ``poses[j]^-1 poses[k]``, a view being
    that model's best candidate in scan ``j`` within ``params.pose_distinct`` of it):

    * some view reports the same model there (a detection of scan ``j`` at ``params.min_score``
      or more): that view showed the object standing free and beating its look-alikes;
    * no view contradicts it (its candidate there has a side attached or continued: a surface
      going on past the outline; the object does not move, so one such view rules it out);
    * against every other one-part model a view shows there and none contradicts, the
      log-likelihood ratios of the views, summed (views taken as independent, like beams),
      exceed ``params.min_margin``; a several-part model has no rival, as in one scan.

    With ``scans`` (stop 18), tracking also *removes*: a detection (its own scan's or an added
    one) is dropped when some view ``j`` within the window contradicts it, the model carried
    into scan ``j`` by odometry as above. The carried pose is uncertain (the odometry's error
    over the window, :data:`_ODOMETRY_TURN`: up to 0.06 rad of turn, so 0.2 m at 4 m), so a
    view judges the model at its *best* pose there: its own candidates of that model within
    the pose tolerances widened by that uncertainty, and the carried pose refined by ICP
    against scan ``j``'s readings and polished.

    * **Its sides seen going on** (``"sides"``): at every such fitted pose that the view
      cannot tell from its best one (within ``params.min_margin``) and that shows the
      object's place (at least three hits), a side is attached or continued (a surface goes
      on past the outline: a wall's corner seen from further along the wall, a bin that the
      next view shows to be the end of a longer surface). The same "no" that keeps tracking
      from adding a candidate, asked of the best fit only: an unfitted pose a few
      centimetres off sees the object's own edge beside it, and whether readings past a
      shadow continue a face can turn on a centimetre of the pose.
    * **Its place seen free** (``"free"``): scan ``j``'s beams see through where the model
      would stand. The evidence of the beams rendered on it (hits and conflicts; clutter, a
      return beside it, does not count: a person passing, or the object's own edge at a pose
      a few centimetres off) is at most ``-params.min_score`` (as strong a "not there" as a
      detection needs for "there") at every pose tried: the fitted ones, the carried one, and
      the carried one turned about the sensor over the uncertainty in steps that move it by
      at most 3 cm (a leg's radius) and shifted by 4 cm. Objects do not move; people do, and
      a table seen on a person's legs and a chair's is gone, or half gone, a second later.
      Hidden or out of view in scan ``j`` the model gets occluded beams or none (evidence
      near 0): no contradiction.

    Only detections scoring above 0 are checked (at or below 0 no threshold of the curve keeps
    them anyway). ``removed``, when given, receives ``(scan, detection, rule, view)`` for each.
    An added detection keeps its own scan's score (the same scale as the per-scan curve), so
    the precision-recall curve of the tracked detections is comparable with the per-scan one.
    Overlapping detections are then suppressed as in one scan (best score first).

    Parameters
    ----------
    detections : sequence of lists of Detection
        Per scan, :func:`detect_objects` with ``min_score=-inf``.
    explains : sequence of lists
        Per scan, its ``explain`` records (:func:`detect_objects`).
    poses : sequence of Pose2D
        Per scan, a pose in one frame (odometry is enough: views a few metres apart).
    database, params : as :func:`detect_objects`.
    window : int
        Views on either side (default 2: with ``mcsmatch detect --every 5`` on the corridor,
        views up to 2 m of travel away; chosen before any tracked run, not tuned).
    scans : sequence of Scan, optional
        The scans themselves (same order): turns on the removal rules above.
    removed : list, optional
        Receives the removals, for the explanation.

    Returns
    -------
    list of lists of Detection
        Per scan, best score first.

    Notes
    -----
    O(K w C^2) for K scans of C candidate records each; no scan is searched again. The
    removal scores each detection in each view: one :func:`score_object` (O(b (C + S)) for b
    beams on it), and an ICP and a polish only when that one says "not there".
    """
    params = params or DetectionParams()
    models = {m.name: m for m in (default_database() if database is None else database)}
    n = len(detections)
    if len(explains) != n or len(poses) != n:
        raise ScanError("track_detections needs as many explain lists and poses as scans")
    if isinstance(window, bool) or not isinstance(window, int) or window < 0:
        raise ScanError(f"window must be a whole number >= 0, got {window!r}")
    reported = [[d for d in dets if d.score >= params.min_score] for dets in detections]
    lim_d, lim_h = params.pose_distinct

    def view(j: int, name: str, T: Pose2D) -> dict | None:
        """Model ``name``'s best record in scan ``j`` within the tolerances of ``T`` (frame
        of ``j``)."""
        best = None
        for r in explains[j]:
            P = r["pose"]
            if (r["model"] == name and math.hypot(P.x - T.x, P.y - T.y) <= lim_d
                    and models[name].heading_error(P.theta, T.theta) <= lim_h
                    and (best is None or r["evidence"].score > best["evidence"].score)):
                best = r
        return best

    def rivals(j: int, name: str, T: Pose2D) -> dict[str, dict]:
        """Per other one-part model, its best record in scan ``j`` at the place of ``T``."""
        out: dict[str, dict] = {}
        for r in explains[j]:
            m = models.get(r["model"])
            if r["model"] == name or m is None or m.n_parts != 1:
                continue
            P = r["pose"]
            if (math.hypot(P.x - T.x, P.y - T.y) < 0.5 * (m.radius + models[name].radius)
                    and (r["model"] not in out
                         or r["evidence"].score > out[r["model"]]["evidence"].score)):
                out[r["model"]] = r
        return out

    images: dict[int, RangeImage] = {}

    def image(j: int) -> RangeImage:
        if j not in images:
            images[j] = RangeImage(scans[j])
        return images[j]

    through_weight = params.sensor.conflict_weight
    floor = -params.min_score

    def through(ev: ObjectScore) -> float:
        # the evidence of the beams rendered on the model only (hits and conflicts): clutter
        # is a return beside it (a person passing, or the object's own edge when the carried
        # pose is a few centimetres off), not a beam seeing through where it would stand
        return ev.score - through_weight * ev.clutter

    def side_on(ev: ObjectScore) -> bool:
        return bool(ev.attached_sides or ev.continued_sides)

    def contradicts(j: int, name: str, Tj: Pose2D) -> str | None:
        """Whether scan ``j`` contradicts model ``name`` at ``Tj`` (frame of ``j``).

        Sides: judged at the model's best fitted pose there (its own candidates of scan
        ``j`` within the tolerances, and the carried pose refined by ICP and polished); an
        unfitted pose a few centimetres off sees the object's own edge beside it. Free: the
        best evidence of the beams on it at any of those poses, the carried one and the
        carried one moved over the odometry's uncertainty. The refinement and the search run
        only when the cheap evidence (the candidates and the carried pose) says "no"."""
        model = models[name]
        im = image(j)
        # the view's own candidates for it: within the tolerances widened by the carried
        # pose's uncertainty (a turn of the frame moves a far object most)
        reach = lim_d + _ODOMETRY_TURN * Tj.distance
        fitted = [r["evidence"] for r in explains[j]
                  if r["model"] == name
                  and math.hypot(r["pose"].x - Tj.x, r["pose"].y - Tj.y) <= reach
                  and model.heading_error(r["pose"].theta, Tj.theta) <= lim_h + _ODOMETRY_TURN]
        ev0 = score_object(im, model, Tj, params)
        best_through = max([through(ev0), *map(through, fitted)])
        side_hint = side_on(max(fitted, key=lambda e: e.score)) if fitted else side_on(ev0)
        if not (_REMOVE_SIDES and side_hint) and not (_REMOVE_FREE and best_through <= floor):
            return None
        pts = im.points
        near = pts[np.hypot(*(pts - Tj.translation).T) <= model.radius + params.icp_gate]
        T2 = refine_pose(model, Tj, near, params)
        if math.hypot(T2.x - Tj.x, T2.y - Tj.y) <= lim_d:
            ev2 = score_object(im, model, T2, params)
            ev3 = _polish(im, model, T2, ev2, params)[1]
            fitted += [ev3]
            best_through = max(best_through, through(ev2), through(ev3))
        # the view must show the object's place (at least three hits, the fewest readings
        # the detector calls a surface), and every fitted pose the view cannot tell from its
        # best (within the margin) must show a side going on: whether the readings past a
        # shadow continue a face turns on a centimetre of the pose (seed 15, scan 480: a true
        # bin continued at 16.9 nats, occluded at 16.4)
        seen = [e for e in fitted if e.hits >= _CONTINUE_READINGS]
        if _REMOVE_SIDES and seen:
            top = max(e.score for e in seen)
            if all(side_on(e) for e in seen if e.score >= top - params.min_margin):
                return "sides"
        if not (_REMOVE_FREE and best_through <= floor):
            return None
        # turns in steps that move the object by at most a leg's radius (3 cm)
        n_turn = int(math.ceil(_ODOMETRY_TURN * Tj.distance / 0.03))
        for dth in np.linspace(-_ODOMETRY_TURN, _ODOMETRY_TURN, 2 * n_turn + 1):
            for dx, dy in _ODOMETRY_SHIFTS:
                if through(score_object(im, model, Pose2D(dx, dy, dth) @ Tj, params)) > floor:
                    return None
        return "free"

    def contradiction(k: int, d: Detection) -> tuple[str, int] | None:
        for j in range(max(0, k - window), min(n, k + window + 1)):
            if j == k:
                continue
            why = contradicts(j, d.model, (poses[j].inv() @ poses[k]) @ d.pose)
            if why is not None:
                return why, j
        return None

    if scans is not None and len(scans) != n:
        raise ScanError("track_detections needs as many scans as detection lists")
    result: list[list[Detection]] = []
    for k in range(n):
        cands = list(detections[k])
        for rec in explains[k]:
            if not _undecided(rec):
                continue
            name, T = rec["model"], rec["pose"]
            model = models[name]
            confirmed, contradicted = False, False
            margins: dict[str, float] = {}
            ruled_out: set[str] = set()
            for j in range(max(0, k - window), min(n, k + window + 1)):
                Tj = (poses[j].inv() @ poses[k]) @ T      # the candidate in scan j's frame
                v = rec if j == k else view(j, name, Tj)
                if j != k and any(d.model == name and math.hypot(d.pose.x - Tj.x,
                                                                 d.pose.y - Tj.y) <= lim_d
                                  and model.heading_error(d.pose.theta, Tj.theta) <= lim_h
                                  for d in reported[j]):
                    confirmed = True
                if v is None:
                    continue
                if v["evidence"].attached_sides or v["evidence"].continued_sides:
                    contradicted = True
                    break
                if model.n_parts != 1:
                    continue
                for rname, r in rivals(j, name, v["pose"]).items():
                    if r["evidence"].attached_sides or r["evidence"].continued_sides:
                        ruled_out.add(rname)
                    margins[rname] = (margins.get(rname, 0.0) + v["evidence"].score
                                      - r["evidence"].score)
            if not confirmed or contradicted:
                continue
            if any(m < params.min_margin for r, m in margins.items() if r not in ruled_out):
                continue
            cands.append(Detection(name, T, rec["evidence"].score, rec["evidence"],
                                   int(rec.get("support", 1))))
        cands.sort(key=lambda d: -d.score)
        kept: list[Detection] = []
        for d in cands:
            if all(math.hypot(d.pose.x - q.pose.x, d.pose.y - q.pose.y)
                   >= 0.5 * (models[d.model].radius + models[q.model].radius) for q in kept):
                kept.append(d)
        if scans is not None:
            survivors = []
            for d in kept:
                why = contradiction(k, d) if d.score > 0 else None
                if why is None:
                    survivors.append(d)
                elif removed is not None:
                    removed.append((k, d, *why))
            kept = survivors
        result.append(kept)
    return result


# ------------------------------------------------------------------------------------------
# evaluation against ground truth
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class DetectionEvaluation:
    """Detections of a run judged against its ground truth (:func:`evaluate_detection`).

    Attributes
    ----------
    detections : list of dict
        One per candidate (every score): ``scan``, ``model``, ``pose`` (x, y, theta in the
        sensor frame), ``score``, ``evidence``, ``outcome`` (``"tp"``, ``"fp"`` or
        ``"ignored"``: it found a true object that is visible but not *in view*, below
        ``min_beams``, so it counts neither way), ``object`` (index into ``world.objects`` or
        None), ``position_error`` (m) and ``heading_error`` (rad, modulo symmetry) when matched.
    truth : list of dict
        One per object in view per scan: ``scan``, ``object``, ``model``, ``beams``,
        ``distance`` (m), ``score`` (of the detection that found it, None if none did).
    min_beams : int
    threshold : float
        The operating threshold used for ``detected`` and ``false_positives``.
    n_scans : int
        Scans the detector ran on.
    seconds : float
        Wall time of the whole run.
    tracked : DetectionEvaluation or None
        The same scans judged with the detections of :func:`track_detections` (each scan's own
        detections plus those its neighbouring views settle), against the same truth; None
        when tracking was off (``track_window = 0``). Reported beside the per-scan figures,
        never instead of them.
    removed : list of dict or None
        Of a tracked evaluation: the detections tracking removed (:func:`track_detections`),
        each ``scan``, ``model``, ``pose``, ``score``, ``rule`` (``"sides"`` or ``"free"``),
        ``view`` (the contradicting scan) and ``outcome`` (its judgement per scan: ``"tp"``,
        ``"fp"``, ``"ignored"``, or ``"added"`` for one tracking had added).
    """

    detections: list[dict]
    truth: list[dict]
    min_beams: int
    threshold: float
    n_scans: int
    seconds: float = 0.0
    tracked: DetectionEvaluation | None = None
    removed: list[dict] | None = None

    def curve(self) -> list[dict[str, float]]:
        """The precision-recall curve: one point per distinct score of a tp or fp detection.

        Each point: ``threshold`` (detections scoring at least this are kept), ``recall``
        (found objects in view / objects in view), ``precision``, ``tp``, ``fp``.
        """
        scored = sorted(((d["score"], d["outcome"]) for d in self.detections
                         if d["outcome"] != "ignored"), key=lambda t: -t[0])
        n = len(self.truth)
        out, tp, fp = [], 0, 0
        for i, (s, outcome) in enumerate(scored):
            tp += outcome == "tp"
            fp += outcome == "fp"
            if i + 1 < len(scored) and scored[i + 1][0] == s:
                continue
            out.append({"threshold": float(s), "recall": tp / n if n else float("nan"),
                        "precision": tp / (tp + fp), "tp": tp, "fp": fp})
        return out

    def summary(self) -> dict[str, Any]:
        """The JSON summary: ``objects``, ``detected``, ``false_positives``,
        ``recall_at_zero_fp``, ``threshold_at_zero_fp`` and more (see ``mcsmatch detect``)."""
        n = len(self.truth)
        tp_scores = np.array([d["score"] for d in self.detections if d["outcome"] == "tp"])
        fp_scores = np.array([d["score"] for d in self.detections if d["outcome"] == "fp"])
        max_fp = float(fp_scores.max()) if fp_scores.size else -math.inf
        above = tp_scores[tp_scores > max_fp]
        at_t = lambda arr: int(np.sum(arr >= self.threshold))  # noqa: E731
        per_model: dict[str, dict[str, int]] = {}
        for t in self.truth:
            pm = per_model.setdefault(t["model"], {"objects": 0, "detected": 0,
                                                   "false_positives": 0})
            pm["objects"] += 1
            pm["detected"] += int(t["score"] is not None and t["score"] >= self.threshold)
        for d in self.detections:
            if d["outcome"] == "fp" and d["score"] >= self.threshold:
                per_model.setdefault(d["model"], {"objects": 0, "detected": 0,
                                                  "false_positives": 0})["false_positives"] += 1
        return {
            "scans": self.n_scans,
            "objects": n,
            "min_beams": self.min_beams,
            "threshold": self.threshold,
            "detected": at_t(tp_scores),
            "false_positives": at_t(fp_scores),
            "recall": at_t(tp_scores) / n if n else None,
            "precision": (at_t(tp_scores) / (at_t(tp_scores) + at_t(fp_scores))
                          if at_t(tp_scores) + at_t(fp_scores) else None),
            "recall_at_zero_fp": int(above.size) / n if n else None,
            "threshold_at_zero_fp": float(above.min()) if above.size else None,
            "max_false_positive_score": max_fp if fp_scores.size else None,
            "per_model": per_model,
            "seconds": self.seconds,
            **({} if self.removed is None else {"removed": _removal_counts(self.removed,
                                                                            self.threshold)}),
        }


def _removal_counts(removed: list[dict], threshold: float) -> dict[str, dict[str, int]]:
    """Per rule, the removed detections by their per-scan outcome, and how many of them
    scored at least ``threshold``: ``{"free": {"fp": 3, "tp": 0, ..., "fp_at_threshold": 1,
    ...}}``."""
    out: dict[str, dict[str, int]] = {}
    for r in removed:
        c = out.setdefault(r["rule"], {})
        c[r["outcome"]] = c.get(r["outcome"], 0) + 1
        if r["score"] >= threshold:
            key = f"{r['outcome']}_at_threshold"
            c[key] = c.get(key, 0) + 1
    return out


def evaluate_detection(scans: Sequence[Scan], world, database: ModelDatabase | None = None,
                       params: DetectionParams | None = None, *, laser=None,
                       min_beams: int = 10, match_distance: float = 0.2,
                       match_heading: float = 0.3, track_window: int = 0,
                       in_view: str = "outline",
                       progress: Callable[[int, int], None] | None = None,
                       runner=None) -> DetectionEvaluation:
    """Detect objects in every scan of a simulated run and judge them by the world's truth.

    Parameters
    ----------
    scans : sequence of Scan
        With ``true_pose`` (``T_world_sensor``) and ``timestamp`` (people move).
    world : World
        With ``objects`` (:func:`mcsmatch.simulator.object_world`).
    database : ModelDatabase, optional
        Default :func:`mcsmatch.objects.default_database`; it must hold every placed model.
    params : DetectionParams, optional
        ``params.min_score`` is the operating threshold; every candidate is kept for the curve.
    laser : LaserModel, optional
        For the truth's beams (default ``LaserModel()``, the simulator's).
    min_beams : int
        An object is *in view* when at least this many beams land first on it and the field of
        view does not cut it (neither the first nor the last beam lands on it: the detector,
        like the feature extraction, claims nothing that may continue outside the view).
        Default 10 (kept; chosen before any detection run): a 0.5° laser puts ten beams on a
        0.45 m face at 5 m, enough for the face's length, a corner and the beams beside it;
        with fewer, a corner (what fixes a box's pose) has two or three beams per face. Beams
        are counted only where they land on the object first: a beam blocked by a nearer
        thing is not counted. Objects not in view are not counted in
        the recall, and detecting them is not a false positive (a detection of the wrong model
        there is).
    match_distance, match_heading : float
        A detection finds a true object of the same model within this position error (m) and
        heading error (rad, modulo the model's symmetry).
    track_window : int
        With ``w > 0``, the run is judged a second time with :func:`track_detections` over
        the ``w`` scans before and after each (of ``scans``, in order; their odometry gives the
        relative poses): :attr:`DetectionEvaluation.tracked`. Default 0 (off).
    in_view : {"outline", "end_beams"}
        What "the field of view does not cut it" means. ``"outline"`` (default since stop 20):
        the object's whole outline lies inside the field of view (within half a beam of its
        first and last beams; ``outside_fov`` of :func:`~mcsmatch.simulator.visible_objects`),
        the same test the detector applies to a candidate (:func:`_cut_by_fov`).
        ``"end_beams"`` (stops 16-19): neither the first nor the last beam lands on it. The
        two differ only for an object with gaps between its parts: a table or chair whose
        first and last beams pass between its legs while a leg stands behind a 180-degree
        scanner was "in view" by the beams and is not by its outline. The definition the
        words always gave is the scan showing the object whole (seed 001 §IV.B counts the
        chairs present in 360-degree scans, every one of them whole in its scan); the beam
        test was a proxy for it that legged objects defeat, found at stop 19 when the
        detector's own field-of-view rule dropped 1-3 such objects per seed. Both are
        reported at stop 20 (``experiments/detect_tracking.py``).
    progress : callable, optional
        ``progress(done, total)`` after each scan (after each batch of chunks on a cluster;
        :func:`detect_scans`).
    runner : mcsmatch.parallel.Runner, optional
        Where the per-scan detection runs (:func:`detect_scans`; default in this process). The
        detections, and so every figure, are the same whatever runs them.

    Returns
    -------
    DetectionEvaluation

    Notes
    -----
    Per scan: detections best first each take the nearest untaken true object (same model,
    within the tolerances, visible by at least one beam). O(scans x detection cost).
    """
    from .simulator import LaserModel, visible_objects

    if isinstance(track_window, bool) or not isinstance(track_window, int) or track_window < 0:
        raise ScanError(f"track_window must be a whole number >= 0, got {track_window!r}")
    if in_view not in ("outline", "end_beams"):
        raise ScanError(f"in_view must be 'outline' or 'end_beams', got {in_view!r}")
    params = params or DetectionParams()
    database = default_database() if database is None else database
    laser = LaserModel() if laser is None else laser
    models = {m.name: m for m in database}
    missing = sorted({o.name for o in world.objects} - set(models))
    if missing:
        raise ScanError(f"the world holds objects the database has no model of: {missing}")
    truth_out: list[dict] = []
    truths: list[list[dict]] = []
    t0 = time.perf_counter()
    for k, scan in enumerate(scans):
        if scan.true_pose is None:
            raise ScanError(f"scan {k} has no true pose to judge detections by")
    per_scan, explains = detect_scans(scans, database, params, min_score=-math.inf,
                                      explain=bool(track_window), runner=runner,
                                      progress=progress)
    for k, scan in enumerate(scans):
        truth = visible_objects(world, scan.true_pose, laser, time=scan.timestamp)
        truths.append(truth)
        for t in truth:
            cut = t["at_fov_edge"] or (in_view == "outline" and t["outside_fov"])
            if t["beams"] >= min_beams and not cut:
                truth_out.append({"scan": k, "object": t["index"], "model": t["name"],
                                  "beams": t["beams"], "distance": t["pose"].distance,
                                  "score": None})
    seconds = time.perf_counter() - t0

    outcome_of: dict[int, str] = {}

    def judge(found: list[list[Detection]]) -> tuple[list[dict], list[dict]]:
        rows = [dict(r) for r in truth_out]
        by_key = {(r["scan"], r["object"]): r for r in rows}
        out: list[dict] = []
        for k, dets in enumerate(found):
            seen = [t for t in truths[k] if t["beams"] > 0]
            taken: set[int] = set()
            for d in dets:
                out.append(_judge_one(d, models[d.model], seen, taken, by_key, k,
                                      match_distance, match_heading))
                outcome_of.setdefault(id(d), out[-1]["outcome"])
        return out, rows

    dets_out, truth_rows = judge(per_scan)
    tracked = None
    if track_window:
        poses = [s.odometry if s.odometry is not None else s.true_pose for s in scans]
        t1 = time.perf_counter()
        removed: list = []
        found = track_detections(per_scan, explains, poses, database, params,
                                 window=track_window, scans=scans, removed=removed)
        tdets, trows = judge(found)
        gone = [{"scan": k, "model": d.model, "pose": list(d.pose.as_xytheta()),
                 "score": d.score, "rule": rule, "view": j,
                 "outcome": outcome_of.get(id(d), "added")} for k, d, rule, j in removed]
        tracked = DetectionEvaluation(tdets, trows, int(min_beams), float(params.min_score),
                                      len(scans), seconds + time.perf_counter() - t1,
                                      removed=gone)
    return DetectionEvaluation(dets_out, truth_rows, int(min_beams), float(params.min_score),
                               len(scans), seconds, tracked)


def _detect_chunk(context: tuple, chunk: list[int]) -> list[tuple[list[Detection], list[dict]]]:
    """:func:`detect_scans`' unit of work (module level, so that a worker can unpickle it):
    ``(detections, explain records)`` of each scan index of ``chunk``."""
    scans, database, params, min_score, explain = context
    out = []
    for k in chunk:
        ex: list[dict] | None = [] if explain else None
        found = detect_objects(scans[k], database, params, min_score=min_score, explain=ex)
        out.append((found, ex or []))
    return out


def detect_scans(scans: Sequence[Scan], database: ModelDatabase | None = None,
                 params: DetectionParams | None = None, *, min_score: float | None = None,
                 explain: bool = False, runner=None,
                 progress: Callable[[int, int], None] | None = None, chunk_size: int = 4
                 ) -> tuple[list[list[Detection]], list[list[dict]]]:
    """:func:`detect_objects` on every scan, in this process or on a cluster.

    Parameters
    ----------
    scans : sequence of Scan
    database, params, min_score
        As for :func:`detect_objects`.
    explain : bool
        Also collect each scan's explain records (:func:`detect_objects`' ``explain``).
    runner : mcsmatch.parallel.Runner, optional
        An entered runner (``with Runner(jobs) as runner``): the scans go to its workers in
        chunks of ``chunk_size`` consecutive scans, the results come back in scan order
        (:meth:`~mcsmatch.parallel.Runner.map`). Default: a plain loop here. The detection of a
        scan depends on that scan alone, so the output is the same whatever runs it.
    progress : callable, optional
        ``progress(done, total)`` (scans): after each scan in this process; on a cluster after
        each batch of twice as many chunks as there are workers (a map call each).
    chunk_size : int
        Scans per chunk on a cluster (4: 2-4 s of work a chunk, against a few ms to send it).

    Returns
    -------
    (detections, explains)
        One list per scan each (``explains`` lists are empty without ``explain``).

    Notes
    -----
    O(scans x detection cost) work; on ``N`` workers about ``1/N`` of the wall time plus the
    cluster's start (a few seconds) and one copy of the scans per worker.
    """
    database = default_database() if database is None else database
    params = params or DetectionParams()
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise ScanError(f"chunk_size must be a whole number >= 1, got {chunk_size!r}")
    scans = list(scans)
    n = len(scans)
    context = (scans, database, params, min_score, explain)
    results: list[tuple[list[Detection], list[dict]]] = []
    if runner is None or not getattr(runner, "distributed", False):
        for k in range(n):
            results += _detect_chunk(context, [k])
            if progress is not None:
                progress(k + 1, n)
    else:
        chunks = [list(range(i, min(i + chunk_size, n))) for i in range(0, n, chunk_size)]
        batch = 2 * max(1, runner.n_workers)
        for b in range(0, len(chunks), batch):
            for part in runner.map(_detect_chunk, chunks[b:b + batch], context=context):
                results += part
            if progress is not None:
                progress(len(results), n)
    return [r[0] for r in results], [r[1] for r in results]


def _judge_one(d: Detection, model: ObjectModel, seen: list[dict], taken: set[int],
               by_key: dict[tuple[int, int], dict], k: int, match_distance: float,
               match_heading: float) -> dict:
    """One detection of scan ``k`` judged: it takes the nearest untaken true object of its model
    within the tolerances (``seen``: visible by at least one beam); a true object in view
    (``by_key``) gets its score."""
    best, best_err = None, None
    for t in seen:
        if t["name"] != d.model or t["index"] in taken:
            continue
        e = math.hypot(t["pose"].x - d.pose.x, t["pose"].y - d.pose.y)
        h = model.heading_error(t["pose"].theta, d.pose.theta)
        if e <= match_distance and h <= match_heading and (best_err is None
                                                            or e < best_err[0]):
            best, best_err = t, (e, h)
    rec = {"scan": k, "model": d.model, "pose": list(d.pose.as_xytheta()),
           "score": d.score, "evidence": d.evidence.to_dict(), "object": None,
           "position_error": None, "heading_error": None}
    if best is None:
        rec["outcome"] = "fp"
        return rec
    taken.add(best["index"])
    rec.update(object=best["index"], position_error=best_err[0], heading_error=best_err[1])
    row = by_key.get((k, best["index"]))
    if row is not None:
        rec["outcome"] = "tp"
        row["score"] = d.score
    else:
        rec["outcome"] = "ignored"
    return rec


# ------------------------------------------------------------------------------------------
# figures (draw into an Axes you pass; the library never picks a backend)
# ------------------------------------------------------------------------------------------
def plot_detections(ax, scan: Scan, detections: Sequence[Detection],
                    database: ModelDatabase | None = None, *,
                    truth: Sequence[dict] | None = None, threshold: float | None = None) -> None:
    """Draw a scan's readings and the detected models' outlines at their poses (sensor frame).

    ``truth`` (rows of :func:`mcsmatch.simulator.visible_objects`) adds the true objects' outlines
    dashed; detections below ``threshold`` are drawn faint.
    """
    database = default_database() if database is None else database
    models = {m.name: m for m in database}
    pts = scan.points()
    ax.plot(pts[:, 0], pts[:, 1], ".", ms=2, color="0.3", label="readings")
    ax.plot([0], [0], marker=(3, 0, -90), ms=10, color="k")
    colours = dict(zip(models, ["tab:blue", "tab:orange", "tab:green", "tab:purple",
                                "tab:brown", "tab:pink"] * 4, strict=False))
    for t in truth or ():
        if t["beams"] <= 0 or t["name"] not in models:
            continue
        for part in models[t["name"]].outline_parts(t["pose"]):
            ax.plot(part[:, 0], part[:, 1], "--", lw=0.8, color="k")
        ax.annotate(f"true {t['name']}", (t["pose"].x, t["pose"].y), fontsize=7,
                    xytext=(0, -16), textcoords="offset points", ha="center", color="0.3")
    for d in detections:
        faint = threshold is not None and d.score < threshold
        for part in models[d.model].outline_parts(d.pose):
            ax.plot(part[:, 0], part[:, 1], "-", lw=0.8 if faint else 1.8,
                    color=colours[d.model], alpha=0.3 if faint else 1.0)
        if not faint:
            ax.annotate(f"{d.model} {d.score:.0f}", (d.pose.x, d.pose.y), fontsize=7,
                        xytext=(0, 9), textcoords="offset points", ha="center",
                        color=colours[d.model])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, sensor frame)")
    ax.set_ylabel("y (m)")


def precision_recall_zoom(evaluation: DetectionEvaluation,
                          tracked: DetectionEvaluation | None = None
                          ) -> tuple[float, float, float, float] | None:
    """The region ``(recall_lo, recall_hi, precision_lo, precision_hi)`` where the curves of
    :func:`plot_precision_recall` leave precision 1 and differ, for a zoomed panel beside the
    whole curve; None when nothing was scored.

    Recall from 0.05 below the lowest recall at zero false positives of the curves drawn (the
    point where the first one drops below precision 1; the highest recall reached when none
    does) to 0.01 past the highest recall reached, at least 0.1 wide; precision from the lowest
    of any curve's points in that recall range to 1, padded by a tenth of that span (at least
    0.002) either side. On the corridor the curves differ between precision 0.97 and 1, a
    strip 1-3 % of the 0-1 axis high (seed 41, every 5th scan: 0.985 at the end). O(detections).

    >>> ev = DetectionEvaluation(
    ...     detections=[{"scan": 0, "model": "bin", "score": s, "outcome": o}
    ...                 for s, o in [(30.0, "tp"), (20.0, "tp"), (12.0, "fp"), (10.0, "tp")]],
    ...     truth=[{"scan": 0, "object": i, "model": "bin", "beams": 20, "distance": 2.0,
    ...             "score": None} for i in range(4)], min_beams=10, threshold=8.0, n_scans=1)
    >>> [round(v, 3) for v in precision_recall_zoom(ev)]   # recall 0.5 at zero fp; 0.667 at 12
    [0.45, 0.76, 0.633, 1.033]
    """
    curves = [evaluation.curve()] + ([tracked.curve()] if tracked is not None else [])
    points = [(c["recall"], c["precision"], c["fp"]) for cv in curves for c in cv
              if math.isfinite(c["recall"])]
    if not points:
        return None
    top = max(r for r, _, _ in points)
    # the recall at zero false positives of each curve: its last point before the first fp
    starts = []
    for cv in curves:
        clean = [c["recall"] for c in cv if c["fp"] == 0 and math.isfinite(c["recall"])]
        if any(c["fp"] > 0 for c in cv):
            starts.append(max(clean, default=0.0))
    lo = max(0.0, min(starts, default=top) - 0.05)
    hi = top + 0.01
    if hi - lo < 0.1:
        lo = max(0.0, hi - 0.1)
    low = min(p for r, p, _ in points if r >= lo)
    pad = max(0.1 * (1.0 - low), 0.002)
    return lo, hi, low - pad, 1.0 + pad


def plot_precision_recall(ax, evaluation: DetectionEvaluation, *,
                          tracked: DetectionEvaluation | None = None,
                          zoom: tuple[float, float, float, float] | None = None) -> None:
    """Precision against recall over the score threshold, the zero-false-positive point marked.

    ``tracked`` (:attr:`DetectionEvaluation.tracked`) adds the tracked detections' curve and
    zero-false-positive point beside the per-scan ones. Where the two curves agree (often: at
    precision 1 up to the first false positive) the per-scan curve is drawn wide and pale with
    round markers and the tracked one thin, dashed and with triangles on top of it, so both
    stay visible. The legend is drawn only when something was plotted (a run with no scored
    detection draws empty axes, without matplotlib's "No artists with labels" warning).

    ``zoom`` ``(recall_lo, recall_hi, precision_lo, precision_hi)`` (from
    :func:`precision_recall_zoom`) draws only that region, every point marked and without the
    legend (for a panel beside the whole curve, which then marks the region with
    :func:`mark_zoom`); default: the whole curve, both axes 0-1.02.
    """
    curve = evaluation.curve()
    s = evaluation.summary()
    # in the zoomed region every point is a marker (a few dozen there); over the whole curve,
    # about 25 of them
    every = (lambda n: 1) if zoom is not None else (lambda n: max(1, n // 25))  # noqa: E731
    if curve:
        ax.plot([c["recall"] for c in curve], [c["precision"] for c in curve], "-", color="C0",
                lw=4, alpha=0.45, marker="o", ms=4, markevery=every(len(curve)),
                zorder=2, label="per scan, over the score threshold (wide, pale)")
    if tracked is not None:
        tc, ts = tracked.curve(), tracked.summary()
        if tc:
            ax.plot([c["recall"] for c in tc], [c["precision"] for c in tc], "--", color="C1",
                    lw=1.3, marker="^", ms=4, markevery=every(len(tc)), zorder=3,
                    label="tracked over neighbouring views (thin, dashed, on top)")
        if ts["recall_at_zero_fp"] is not None and ts["threshold_at_zero_fp"] is not None:
            ax.plot([ts["recall_at_zero_fp"]], [1.0], "D", mfc="none", mec="C1", ms=9, mew=2,
                    zorder=4, label=f"tracked, zero false positives: recall "
                    f"{ts['recall_at_zero_fp']:.3f} (score >= {ts['threshold_at_zero_fp']:.1f})")
    if s["recall_at_zero_fp"] is not None and s["threshold_at_zero_fp"] is not None:
        # an open ring drawn last, so that the default threshold's square at the same point
        # (no false positive above it either) does not hide it
        ax.plot([s["recall_at_zero_fp"]], [1.0], "o", mfc="none", mec="C3", ms=12, mew=2,
                zorder=4, label=f"per scan, zero false positives: recall "
                f"{s['recall_at_zero_fp']:.3f} (score >= {s['threshold_at_zero_fp']:.1f})")
    if s["recall"] is not None and s["precision"] is not None:
        ax.plot([s["recall"]], [s["precision"]], "s", color="C2",
                label=f"default threshold {s['threshold']:.0f}: recall {s['recall']:.3f}, "
                      f"precision {s['precision']:.3f}")
    ax.set_xlabel(f"recall (objects in view, >= {s['min_beams']} beams)")
    ax.set_ylabel("precision")
    ax.grid(alpha=0.3)
    if zoom is not None:
        ax.set_xlim(zoom[0], zoom[1])
        ax.set_ylim(zoom[2], zoom[3])
        return
    ax.set_xlim(0, 1.02)
    ax.set_ylim(0, 1.02)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="lower left", fontsize=8)


def mark_zoom(ax, zoom: tuple[float, float, float, float]) -> None:
    """Outline the region ``zoom`` (:func:`precision_recall_zoom`) on the whole curve's axes
    ``ax``: a grey rectangle, labelled, where a zoomed panel beside it looks."""
    from matplotlib.patches import Rectangle

    lo, hi, plo, phi = zoom
    ax.add_patch(Rectangle((lo, plo), hi - lo, phi - plo, fill=False, ec="0.35", lw=1.0,
                           ls=":", zorder=5))
    ax.annotate("zoomed: right", (lo, plo), xytext=(0, -11), textcoords="offset points",
                fontsize=7, color="0.35", ha="left")
