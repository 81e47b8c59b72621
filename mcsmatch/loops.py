"""Loop closure over a whole log (issue 9 items 5-6): every scan a query against the earlier run.

The pipeline, for every query scan ``q`` (seed 001, §III.B steps 1-3):

1. the **database** is every scan at least ``min_travel`` (10 m) of travel before ``q``, so only
   true revisits count, not the scans the robot just passed;
2. a **shortlist** of the ``shortlist`` (k) scans with the nearest global signatures
   (:mod:`mcsmatch.signature`, a KD-tree; :func:`loop_shortlist`), optionally re-ranked by
   the descriptor votes of the query's anchors (:attr:`LoopParams.rerank`, :class:`AnchorVotes`);
3. each shortlisted scan is **matched** with a registered matcher (``triad``, ``mcs``, ...); the
   pose of every accepted match is **scored** with the sensor model (:mod:`mcsmatch.scoring`),
   giving the candidates ``<z_i, T_i, s_i>``; a candidate whose heading the odometry between
   the two scans contradicts (a twin corridor turned by pi) is dropped
   (:attr:`LoopParams.heading_check`, :func:`heading_gate`);
4. so is the best candidate when the **query's recent path** (8 m of odometry,
   :attr:`LoopParams.path`) does not fit the database around its scan (:func:`path_fit`), and
   then the next best is judged;
5. the answers of the queries along the path lend candidates (:attr:`LoopParams.pool`), and the
   **neighbouring queries vote** on each candidate (:attr:`LoopParams.sequence`,
   :func:`sequence_support`): the query's answer is its candidate of highest **confidence**,
   the score discounted by the votes against it (:attr:`LoopParams.answer`), and the threshold
   is swept on that confidence.

The **protocol** follows the loop-closure test of FLIRT (Tipaldi and Arras, ICRA 2010), with the
corrected poses as ground truth:

* a loop **exists** for a query when a database scan lies within 3 m and 1 rad of it;
* the query's best candidate is **correct** when its pose agrees with the truth within 0.5 m and
  0.2 rad;
* sweeping a threshold on the confidence gives precision (correct among reported) and recall
  (correct among the queries for which a loop exists).

The work is split into chunks of queries and run by :class:`mcsmatch.parallel.Runner`, serially
or on dask.distributed, with identical results.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import os
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import MCSMatchError, ScanError
from .geometry import Pose2D, recent_poses, wrap_angle
from .parallel import Runner, chunked
from .recognition.acceptance import DEFAULT_MIN_MARGIN as _DEFAULT_MIN_MARGIN
from .recognition.acceptance import DEFAULT_MIN_SUPPORT as _DEFAULT_MIN_SUPPORT
from .scan import Scan
from .signature import SignatureParams

__all__ = [
    "LoopParams",
    "LoopCandidate",
    "QueryOutcome",
    "LoopResult",
    "find_loops",
    "travel_distances",
    "loop_ground_truth",
    "DEFAULT_MIN_SCORE",
    "decide_outcomes",
    "path_readings",
    "path_fit",
    "sequence_support",
    "heading_gate",
    "AnchorVotes",
    "loop_shortlist",
]

logger = logging.getLogger(__name__)

#: Confidence (:attr:`QueryOutcome.confidence`, nats per beam in view, at most the score) at
#: and above which a loop closure is reported when no ground truth chooses a threshold (g2o /
#: CSV export of a new run): 1.19. **How it was chosen** (re-chosen since the sequence votes):
#: the lowest value that keeps precision >= 0.99 on *every* log it was chosen on, i.e. the
#: largest of their 0.99-precision thresholds with the defaults: intel 0.52, aces 1.19, csail
#: 0.74 (MCS, README "Loop closure"); a run without ground truth should not fall below the
#: precision of the hardest building seen. The earlier rule, the *median* of such thresholds
#: (1.17, chosen on the score before the path test, the lending and the votes), let ACES's
#: pi-turned twin corridors through (24 of 26 correct). Checked, not tuned, on the last stop's
#: candidates (best candidates at confidence >= 1.19 judged by the corrected poses,
#: /work/tmp/loops20/thr.py): intel 294 of 294 (recall 0.462), aces 23 of 23 (0.264), csail 1
#: of 1 (0.020: its answers seldom score that high), held out seattle 32 of 32 (0.596),
#: freiburg-101 70 of 70 (0.488), belgioioso 18 of 18 (0.452), edmonton 18 of 18: precision
#: 1.0 everywhere, at a recall that varies from building to building. Out of a maximum of log(4) =
#: 1.386. Not the recognition threshold (:data:`mcsmatch.recognition.DEFAULT_MIN_SCORE`),
#: which accepts every place above it. Not re-chosen at stop 23: with the heading test and that
#: stop's defaults the 0.99-precision thresholds are intel 0.19, aces 0.66, csail 0.59 (README
#: "Loop closure", "Stop 23"), so 1.19 keeps precision at the cost of recall.
DEFAULT_MIN_SCORE = 1.19


@dataclass(frozen=True, slots=True)
class LoopParams:
    """The loop-closure run and its evaluation protocol.

    Attributes
    ----------
    min_travel : float
        Database scans must lie at least this far back along the path (m): 10 m (issue 9).
    shortlist : int
        Signature neighbours matched per query (k): 20. Measured on intel/aces/csail
        (``experiments/shortlist_survival.py``): a scan within 1 m survives in 0.74/0.54/0.53
        of the queries at k = 20 (0.68/0.47/0.40 at k = 10); k = 20 kept ``loops`` on Intel
        within the 60 s budget on 2 cores then (33.8 s; 57.6 s with the lending and the votes
        at load 1-3, docs/results.md "Loop closure, stop 20"). The ceiling it sets (stop 20): of
        the loop queries without a correct best answer, intel 48 of 60 and csail 23 of 25 have
        no candidate on any true scan; the nearest true scan ranks within the first 20 / 50 /
        100 signatures for 0.64 / 0.73 / 0.82 of Intel's loop queries and 0.67 / 0.84 / 0.86
        of CSAIL's (the 10 m exclusion is not the cause). k = 50 was not run: 2.5 times the
        matches, which are most of a query's time.
    shortlist_more : int
        A second stage (0: off, the default): a query whose best candidate after the shortlist
        and the propagation scores below ``more_below`` (or that has none) also matches the
        next ``shortlist_more`` signature neighbours (ranks ``shortlist`` to ``shortlist +
        shortlist_more``), before the answers are lent. Why: the signature rank sets the
        ceiling (stop 20: the nearest true scan ranks within the first 20 / 50 signatures for
        0.64 / 0.73 of Intel's loop queries), and a query with a confident answer needs no
        more; the matches grow only by the weak queries' share. Measured offline at stop 21
        (MCS matches of ranks 20-40 added to the defaults' candidates, then the library's
        lending and votes; recall at precision 0.99, off -> ``shortlist_more=20``, ``more_below
        =0.5``): intel 0.826 -> 0.847 (ceiling 0.889 -> 0.893; 0.42 more matches), aces 0.278
        -> 0.278 (0.61 more), csail 0.333 -> 0.255 (0.69 more; its ceiling unchanged at 0.510:
        the new candidates add disagreeing votes to correct answers); thresholds 0.8, 1.0 and
        1.19 alike. Not the default: it costs CSAIL, and Intel's matches (78 % of a run) grow by
        0.42, past the 60 s budget on 2 cores.
    more_below : float
        The first stage's best score below which the second stage runs: 0.5, the propagation's
        ``seed_score`` (below it most best candidates are wrong, the score's PR curves).
    rerank : int
        Re-ranking of the shortlist by descriptor votes (0: off, the default): the ``rerank``
        nearest signatures (``rerank >= shortlist``) are ordered by the **descriptor votes** of
        the query's anchors for them (:class:`AnchorVotes`: the retrieval of the global
        localiser, each anchor voting ``1 / (1 + d)`` for the scans of its nearest database
        anchors), per anchor of the database scan (a scan with many anchors collects many
        votes by chance), and the first ``shortlist`` are matched; the same number of matches.
        Why: the signature rank is the ceiling (above). Measured first (stop 22,
        ``experiments/loops_retrieval.py`` and ``/work/tmp/loops22/offline3.py``, a scan within
        3 m and 1 rad in the top 20, intel / aces / csail): signatures 0.638 / 0.792 / 0.667;
        votes over the whole database *instead* 0.597 / 0.639 / 0.490 (votes per anchor 0.647
        / 0.792 / 0.549; votes of 2 m submaps fused by the odometry, or a query path of 2 m,
        lower still on CSAIL); the union of the signature top 10 and the votes top 10 0.645 /
        0.806 / 0.569; the signature top 40 re-ranked by votes per anchor 0.682 / 0.778 /
        0.667 (a scan within 1 m: 0.740 -> 0.767, 0.540 -> 0.570, 0.528 -> 0.602). Single
        scans have about 40 anchors (3.8 oriented features on Intel), too few for votes to
        tell places apart on their own; they separate the signature's near ties better. 40
        (twice the shortlist) was picked before the full runs. Full runs (``--jobs 2``, MCS,
        recall at precision 0.99, off -> 40): intel 0.826 -> 0.830 (best correct at any
        threshold 0.889 -> 0.895), aces 0.278 -> 0.278 (0.764 -> 0.750), csail 0.333 -> 0.294
        (0.510 both): not the default. Costs one vote query per query (median 8 ms on Intel)
        and the oriented features (:func:`mcsmatch.extraction.extract_features`).
    chance_test : bool
        Whether the matcher keeps its chance test (:attr:`mcsmatch.matching.base.
        AcceptanceParams.max_nfa`, 1.0; default True): a match whose verified features a scan
        pair of that feature density could give by chance is refused before it is scored.
        ``False`` runs the matcher with a ``max_nfa`` no match exceeds (unless
        ``matcher_params`` set it), so the sensor-model score, the path test and the votes
        judge every match; each keeps its NFA (:attr:`LoopCandidate.nfa`). Why: offline
        (stop 22, ``/work/tmp/loops22/matchfail.py``), of CSAIL's 51 loop queries 34 have a
        true scan (3 m, 1 rad) among their 20 nearest signatures, but MCS accepts a match on
        one for only 20 (19 correct): 27 of the refusals on those true scans are the chance
        test's (3-10 verified features at CSAIL's density); without it 32 are accepted, 25
        correct. Full runs (``--jobs 2``, MCS, on -> off): the best answer correct at any
        threshold intel 0.889 -> 0.891, aces 0.764 -> 0.764, csail 0.510 -> 0.725, but recall
        at precision 0.99 intel 0.826 -> 0.834, aces 0.278 -> 0.083, csail 0.333 -> 0.118:
        the chance matches also lend and vote, and wrong answers rise above correct ones
        (docs/results.md, "Loop closure, stop 22"). Not the default.
    loop_distance, loop_angle : float
        A loop exists within 3 m and 1 rad (FLIRT's protocol).
    correct_distance, correct_angle : float
        A candidate is correct within 0.5 m and 0.2 rad of the true relative pose (FLIRT).
    min_score : float
        Threshold for the reported closures when no ground truth is available
        (:data:`DEFAULT_MIN_SCORE`); with ground truth the threshold at precision 0.99 is used.
    propagate : int
        Sequence propagation (0: off): a second pass adds to the candidates of query ``q`` the
        scans that continue the loops found for the queries ``q - propagate .. q + propagate``
        (if query ``q'`` closed a loop with scan ``r'``, query ``q`` probably sees scan
        ``r' +- (q - q')``, the revisit running the same way or the other), each with its two
        neighbours. 3: the scans a few metres along; a run is ordered, and a revisit follows
        the earlier path for a while. Candidates are still matched and scored like the others.
    seed_score : float
        Only best candidates scoring at least this seed the propagation: 0.5 (below it most
        best candidates are wrong, see the score's PR curves).
    max_propagated : int
        At most this many propagated scans per query: 10 (highest seed scores first).
    chunk_size : int
        Queries per task sent to a worker: 16 (enough tasks to balance 2-8 workers on a run of
        a few hundred scans, few enough that scheduling costs nothing).
    travel_source : {"auto", "odometry", "true"}
        Where the travel distance comes from (see :func:`travel_distances`).
    accept : {"each", "distinct"}
        ``"each"`` (default): the best candidate by score alone. ``"distinct"``: a query's
        best candidate is its answer only when it is distinctive
        (:mod:`mcsmatch.recognition.acceptance`): it beats every candidate implying a query
        pose elsewhere (database scan pose, from the odometry, composed with the matched pose)
        by ``min_margin`` and ``min_support`` others imply the same pose; the score threshold
        then applies to the queries that pass. Not the default here, unlike place recognition:
        measured with the defaults (``experiments/acceptance.py loops``), at margin 0.5 recall
        at precision 0.99 goes from 0.558 to 0.566 (Intel, MCS) and 0.137 to 0.157 (CSAIL), but
        from 0.097 to 0.056 on ACES and 0.712 to 0.519 on seattle: the rivals of a loop-closure
        query are mostly the scans next to the true one matched with a wrong pose, not a place
        elsewhere, so the rule rejects true closures (docs/results.md).
    min_margin, min_support :
        The distinctiveness rule's thresholds (its defaults,
        :data:`~mcsmatch.recognition.acceptance.DEFAULT_MIN_MARGIN`, ``DEFAULT_MIN_SUPPORT``).
    path : float
        Metres of the query's recent path (odometry) whose readings must also fit the database
        around the candidate's scan (0: off, the single-scan protocol of FLIRT). 8 m: shorter
        than ``min_travel``, so the path never reaches the database and the database never
        holds the path (:func:`path_fit`). A departure from FLIRT's one scan against one scan,
        as in :attr:`mcsmatch.localisation.LocaliseParams.history`: a robot closing loops has
        its own last metres of odometry.
    path_neighbourhood : float
        The database scans within this much travel of the candidate's scan (either way, placed
        by the odometry between them) are what the path must fit: 10 m.
    path_min_fit : float
        A candidate is dropped when its path fit (:func:`path_fit`) is below this: 0.3, the
        localiser's ``path_min_fit``, taken unchanged. The query's answer is then its best
        candidate whose path fits. Path 8 m and neighbourhood 10 m were the first values tried
        (16 m / 16 m was not better on ACES). Measured, MCS, recall at precision 0.99 with
        ``mcsmatch loops LOG --jobs 2 --json`` against ``--path 0``: intel 0.558 -> 0.577, aces
        0.097 -> 0.111, csail 0.137 -> 0.314 (the logs it was built on); not tuned on: seattle
        0.712 -> 0.750, freiburg-101 1.000 -> 0.977 (two of its 86 true closures dropped),
        belgioioso 0.452 -> 0.452. It also drops true closures: the best
        candidate is correct at any threshold for 0.734 -> 0.706 of Intel's loop queries.
    pool : float
        Metres of the query's recent path whose queries lend it their answers (0: off): the
        best candidate of every earlier query ``q'`` within 8 m of travel that scores at least
        ``pool_min_score``, composed with the odometry from ``q'`` to ``q`` (``T_ref_q =
        T_ref_q' @ odo_q'^-1 @ odo_q``), becomes a candidate of ``q`` too: refined by ICP of
        ``q``'s readings against the database around ``ref`` (:func:`refine_on_tree`), scored
        with the sensor model with ``q``'s own scan (against ``ref`` or the database scan
        nearest the lent pose, whichever is higher, capped at the lender's score:
        :func:`_pooled_chunk`) and judged by the path test like the others
        (:func:`_pool_candidates`, a third pass). Why: the shortlist caps Intel's recall (a scan
        within 3 m survives k = 20 in 64 % of its loop queries), and a robot that closed a loop
        a few metres ago is still on it: of the 159 Intel loop queries without a correct
        candidate, 118 had one among the best candidates of the queries along their last 8 m
        (composed poses within 0.5 m / 0.2 rad of the truth, before refinement). 8 m: the
        path's length (:attr:`path`), taken unchanged. A departure from FLIRT's independent
        queries, as the path test is; it is causal (only earlier queries lend).
    pool_min_score : float
        Only answers scoring at least this lend: 1.17, what :data:`DEFAULT_MIN_SCORE` was when
        lending was built (the answers a run without ground truth then reported; kept when that
        threshold moved to 1.19 on the confidence, so the candidates stay those measured).
        Measured with every lender above ``seed_score`` (0.5) instead (serial runs of intel
        and csail, MCS, the other defaults): wrong answers
        (a corridor turned by pi on CSAIL, a near miss 0.9 m along one on Intel) were lent,
        refined to a higher score than their lender's, and set the threshold at precision 0.99
        (recall Intel 0.577 -> 0.096; CSAIL 0.314 -> 0.137 in a variant that also moved the
        candidate to the database scan nearest the query, dropped as worse on Intel); lending
        only what would be reported kept every log at or above its recall without lending.
    sequence : float
        Metres of travel either side of a query whose queries vote on its answer (0: off;
        :func:`sequence_support`): the answer's pose, composed with the query odometry to each
        neighbouring query ``q'`` within 8 m (before or after: the decision waits for 8 m of
        travel), is compared with the candidates of ``q'`` on database scans within
        ``path_neighbourhood`` (10 m) of travel of the answer's scan, brought into its frame by
        the database odometry. ``q'`` **agrees** when one of them lies within
        ``sequence_distance`` and ``sequence_angle`` of the composed pose, **disagrees** when it
        has such candidates but none agrees, and has no vote otherwise. The threshold is then
        swept on the answer's **confidence** ``score * (agree + 1) / (agree + disagree + 2)``
        (:attr:`QueryOutcome.confidence`): the sensor-model score times Laplace's rule of
        succession for the chance that a neighbour agrees (a uniform prior: an answer nobody
        votes on keeps half its score, one that 20 neighbours confirm 0.95 of it; a query or
        answer scan without odometry keeps its score). A revisit is a run of queries whose
        answers compose; a chance match is mostly contradicted by its neighbours, or has none.
        Why: wrong answers outscored correct ones on the sensor-model score alone; on the
        candidates of the last stop's runs (README "Loop closure") 0.98 of the votes on
        Intel's correct answers agree, 0.36 of those on its wrong ones. 8 m: the path's length
        (:attr:`path`), 10 m: the path's neighbourhood, both taken unchanged. A candidate lent
        by the query itself, or lent to it (the lender's candidates on the same scan), does not
        vote: it is the same evidence. Measured offline on those candidates (MCS, recall at
        precision 0.99, the logs it was chosen on): intel 0.673 -> 0.826, aces 0.153 -> 0.278,
        csail 0.314 -> 0.333; the full runs are in the README. A departure from FLIRT's
        independent queries, as the path and the lending are; not causal (8 m of delay).
    sequence_distance, sequence_angle : float
        A neighbour's candidate agrees within 1.0 m and 0.3 rad of the composed pose: twice the
        correctness tolerance in distance (0.5 m) and 1.5 times in angle (0.2 rad), for the
        odometry of up to 8 m on both sides. The first values tried with 8 m; 0.5 m / 0.2 rad
        and 2 m / 0.5 rad were measured too (docs/results.md, "Sequence votes").
    answer : {"score", "confidence"}
        Which candidate is the query's answer. ``"confidence"`` (default since stop 23): every
        candidate of the query is voted on, and the answer is the one with the highest
        confidence (ties: the higher score), so the quantity the threshold is swept on also
        picks the answer (a correct candidate below a look-alike on the score wins when its
        neighbours confirm it). ``"score"``: the best sensor-model score; the votes then only
        discount it. Measured at stop 20 on the candidates of that stop's runs (the same
        candidates: only the choice changes; MCS, recall at precision 0.99, ``score`` ->
        ``confidence``): intel 0.826 -> 0.876 (best correct at any threshold 0.889 -> 0.906),
        aces 0.278 -> 0.264 (0.764 -> 0.792: one more wrong answer of its pi-turned twin
        corridors, confirmed by 22 neighbours, rose to the top), csail 0.333 -> 0.373; seattle
        0.923 -> 0.942, freiburg-101 and belgioioso unchanged. It was not the default then
        because it cost ACES; the heading test (:attr:`heading_check`, stop 23) removes those
        twins, and with it full runs (``mcsmatch loops LOG --jobs 2 --json``, ``--answer
        score`` -> ``confidence``) give intel 0.878 -> 0.889, aces 0.931 -> 0.931, csail 0.373
        -> 0.412, and on the logs not chosen on seattle 0.942 -> 0.942, freiburg-101 0.977 ->
        0.977, belgioioso 0.903 -> 0.903, edmonton 1.000 -> 1.000, orebro 0.462 -> 0.462: no
        log loses, so it is the default now. It votes on every candidate (about ``shortlist``
        times the work of the votes on the best: 3 s more CPU in the main process on Intel).
    votes : {"query", "origin"}
        What a vote is. ``"origin"`` (default since stop 23): one vote per **origin of
        evidence**, the query whose own scan was matched (:func:`origin`: the candidate's query,
        or its lender for a lent candidate): in each neighbour an origin agrees when one of its
        candidates there agrees, else disagrees; ``agree`` counts the distinct origins that
        agree in some neighbour, ``disagree`` those that disagree and agree nowhere, and a
        candidate with the answer's own origin does not vote. Copies of one answer lent to many
        neighbours are then one vote, not one per neighbour holding a copy. ``"query"``: one
        vote per neighbouring query, agreeing when any of its candidates agrees
        (:func:`sequence_support`). Why: see :attr:`pool_direction`. Measured at stop 21
        offline on that stop's candidates (MCS, recall at precision 0.99, ``query`` ->
        ``origin``): lending from earlier queries only, intel 0.826 -> 0.811, aces 0.278 ->
        0.208, csail 0.333 -> 0.333; with ``pool_direction="both"`` intel 0.835 -> 0.800, aces
        0.208 -> 0.208, csail 0.157 -> 0.333; with both and ``answer="confidence"`` intel 0.880
        -> 0.882, aces 0.222 -> 0.222, csail 0.176 -> 0.373. It undid CSAIL's collapse under
        lending both ways, but ACES's first wrong answers were twin corridors confirmed by
        17-19 *independent* matches, so it was not the default then. The heading test
        (:attr:`heading_check`) removes those twins: with it and the answer by confidence,
        full runs (``mcsmatch loops LOG --jobs 2 --json``, stop 23; ``pool_direction``
        ``"earlier"`` with votes per query -> ``"both"`` with votes per origin) give intel 0.889
        -> 0.911, aces 0.931 -> 0.972, csail 0.412 -> 0.431 (README "Loop closure", "Stop 23",
        with the logs not chosen on): the default now, with ``pool_direction="both"``.
    pool_direction : {"earlier", "both"}
        Which queries lend (:attr:`pool`). ``"both"`` (default since stop 23): the queries of
        the last 8 m and of the next 8 m (the answer then waits for 8 m of travel, as the votes
        do; a later query lends only a scan in the query's own database). ``"earlier"``: the
        queries of the last 8 m only (causal). A later query's correct answer predicts the
        truth for 15 of Intel's 60 loop queries without a correct best answer (stop 20), but
        counted per query the copies of one wrong answer lent to several neighbours confirmed
        each other (CSAIL 0.333 -> 0.157 at stop 21): hence :attr:`votes` ``"origin"``, the
        pair's default. Measured at stop 21 offline (recall at precision 0.99, ``earlier`` ->
        ``both``, votes per query): intel 0.826 -> 0.835 (best correct at any threshold 0.889
        -> 0.932), aces 0.278 -> 0.208, csail 0.333 -> 0.157; per origin, and the stop-23 full
        runs that made both the default, see :attr:`votes`. Not causal: a query's answer is
        known 8 m of travel after it (as with the votes, :attr:`sequence`).
    heading_check : float
        Tolerance (rad) of the **odometry's heading test** (0: off; :func:`heading_gate`): a
        candidate ``(ref, T_ref_q)`` is dropped when its heading differs by more than this from
        the heading the odometry gives between the two scans, ``(odo_ref^-1 @ odo_q).theta``
        (wrapped to ``[-pi, pi)``). Only the heading: the odometry's position drifts by metres
        across a loop (up to 7.2 m on ACES between a query and its answer), its heading by
        tenths of a radian. A candidate whose scan or query has no odometry is not tested (a
        log without odometry, orebro, runs as with the test off). Why: ACES's confident wrong
        answers are twin corridors turned by pi (stop 22): one 180° scan, its last 8 m of path
        (:attr:`path`) and its neighbours' answers (:attr:`sequence`) all fit the turned
        corridor, since the robot drives the same symmetric hall either way; only the robot's
        own record of having turned round tells them apart. What FLIRT and the seed do: each
        query alone, no odometry; a departure, as the path, the lending and the votes are, and
        a stronger one: it trusts the odometry's heading across the whole loop (here 40-430 m
        of travel), not only over the last metres. 1.0 rad: the protocol's own ``loop_angle``,
        and 1.7 times the largest heading error of the odometry between a query and its best
        answer on the logs it was chosen on (intel 0.27 rad over up to 431 m, aces 0.23 over
        268 m, csail 0.59 over 381 m; ``experiments/loops_heading.py`` measures it on any log).
        Replayed on the stop-22 defaults' candidates, no correct best answer of intel, aces or
        csail is dropped at 0.5, 1.0, 1.57 or 2.5 rad, and 0.5 and 1.0 give the same recall;
        1.57 keeps fewer wrong answers out (Intel 0.828 against 0.884). It assumes the
        odometry's heading drifts by less than that between two visits of a place; beyond it
        true closures are dropped (recall falls, precision holds). Measured (README "Loop
        closure", docs/results.md "Loop closure, stop 23").
    """

    min_travel: float = 10.0
    shortlist: int = 20
    loop_distance: float = 3.0
    loop_angle: float = 1.0
    correct_distance: float = 0.5
    correct_angle: float = 0.2
    min_score: float = DEFAULT_MIN_SCORE
    propagate: int = 3
    seed_score: float = 0.5
    max_propagated: int = 10
    shortlist_more: int = 0
    more_below: float = 0.5
    rerank: int = 0
    chance_test: bool = True
    chunk_size: int = 16
    travel_source: str = "auto"
    accept: str = "each"
    min_margin: float = _DEFAULT_MIN_MARGIN
    min_support: int = _DEFAULT_MIN_SUPPORT
    path: float = 8.0
    path_neighbourhood: float = 10.0
    path_min_fit: float = 0.3
    pool: float = 8.0
    pool_min_score: float = 1.17
    sequence: float = 8.0
    sequence_distance: float = 1.0
    sequence_angle: float = 0.3
    answer: str = "confidence"
    votes: str = "origin"
    pool_direction: str = "both"
    heading_check: float = 1.0

    def __post_init__(self) -> None:
        if self.answer not in ("score", "confidence"):
            raise ValueError(f"LoopParams.answer must be 'score' or 'confidence', "
                             f"got {self.answer!r}")
        if self.votes not in ("query", "origin"):
            raise ValueError(f"LoopParams.votes must be 'query' or 'origin', got {self.votes!r}")
        if self.pool_direction not in ("earlier", "both"):
            raise ValueError(f"LoopParams.pool_direction must be 'earlier' or 'both', "
                             f"got {self.pool_direction!r}")
        if self.accept not in ("distinct", "each"):
            raise ValueError(f"LoopParams.accept must be 'distinct' or 'each', "
                             f"got {self.accept!r}")
        self.distinct_params()  # validates min_margin, min_support
        for name in ("min_travel", "loop_distance", "loop_angle", "correct_distance",
                     "correct_angle", "min_score", "path", "path_neighbourhood", "path_min_fit",
                     "pool", "pool_min_score", "sequence", "sequence_distance",
                     "sequence_angle", "heading_check"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"LoopParams.{name} must be a finite number, got {v!r}")
        if self.min_travel < 0 or self.loop_distance <= 0 or self.loop_angle <= 0:
            raise ValueError("LoopParams: min_travel >= 0, loop_distance and loop_angle > 0")
        if self.path < 0 or self.path_neighbourhood < 0:
            raise ValueError("LoopParams: path and path_neighbourhood must be >= 0 (m)")
        if self.pool < 0:
            raise ValueError("LoopParams: pool must be >= 0 (m)")
        if not 0 <= self.heading_check <= math.pi:
            raise ValueError(f"LoopParams.heading_check must be 0 (off) or a tolerance in "
                             f"(0, pi] rad, got {self.heading_check!r}")
        if self.sequence < 0 or self.sequence_distance <= 0 or self.sequence_angle <= 0:
            raise ValueError("LoopParams: sequence must be >= 0 (m), sequence_distance and "
                             "sequence_angle > 0")
        if self.correct_distance <= 0 or self.correct_angle <= 0:
            raise ValueError("LoopParams: correct_distance and correct_angle must be positive")
        if not isinstance(self.shortlist_more, int) or isinstance(self.shortlist_more, bool) \
                or self.shortlist_more < 0:
            raise ValueError(f"LoopParams.shortlist_more must be an int >= 0, "
                             f"got {self.shortlist_more!r}")
        if not (isinstance(self.more_below, (int, float)) and math.isfinite(self.more_below)):
            raise ValueError(f"LoopParams.more_below must be a finite number, "
                             f"got {self.more_below!r}")
        if not isinstance(self.chance_test, bool):
            raise ValueError(f"LoopParams.chance_test must be True or False, "
                             f"got {self.chance_test!r}")
        if not isinstance(self.rerank, int) or isinstance(self.rerank, bool) or self.rerank < 0 \
                or (self.rerank and self.rerank < self.shortlist):
            raise ValueError(f"LoopParams.rerank must be 0 (off) or an int >= shortlist "
                             f"({self.shortlist}), got {self.rerank!r}")
        for name in ("shortlist", "chunk_size", "max_propagated"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"LoopParams.{name} must be a positive integer, got {v!r}")
        if not isinstance(self.propagate, int) or self.propagate < 0:
            raise ValueError(f"LoopParams.propagate must be an int >= 0, got {self.propagate!r}")
        if not math.isfinite(self.seed_score):
            raise ValueError("LoopParams.seed_score must be finite")
        if self.travel_source not in ("auto", "odometry", "true"):
            raise ValueError("LoopParams.travel_source must be 'auto', 'odometry' or 'true'")

    def distinct_params(self):
        """The :class:`~mcsmatch.recognition.acceptance.DistinctParams` of this run."""
        from .recognition.acceptance import DistinctParams

        return DistinctParams(min_margin=self.min_margin, min_support=self.min_support)


@dataclass(frozen=True, slots=True)
class LoopCandidate:
    """One scored candidate ``<z_ref, T_ref_query, score>`` of a query."""

    query: int
    ref: int
    T_ref_query: Pose2D
    score: float
    overlap: float
    n_matched: int
    hits: int
    conflicts: int
    match_ms: float
    #: Fit of the query's recent path to the database around ``ref`` (:func:`path_fit`); NaN
    #: when not computed (no path, the gate off, or a better candidate already passed).
    path_fit: float = float("nan")
    #: The earlier query whose answer, composed with the odometry, gave this candidate
    #: (:attr:`LoopParams.pool`); -1 for a candidate matched from the query's own scan.
    pooled_from: int = -1
    #: The matcher's number of false alarms for the match (:attr:`mcsmatch.matching.base.
    #: MatchResult.nfa`: the chance matches this good expected at the pair's feature density);
    #: NaN when not computed (a lent candidate, fewer than 3 verified features).
    nfa: float = float("nan")


@dataclass(frozen=True, slots=True)
class QueryOutcome:
    """What one query produced: its shortlist, the accepted candidates, the best one."""

    query: int
    shortlist: tuple[int, ...]
    candidates: tuple[LoopCandidate, ...]
    query_ms: float
    #: Whether the best candidate is distinctive (:mod:`mcsmatch.recognition.acceptance`);
    #: True when the rule is off.
    distinct: bool = True
    #: Its score margin over the best candidate implying a pose elsewhere (NaN: not decided).
    margin: float = float("nan")
    #: Candidates implying the best one's pose (the best not counted; -1: not decided).
    support: int = -1
    #: Candidates dropped because the query's path did not fit (:attr:`LoopParams.path_min_fit`).
    path_rejected: int = 0
    #: Candidates dropped because the odometry's heading contradicts them
    #: (:attr:`LoopParams.heading_check`, :func:`heading_gate`).
    heading_rejected: int = 0
    #: Neighbouring queries whose candidates agree / disagree with the best candidate
    #: (:func:`sequence_support`; -1: not counted, the sequence vote off).
    agree: int = -1
    disagree: int = -1
    #: Index in ``candidates`` of the answer chosen by its confidence
    #: (:attr:`LoopParams.answer` ``"confidence"``); -1: the best-scoring candidate.
    chosen: int = -1

    @property
    def best(self) -> LoopCandidate | None:
        """The chosen candidate (:attr:`chosen`), else the best-scoring one (ties: the earlier
        in the shortlist), or None."""
        if not self.candidates:
            return None
        if 0 <= self.chosen < len(self.candidates):
            return self.candidates[self.chosen]
        return max(self.candidates, key=lambda c: c.score)

    @property
    def answer(self) -> LoopCandidate | None:
        """The best candidate when it is distinctive, else None (what is reported)."""
        return self.best if self.distinct else None

    @property
    def confidence(self) -> float:
        """What the threshold is swept on: the answer's score times ``(agree + 1) / (agree +
        disagree + 2)``, Laplace's rule of succession for the chance that a neighbour agrees
        (:attr:`LoopParams.sequence`); the score itself when the votes were not counted; -inf
        without an answer."""
        a = self.answer
        if a is None:
            return -math.inf
        return _confidence(a.score, self.agree, self.disagree)


def travel_distances(scans: Sequence[Scan], *, source: str = "auto") -> NDArray[np.float64]:
    """Cumulative path length (m) at each scan, from the odometry or the true poses.

    ``source="auto"`` uses the odometry when every scan has it (what the robot knows), else the
    true poses; ``"odometry"`` or ``"true"`` force one. Raises ScanError when it is missing.

    >>> s = [Scan.from_fov([1.0], odometry=Pose2D(x, 0.0, 0.0)) for x in (0.0, 1.0, 3.0)]
    >>> travel_distances(s).tolist()
    [0.0, 1.0, 3.0]
    """
    if source not in ("auto", "odometry", "true"):
        raise ValueError(f"source must be 'auto', 'odometry' or 'true', got {source!r}")
    if source == "auto":
        source = "odometry" if all(s.odometry is not None for s in scans) else "true"
    attr = "odometry" if source == "odometry" else "true_pose"
    poses = [getattr(s, attr) for s in scans]
    if any(p is None for p in poses):
        missing = sum(p is None for p in poses)
        raise ScanError(f"travel distances need odometry on every scan, or else a true pose on "
                        f"every scan ({missing} of {len(poses)} scans have no {attr}"
                        + (", and some have no odometry" if attr == "true_pose" else "")
                        + "): a log recorded without odometry has no path to measure")
    if not poses:
        return np.zeros(0)
    xy = np.array([[p.x, p.y] for p in poses])
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])


def _database_mask(travel: NDArray[np.float64], q: int, min_travel: float) -> NDArray[np.bool_]:
    allowed = travel <= travel[q] - min_travel
    allowed[q:] = False
    return allowed


def loop_ground_truth(scans: Sequence[Scan], travel: NDArray[np.float64],
                      params: LoopParams) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """Per query: whether a loop exists, and the distance to the nearest database scan.

    Returns ``(exists, nearest)``: ``exists[q]`` when a database scan lies within
    ``loop_distance`` and ``loop_angle`` of scan ``q`` (true poses); ``nearest[q]`` the distance
    (m) to the nearest database scan facing within ``loop_angle`` (inf when none). O(n^2).
    """
    if any(s.true_pose is None for s in scans):
        raise ScanError("the loop-closure ground truth needs a true_pose on every scan")
    xy = np.array([[s.true_pose.x, s.true_pose.y] for s in scans]).reshape(-1, 2)
    th = np.array([s.true_pose.theta for s in scans])
    n = len(scans)
    exists = np.zeros(n, dtype=bool)
    nearest = np.full(n, np.inf)
    for q in range(n):
        allowed = _database_mask(travel, q, params.min_travel)
        if not allowed.any():
            continue
        d = np.hypot(*(xy[allowed] - xy[q]).T)
        dh = np.abs((th[allowed] - th[q] + np.pi) % (2 * np.pi) - np.pi)
        facing = dh <= params.loop_angle
        if facing.any():
            nearest[q] = float(d[facing].min())
        exists[q] = bool(np.any(facing & (d <= params.loop_distance)))
    return exists, nearest


# --- the query's recent path ---------------------------------------------------------------
#: Readings of the path thinned to at most this many (the fit is a mean).
_PATH_READINGS = 1500
#: Width (m) of the fit's likelihood field, as :meth:`mcsmatch.localisation.GlobalMap.fits`.
_PATH_SIGMA = 0.1


def path_readings(points: Sequence[NDArray[np.float64]], odometry: Sequence[Pose2D | None],
                  q: int, metres: float, *, max_scans: int = 20) -> NDArray[np.float64]:
    """The readings of the scans before ``q`` within ``metres`` of odometry path, in q's frame.

    ``points[k]`` are scan ``k``'s valid endpoints in its own frame (m); walks back from ``q``
    (at most ``max_scans`` scans) and stops at a scan without odometry. Returns shape (m, 2),
    thinned to at most 1,500 readings; empty when ``q`` has no odometry or ``metres`` is 0.
    O(scans walked back + readings).
    """
    parts = [T.apply(points[k]) for k, T in recent_poses(odometry, q, metres,
                                                          max_poses=max_scans)]
    if not parts:
        return np.empty((0, 2))
    pts = np.concatenate(parts)
    return pts[::max(1, math.ceil(pts.shape[0] / _PATH_READINGS))]


def path_fit(readings: NDArray[np.float64], neighbourhood, T_ref_query: Pose2D) -> float:
    """How well the query's path readings fit the database around the candidate's scan.

    Parameters
    ----------
    readings : ndarray, shape (m, 2)
        The path's readings in the query frame (:func:`path_readings`).
    neighbourhood : scipy.spatial.cKDTree
        The readings of the database scans around the candidate's scan ``ref``, in ref's frame.
    T_ref_query : Pose2D
        The candidate pose.

    Returns
    -------
    float
        The mean over the readings of ``exp(-d^2 / 2 sigma^2)`` (sigma 0.1 m, 0 beyond 4
        sigma), ``d`` the distance to the nearest neighbourhood reading: the localiser's map fit
        (:meth:`mcsmatch.localisation.GlobalMap.fits`). NaN with fewer than 10 readings.
        O(m log n).
    """
    from .localisation import likelihood_fit

    if readings.shape[0] < 10:
        return float("nan")
    d, _ = neighbourhood.query(T_ref_query.apply(readings), distance_upper_bound=4 * _PATH_SIGMA)
    return float(np.mean(likelihood_fit(d, _PATH_SIGMA)))


def refine_on_tree(tree, points: NDArray[np.float64], T_ref_query: Pose2D, *,
                   iterations: int = 8, sigma: float = _PATH_SIGMA) -> Pose2D:
    """The localiser's ICP (:func:`mcsmatch.localisation.icp_refine`) of a query's readings
    against a ``scipy.spatial.cKDTree`` of readings in the ref frame instead of the map's
    raster. ``points`` shape (n, 2), m, in the query frame; returns the refined ``T_ref_query``
    (the given one when ``tree`` is None or nothing improves it). O(iterations n log m).
    """
    from .localisation import icp_refine

    if tree is None or points.shape[0] < 3:
        return T_ref_query
    return icp_refine(lambda q: tree.query(q, distance_upper_bound=0.3 + 4 * sigma), tree.data,
                      points, T_ref_query, iterations=iterations, sigma=sigma)[0]


class _TreeCache(dict):
    """The worker's cache of neighbourhood trees (:func:`_neighbourhood`), kept in the context.

    It pickles as an empty cache: a dask worker may be serialising the context for a peer while
    its own task fills the cache, and a plain dict growing inside it failed the run ("dictionary
    changed size during iteration", Intel ``--jobs 2`` at load 6); the context's keys are fixed
    when it is built, so nothing else in it changes size.
    """

    __slots__ = ()

    def __reduce__(self):
        return (_TreeCache, ())


def _neighbourhood(context: dict[str, Any], r: int, last: int):
    """KD-tree of the readings of database scans ``k <= last`` within ``path_neighbourhood``
    of travel of ``r``, in ``r``'s frame (odometry); cached (O(n log n) once per ref scan)."""
    from scipy.spatial import cKDTree

    params, travel = context["params"], context["travel"]
    # scans beyond the neighbourhood's far end do not change it: one tree for every query
    last = min(last, int(np.searchsorted(travel, travel[r] + params.path_neighbourhood,
                                         side="right")) - 1)
    cache = context.get("_trees")
    if cache is None:     # a context built without find_loops (tests, scripts): cache nothing
        cache = _TreeCache()
    key = (r, last)
    if key not in cache:
        odometry, images = context["odometry"], context["images"]
        T_r = odometry[r]
        near = np.flatnonzero(np.abs(travel[:last + 1] - travel[r]) <= params.path_neighbourhood)
        pts = [(T_r.inv() @ odometry[k]).apply(images[k].points) for k in near.tolist()
               if odometry[k] is not None]
        if len(cache) > 256:
            cache.clear()
        cache[key] = cKDTree(np.concatenate(pts)) if pts else None
    return cache[key]


def _path_gate(context: dict[str, Any], q: int, allowed: NDArray[np.bool_],
               cands: list[LoopCandidate]) -> tuple[list[LoopCandidate], int]:
    """Drop the best candidates whose path does not fit until one does (or none is left).

    Candidates are judged best score first; the first that fits, and every candidate below it,
    stay (those below are not judged: they cannot be the answer). Returns the kept candidates
    and how many were dropped.
    """
    params = context["params"]
    odometry = context["odometry"]
    if not cands or params.path <= 0 or odometry[q] is None:
        return cands, 0
    readings = path_readings([im.points for im in context["images"]], odometry, q, params.path)
    if readings.shape[0] < 10:
        return cands, 0
    last = int(np.flatnonzero(allowed)[-1])
    order = sorted(range(len(cands)), key=lambda i: -cands[i].score)
    dropped = set()
    for i in order:
        c = cands[i]
        if not math.isnan(c.path_fit):     # judged in an earlier pass
            f = c.path_fit
        else:
            tree = None if odometry[c.ref] is None else _neighbourhood(context, c.ref, last)
            if tree is None:    # nothing to fit the path to: the candidate stands as it is
                break
            f = path_fit(readings, tree, c.T_ref_query)
            cands[i] = replace(c, path_fit=f)
        if math.isnan(f) or f >= params.path_min_fit:
            break
        dropped.add(i)
    return [c for i, c in enumerate(cands) if i not in dropped], len(dropped)


def heading_gate(cands: Sequence[LoopCandidate], odometry: Sequence[Pose2D | None], q: int,
                 tolerance: float) -> tuple[list[LoopCandidate], int]:
    """Drop the candidates of query ``q`` whose heading the odometry contradicts.

    A candidate ``(ref, T_ref_q)`` is kept when ``|wrap(T_ref_q.theta - (odo_ref^-1 @
    odo_q).theta)| <= tolerance`` (rad), or when ``q`` or ``ref`` has no odometry (nothing to
    test), or when ``tolerance`` is 0 (the test off; :attr:`LoopParams.heading_check`).

    Parameters
    ----------
    cands : sequence of LoopCandidate
        The query's candidates (``query == q``).
    odometry : sequence of Pose2D or None
        Every scan's odometry pose, in scan order.
    q : int
        The query.
    tolerance : float
        Radians, in ``[0, pi]``.

    Returns
    -------
    (list of LoopCandidate, int)
        The kept candidates, in order, and how many were dropped. O(candidates).

    Examples
    --------
    The odometry says the robot turned round between the two scans; a candidate that does not
    turn is dropped, one that does is kept:

    >>> odo = [Pose2D(0.0, 0.0, 0.0), Pose2D(0.5, 0.0, math.pi)]
    >>> same = LoopCandidate(1, 0, Pose2D(0.5, 0.0, 0.02), 1.3, 0.9, 8, 300, 2, 1.0)
    >>> turned = replace(same, T_ref_query=Pose2D(0.4, 0.1, 3.1))
    >>> kept, dropped = heading_gate([same, turned], odo, 1, 1.0)
    >>> [round(c.T_ref_query.theta, 2) for c in kept], dropped
    ([3.1], 1)
    >>> len(heading_gate([same, turned], [None, odo[1]], 1, 1.0)[0])   # no odometry: no test
    2
    """
    if tolerance <= 0 or odometry[q] is None:
        return list(cands), 0
    kept = []
    for c in cands:
        o = odometry[c.ref]
        if o is not None:
            d = c.T_ref_query.theta - (o.inv() @ odometry[q]).theta
            if abs(wrap_angle(d)) > tolerance:
                continue
        kept.append(c)
    return kept, len(cands) - len(kept)


# --- retrieval by descriptor votes -----------------------------------------------------------
class _Anchors:
    """Some anchors of the run, as the ``single`` matcher's descriptor look-up wants a ref:
    ``trees`` (kind -> cKDTree of their scaled descriptors, their anchor ids) and ``shape``
    (every anchor's, indexed by id). Trees are built on first use."""

    def __init__(self, kinds: NDArray[np.int64], shape: NDArray[np.float64],
                 scaled: NDArray[np.float64], ids: NDArray[np.int64]) -> None:
        self.kinds, self.shape, self.scaled, self.ids = kinds, shape, scaled, ids
        self._trees: dict[int, Any] | None = None

    @property
    def trees(self) -> dict[int, Any]:
        if self._trees is None:
            from scipy.spatial import cKDTree

            self._trees = {}
            k = self.kinds[self.ids]
            for kind in np.unique(k).tolist():
                sel = self.ids[k == kind]
                self._trees[kind] = (cKDTree(self.scaled[sel]), sel)
        return self._trees


class AnchorVotes:
    """Descriptor votes of a query's anchors for the scans of a prefix of the run.

    The retrieval of :meth:`mcsmatch.localisation.GlobalMap.shortlist`, restricted to a
    loop-closure database: each anchor of the query (an oriented feature, a point pair, a
    line-point or line-line anchor of :mod:`mcsmatch.matching.single`) finds its ``k`` nearest
    database anchors of the same kind (``k`` as the ``single`` matcher's own look-up: ``max(4,
    ceil(2 max_hypotheses / A_q))`` for ``A_q`` query anchors), keeps those whose shape agrees,
    and each votes ``1 / (1 + d)`` for its scan, ``d`` the scaled descriptor distance. Every
    scan is a place of its own (its anchors in its own frame: no pair spans two scans).

    The database of query ``q`` is a prefix ``0 .. m - 1`` of the run (the scans at least
    ``min_travel`` before it), so the anchors are held in a Fenwick tree of blocks: block ``i``
    (1-based) holds the anchors of the scans ``i - lowbit(i) .. i - 1``, and a prefix is the
    union of at most ``log2(m) + 1`` blocks. The ``k`` nearest of a union are among the
    blocks' ``k`` nearest, so these are gathered first and the look-up runs on them: the votes
    are exactly those of one index over the prefix (``tests/test_loops.py`` checks them
    against the global map's shortlist), whatever the split of the queries among workers.

    Parameters
    ----------
    features : sequence of FeatureSet
        The run's features, in scan order (oriented features make more anchors; without them
        the pairs and line anchors vote).
    params : SingleParams, optional
        Descriptor scales and shape tolerances (the ``single`` matcher's defaults).

    Notes
    -----
    Build O(n A) for n scans of A anchors, plus the blocks' KD-trees on first use (O(n A log n
    log(n A)) for all of them); a query O(A_q k log n log(n A)).
    """

    def __init__(self, features: Sequence[Any], params=None) -> None:
        from .matching.single import SingleParams, _index

        self.params = params or SingleParams()
        self._features = list(features)
        idx = [_index(f, self.params) for f in self._features]
        counts = np.array([ix.kinds.size for ix in idx], dtype=np.int64)
        self._offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self._kinds = np.concatenate([ix.kinds for ix in idx] + [np.zeros(0, np.int64)])
        self._shape = np.concatenate([ix.shape for ix in idx] + [np.zeros(0)])
        self._scaled = np.concatenate([ix.scaled for ix in idx] + [np.zeros((0, 3))])
        self._scan_of = np.repeat(np.arange(len(idx), dtype=np.int64), counts)
        self._blocks: dict[int, _Anchors] = {}

    def __len__(self) -> int:
        return len(self._features)

    def __reduce__(self):  # a worker rebuilds the anchors and its own blocks (a cache)
        return (AnchorVotes, (self._features, self.params))

    def anchors(self, scan: int) -> int:
        """How many anchors scan ``scan`` has."""
        return int(self._offsets[scan + 1] - self._offsets[scan])

    def _anchors(self, ids: NDArray[np.int64]) -> _Anchors:
        return _Anchors(self._kinds, self._shape, self._scaled, ids)

    def _block(self, i: int) -> _Anchors:
        b = self._blocks.get(i)
        if b is None:
            lo, hi = self._offsets[i - (i & -i)], self._offsets[i]
            b = self._blocks[i] = self._anchors(np.arange(lo, hi, dtype=np.int64))
        return b

    def votes(self, query, m: int) -> NDArray[np.float64]:
        """The votes of ``query``'s anchors (a FeatureSet) for each scan ``0 .. m - 1``:
        shape (m,), 0 for a scan nobody votes for."""
        from .matching.single import _candidates_by_descriptor, _index

        m = max(0, min(int(m), len(self)))
        out = np.zeros(m)
        qi = _index(query, self.params)
        if m == 0 or qi.kinds.size == 0:
            return out
        k = max(4, int(math.ceil(2.0 * self.params.max_hypotheses / qi.kinds.size)))
        pool = []
        i = m
        while i > 0:
            trees = self._block(i).trees
            for kind, qsel in qi.selections.items():
                if kind in trees:
                    tree, sel = trees[kind]
                    _, j = tree.query(qi.scaled[qsel], k=min(k, sel.size))
                    pool.append(sel[np.asarray(j).ravel()])
            i -= i & -i
        if not pool:
            return out
        ra, _, dist = _candidates_by_descriptor(self._anchors(np.unique(np.concatenate(pool))),
                                                qi, self.params)
        np.add.at(out, self._scan_of[ra], 1.0 / (1.0 + dist))
        return out

    def shortlist(self, query, m: int, k: int) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """The up-to-``k`` scans of ``0 .. m - 1`` with the most votes (best first, ties: the
        earlier scan; scans without a vote are left out), and their votes."""
        v = self.votes(query, m)
        order = np.argsort(-v, kind="stable")
        order = order[v[order] > 0][:k]
        return order.astype(np.int64), v[order]


# --- the work, in chunks of queries (runs in workers) ------------------------------------------
#: ``max_nfa`` of a matcher whose chance test refuses nothing (:attr:`LoopParams.chance_test`
#: False) but still computes each match's NFA (:attr:`LoopCandidate.nfa`).
_NO_REFUSAL = float(np.finfo(np.float64).max)

#: Matchers that use the oriented features (:mod:`mcsmatch.oriented`); the others ignore them.
_ORIENTED_MATCHERS = frozenset({"single"})


def _prepare_chunk(context: dict[str, Any], indices: list[int]) -> list[tuple]:
    """Features (with the oriented ones when ``context["oriented"]``), range image and
    signature of each scan in ``indices``."""
    from .extraction import extract_features
    from .scoring import RangeImage
    from .signature import scan_signature

    scans = context["scans"]
    oriented = bool(context.get("oriented", False))
    out = []
    for i in indices:
        f = extract_features(scans[i], oriented=oriented)
        out.append((f, RangeImage(scans[i]), scan_signature(scans[i], f)))
    return out


def _query_chunk(context: dict[str, Any], queries: list) -> list[QueryOutcome]:
    """Shortlist, match and score each query of the chunk against its database.

    A chunk item is a query index (shortlist from the signatures) or ``(query, refs)`` (match
    exactly these refs: the propagation pass).
    """
    from .matching import get_matcher
    from .scoring import score_alignment
    from .signature import SignatureIndex

    params: LoopParams = context["params"]
    features, images = context["features"], context["images"]
    travel = context["travel"]
    index = SignatureIndex(context["signatures"])
    matcher = get_matcher(context["matcher"], **context["matcher_params"])
    out = []
    for item in queries:
        t0 = time.perf_counter()
        q, refs = (item, None) if isinstance(item, (int, np.integer)) else item
        allowed = _database_mask(travel, q, params.min_travel)
        shortlist: tuple[int, ...] = ()
        cands = []
        if refs is not None:
            shortlist = tuple(int(r) for r in refs if allowed[r])
        elif allowed.any():
            shortlist = loop_shortlist(index, q, allowed, params, votes=context.get("votes"),
                                       query=features[q])
        if shortlist:
            for r in shortlist:
                m = matcher.match(features[r], features[q])
                if not m or m.T_ref_query is None:
                    continue
                s = score_alignment(images[r], images[q], m.T_ref_query)
                cands.append(LoopCandidate(q, r, m.T_ref_query, s.score, s.overlap,
                                           m.n_matched, s.hits, s.conflicts, m.match_ms,
                                           nfa=float(getattr(m, "nfa", math.nan))))
        cands, turned = heading_gate(cands, context["odometry"], q, params.heading_check)
        cands, rejected = _path_gate(context, q, allowed, cands)
        out.append(QueryOutcome(q, shortlist, tuple(cands),
                                1000.0 * (time.perf_counter() - t0), path_rejected=rejected,
                                heading_rejected=turned))
    return out


def loop_shortlist(index, q: int, allowed: NDArray[np.bool_], params: LoopParams, *,
                   votes: AnchorVotes | None = None, query=None) -> tuple[int, ...]:
    """The database scans matched for query ``q`` (pipeline step 2), best first.

    ``index`` is the run's :class:`~mcsmatch.signature.SignatureIndex` (row ``q`` is the
    query's signature), ``allowed`` the database (:func:`_database_mask`). The ``shortlist``
    nearest signatures; with :attr:`LoopParams.rerank`, the ``rerank`` nearest ordered by the
    descriptor votes of ``query`` (its FeatureSet) per anchor of each scan (``votes``, an
    :class:`AnchorVotes` over the run; ties keep the signature order), cut at ``shortlist``.
    O(k log n), plus a vote query when re-ranking.
    """
    if not allowed.any():
        return ()
    idx, _ = index.query(index.signatures[q], max(params.shortlist, params.rerank),
                         allowed=allowed)
    if params.rerank and idx.size:
        if votes is None or query is None:
            raise ValueError("LoopParams.rerank needs the run's AnchorVotes and the query's "
                             "features")
        v = votes.votes(query, int(np.flatnonzero(allowed)[-1]) + 1)[idx]
        per_anchor = v / np.maximum([votes.anchors(int(r)) for r in idx], 1)
        idx = idx[np.argsort(-per_anchor, kind="stable")]
    return tuple(int(i) for i in idx[:params.shortlist])


def _propagation(outcomes: list[QueryOutcome], travel: NDArray[np.float64],
                 params: LoopParams) -> dict[int, list[int]]:
    """Extra refs per query from the loops its neighbours in the run found (pass 2)."""
    n = len(outcomes)
    seeds = {}
    for o in outcomes:
        b = o.best
        if b is not None and b.score >= params.seed_score:
            seeds[o.query] = b
    extra: dict[int, list[int]] = {}
    w = params.propagate
    for q in range(n):
        allowed = _database_mask(travel, q, params.min_travel)
        if not allowed.any():
            continue
        have = set(outcomes[q].shortlist)
        scored: dict[int, float] = {}
        for dq in range(-w, w + 1):
            b = seeds.get(q + dq)
            if dq == 0 or b is None:
                continue
            for sign in (1, -1):
                centre = b.ref + sign * dq
                for d in (-1, 0, 1):
                    r = centre + d
                    if 0 <= r < n and allowed[r] and r not in have:
                        scored[r] = max(scored.get(r, -math.inf), b.score)
        if scored:
            ranked = sorted(scored, key=lambda r: (-scored[r], r))[:params.max_propagated]
            extra[q] = sorted(ranked)
    return extra


def _second_stage(outcomes: list[QueryOutcome], signatures: NDArray[np.float64],
                  travel: NDArray[np.float64], params: LoopParams) -> list[tuple[int, list[int]]]:
    """The refs of the second stage (:attr:`LoopParams.shortlist_more`): for each query whose
    best candidate scores below ``more_below`` (or has none), its signature neighbours at ranks
    ``shortlist`` .. ``shortlist + shortlist_more`` not matched yet. Returns ``(query, refs)``
    items for :func:`_query_chunk`. O(weak queries x (k + m) log n)."""
    from .signature import SignatureIndex

    items: list[tuple[int, list[int]]] = []
    if params.shortlist_more <= 0:
        return items
    index = SignatureIndex(signatures)
    for o in outcomes:
        b = o.best
        if b is not None and b.score >= params.more_below:
            continue
        allowed = _database_mask(travel, o.query, params.min_travel)
        if int(allowed.sum()) <= params.shortlist:
            continue
        idx, _ = index.query(signatures[o.query], params.shortlist + params.shortlist_more,
                             allowed=allowed)
        have = set(o.shortlist)
        refs = [int(r) for r in idx[params.shortlist:] if int(r) not in have]
        if refs:
            items.append((o.query, refs))
    return items


def _merge(outcomes: list[QueryOutcome], more: Sequence[QueryOutcome]) -> None:
    """Add the shortlists and candidates of a later pass to the outcomes (in place)."""
    for o in more:
        base = outcomes[o.query]
        outcomes[o.query] = QueryOutcome(base.query, base.shortlist + o.shortlist,
                                         base.candidates + o.candidates,
                                         base.query_ms + o.query_ms,
                                         path_rejected=base.path_rejected + o.path_rejected,
                                         heading_rejected=base.heading_rejected
                                         + o.heading_rejected)


def _pool_candidates(outcomes: list[QueryOutcome], odometry: Sequence[Pose2D | None],
                     travel: NDArray[np.float64], params: LoopParams
                     ) -> dict[int, list[tuple[int, Pose2D, int, float]]]:
    """Candidates lent to each query by the answers along its recent path (pass 3).

    For query ``q``, every earlier query ``q'`` within :attr:`LoopParams.pool` metres of
    travel whose best candidate ``(ref, T_ref_q')`` scores ``s' >= pool_min_score`` lends
    ``(ref, T_ref_q' @ odo_q'^-1 @ odo_q, q', s')``; the nearest lender of a ref and pose comes
    first, and a lent pose within the correctness tolerance of one ``q`` has for the same
    ref is left out. With :attr:`LoopParams.pool_direction` ``"both"`` the queries within
    ``pool`` metres after ``q`` lend too (after the earlier ones, nearest first), when the lent
    scan lies in ``q``'s database. Lenders lend their own matched answers (the outcomes before
    this pass). O(queries x lenders).
    """
    lent: dict[int, list[tuple[int, Pose2D, int, float]]] = {}
    if params.pool <= 0:
        return lent
    best = [o.best for o in outcomes]
    for q in range(len(outcomes)):
        if odometry[q] is None:
            continue
        have = [(c.ref, c.T_ref_query) for c in outcomes[q].candidates]
        mine: list[tuple[int, Pose2D, int, float]] = []
        later = range(q + 1, len(outcomes)) if params.pool_direction == "both" else ()
        for lenders in (range(q - 1, -1, -1), later):
            for q2 in lenders:
                if abs(travel[q] - travel[q2]) > params.pool or odometry[q2] is None:
                    break
                b = best[q2]
                if b is None or b.score < params.pool_min_score:
                    continue
                if q2 > q and not travel[b.ref] <= travel[q] - params.min_travel:
                    continue        # a later query's database reaches further than q's
                T = b.T_ref_query @ (odometry[q2].inv() @ odometry[q])
                if any(r == b.ref and _same_pose(T, U, params) for r, U in have):
                    continue
                have.append((b.ref, T))
                mine.append((b.ref, T, q2, b.score))
        if mine:
            lent[q] = mine
    return lent


def _same_pose(a: Pose2D, b: Pose2D, params: LoopParams) -> bool:
    e = a.inv() @ b
    return e.distance <= params.correct_distance and abs(e.theta) <= params.correct_angle


def _nearest_view(context: dict[str, Any], allowed: NDArray[np.bool_], r: int,
                  T_ref_q: Pose2D) -> tuple[int, Pose2D]:
    """The database scan ``k`` within ``path_neighbourhood`` of travel of ``r`` whose pose
    (odometry, in r's frame) is nearest the query pose ``T_ref_q`` (distance + 0.5 m/rad of
    heading), and the query pose in its frame; ``(r, T_ref_q)`` when none is nearer.
    O(database scans)."""
    params, travel, odometry = context["params"], context["travel"], context["odometry"]
    near = np.flatnonzero(allowed & (np.abs(travel - travel[r]) <= params.path_neighbourhood))
    best, best_T = r, T_ref_q
    best_cost = math.hypot(T_ref_q.x, T_ref_q.y) + 0.5 * abs(T_ref_q.theta)
    for k in near.tolist():
        if odometry[k] is None or k == r:
            continue
        T_k_q = (odometry[k].inv() @ odometry[r]) @ T_ref_q
        cost = math.hypot(T_k_q.x, T_k_q.y) + 0.5 * abs(T_k_q.theta)
        if cost < best_cost:
            best, best_cost, best_T = k, cost, T_k_q
    return best, best_T


def _pooled_chunk(context: dict[str, Any], items: list
                  ) -> list[tuple[int, tuple, int, int, float]]:
    """Score the lent candidates of each query, judge them with its own by the path test.

    An item is ``(q, own candidates, [(ref, T_ref_q, lender, lender's score), ...])``;
    returns per item ``(q, kept candidates, dropped by the path test, dropped by the heading
    test, ms)`` (:func:`heading_gate` judges the lent candidates only). A lent
    candidate's score is its sensor-model score with ``q``'s scan against the ref scan or
    against the database scan nearest the lent pose (:func:`_nearest_view`), whichever is
    higher, but never more than its lender's: an answer lent along the path is no more certain
    than the answer that lent it.

    Why the nearest view: the ref was matched by the lender, up to :attr:`LoopParams.pool`
    metres before ``q``, and often sees little of what ``q`` sees (Intel's correct lent answers
    scored a median 0.76 against 1.31 for matched ones). Measured offline on the candidates of
    the README's runs (MCS, recall at precision 0.99): intel 0.649 -> 0.673, seattle 0.769 ->
    0.846, aces, csail, freiburg-101, belgioioso unchanged. The best of the three nearest views
    (intel 0.721, seattle 0.885) took CSAIL to 0 (a wrong lent pose found a view it explains)
    and was not kept; a matched candidate keeps its ref's score (the best of several views
    for every candidate lost all recall at 0.99 on four of six logs, docs/results.md).
    """
    from .scoring import score_alignment

    params: LoopParams = context["params"]
    images, odometry = context["images"], context["odometry"]
    out = []
    for q, own, lent in items:
        t0 = time.perf_counter()
        allowed = _database_mask(context["travel"], q, params.min_travel)
        last = int(np.flatnonzero(allowed)[-1])
        cands = []
        for r, T, lender, lender_score in lent:
            s = None
            if odometry[r] is not None:
                T = refine_on_tree(_neighbourhood(context, r, last), images[q].points, T)
                k, T_k_q = _nearest_view(context, allowed, r, T)
                if k != r:
                    s = score_alignment(images[k], images[q], T_k_q)
            s_ref = score_alignment(images[r], images[q], T)
            if s is None or s_ref.score >= s.score:
                s = s_ref
            cands.append(LoopCandidate(q, r, T, min(s.score, lender_score), s.overlap, 0,
                                       s.hits, s.conflicts, 0.0, pooled_from=lender))
        cands, turned = heading_gate(cands, odometry, q, params.heading_check)
        kept, rejected = _path_gate(context, q, allowed, list(own) + cands)
        out.append((q, tuple(kept), rejected, turned, 1000.0 * (time.perf_counter() - t0)))
    return out


def sequence_support(outcomes: Sequence[QueryOutcome], odometry: Sequence[Pose2D | None],
                     travel: NDArray[np.float64], params: LoopParams) -> list[QueryOutcome]:
    """Each outcome with the votes of its neighbouring queries on its best candidate.

    For query ``q`` with best candidate ``(ref, T_ref_q)`` and every other query ``q'`` within
    :attr:`LoopParams.sequence` metres of travel (either side), the composed pose ``T_ref_q'
    = T_ref_q @ odo_q^-1 @ odo_q'`` is compared with each candidate ``(ref', T_ref'_q')`` of
    ``q'`` whose scan lies within ``path_neighbourhood`` of travel of ``ref``, placed in ref's
    frame by the database odometry (``odo_ref^-1 @ odo_ref' @ T_ref'_q'``): ``q'`` agrees when
    one lies within ``sequence_distance`` and ``sequence_angle``, disagrees when it has such
    candidates but none agrees, and abstains otherwise (no candidates there, no odometry).
    Candidates of ``q'`` lent by ``q``, and those on ``ref`` when ``q'`` lent ``q`` its answer,
    do not vote. Returns the outcomes with :attr:`QueryOutcome.agree` and ``disagree`` set
    (-1, not counted, for a query without an answer or without odometry on it or on its
    answer's scan; unchanged when ``sequence`` is 0). O(queries x neighbours x candidates).
    """
    if params.sequence <= 0:
        return list(outcomes)
    table = _VoteTable(outcomes, odometry, travel)
    out = []
    for q, o in enumerate(outcomes):
        b = o.best
        if b is None or odometry[q] is None or odometry[b.ref] is None:
            out.append(replace(o, agree=-1, disagree=-1))   # nothing to compose: not counted
            continue
        agree, disagree = _votes(outcomes, odometry, travel, params, q, b, table)
        if params.answer == "confidence" and len(o.candidates) > 1:
            best_i = o.candidates.index(b)
            best_key = (_confidence(b.score, agree, disagree), b.score)
            for i, c in enumerate(o.candidates):
                if c is b or odometry[c.ref] is None:
                    continue
                a, d = _votes(outcomes, odometry, travel, params, q, c, table)
                key = (_confidence(c.score, a, d), c.score)
                if key > best_key:
                    best_i, best_key, agree, disagree = i, key, a, d
            out.append(replace(o, agree=agree, disagree=disagree, chosen=best_i))
            continue
        out.append(replace(o, agree=agree, disagree=disagree))
    return out


def origin(c: LoopCandidate) -> int:
    """The query whose own scan was matched to give candidate ``c``: its lender when it was lent
    (:attr:`LoopCandidate.pooled_from`), else its query. Lenders lend their own matches only
    (:func:`_pool_candidates`), so one step back is the origin.

    >>> c = LoopCandidate(7, 2, Pose2D(0.0, 0.0, 0.0), 1.0, 1.0, 5, 10, 0, 1.0)
    >>> origin(c), origin(replace(c, pooled_from=5))
    (7, 5)
    """
    return c.pooled_from if c.pooled_from >= 0 else c.query


def _confidence(score: float, agree: int, disagree: int) -> float:
    """``score * (agree + 1) / (agree + disagree + 2)``; the score itself when not counted."""
    if agree < 0:
        return score
    return score * (agree + 1) / (agree + disagree + 2)


class _VoteTable:
    """Every query's candidates as plain tuples, for :func:`_votes` (built once per run,
    O(candidates)).

    ``rows[q2]`` holds, per candidate of query ``q2``, ``(x, y, theta, ref, pooled_from,
    origin, ref's travel)``: ``(x, y, theta)`` is the candidate's query pose in the database
    odometry's frame, ``odo_ref @ T_ref_q2``; candidates whose ref has no odometry are left
    out (they cannot vote). A vote then costs a few float operations per candidate instead of
    three pose compositions.
    """

    def __init__(self, outcomes: Sequence[QueryOutcome],
                 odometry: Sequence[Pose2D | None], travel: NDArray[np.float64]) -> None:
        self.rows: list[list[tuple]] = []
        for o in outcomes:
            row = []
            for c in o.candidates:
                if odometry[c.ref] is None:
                    continue
                w = odometry[c.ref] @ c.T_ref_query
                row.append((w.x, w.y, w.theta, c.ref, c.pooled_from, origin(c),
                            float(travel[c.ref])))
            self.rows.append(row)


def _votes(outcomes: Sequence[QueryOutcome], odometry: Sequence[Pose2D | None],
           travel: NDArray[np.float64], params: LoopParams, q: int,
           b: LoopCandidate, table: _VoteTable | None = None) -> tuple[int, int]:
    """The votes ``(agree, disagree)`` of the queries within ``params.sequence`` of ``q`` on its
    candidate ``b`` (:func:`sequence_support`); ``q`` and ``b.ref`` have odometry. Counted per
    neighbouring query, or per origin of evidence (:attr:`LoopParams.votes`).

    Neighbour ``q2``'s candidate ``c`` agrees when ``P^-1 @ (odo_c.ref @ T_c)`` lies within
    ``sequence_distance`` and ``sequence_angle``, ``P = odo_b.ref @ T_b @ odo_q^-1 @ odo_q2``
    the answer's prediction of ``q2`` in the database odometry's frame: the same as bringing
    ``c`` into ``b.ref``'s frame and comparing it with ``T_b @ odo_q^-1 @ odo_q2`` there (the
    votes are those of that formulation on the real logs' candidates; ``table``,
    :class:`_VoteTable`, is built here when not given). O(neighbours x their candidates).
    """
    if table is None:
        table = _VoteTable(outcomes, odometry, travel)
    n = len(outcomes)
    per_origin = params.votes == "origin"
    own = origin(b)
    base = odometry[b.ref] @ b.T_ref_query @ odometry[q].inv()
    t_ref = float(travel[b.ref])
    near, max_d, max_a = params.path_neighbourhood, params.sequence_distance, params.sequence_angle
    two_pi = 2 * math.pi
    agree = disagree = 0
    agreeing: set[int] = set()
    disagreeing: set[int] = set()
    for step in (-1, 1):
        q2 = q + step
        while 0 <= q2 < n and abs(travel[q2] - travel[q]) <= params.sequence:
            row = table.rows[q2]
            if odometry[q2] is not None and row:
                P = base @ odometry[q2]
                cos, sin = math.cos(P.theta), math.sin(P.theta)
                voted = hit = False
                for x, y, th, ref, pooled, org, t in row:
                    if (pooled == q or (b.pooled_from == q2 and ref == b.ref)
                            or abs(t - t_ref) > near or (per_origin and org == own)):
                        continue
                    voted = True
                    dx, dy = x - P.x, y - P.y
                    ok = (math.hypot(cos * dx + sin * dy, cos * dy - sin * dx) <= max_d
                          and abs((th - P.theta + math.pi) % two_pi - math.pi) <= max_a)
                    if per_origin:
                        (agreeing if ok else disagreeing).add(org)
                    elif ok:
                        hit = True
                        break
                agree += hit
                disagree += voted and not hit
            q2 += step
    if per_origin:
        return len(agreeing), len(disagreeing - agreeing)
    return agree, disagree


# --- the result ------------------------------------------------------------------------------
@dataclass(eq=False)
class LoopResult:
    """Every query's outcome, with the ground truth when the scans carry true poses.

    Attributes
    ----------
    matcher, log : str
    outcomes : list of QueryOutcome
        One per scan, in scan order.
    params : LoopParams
    exists : ndarray of bool or None
        Whether a loop exists per query (None without ground truth).
    nearest : ndarray of float or None
        Distance to the nearest database scan facing within ``loop_angle`` (m).
    correct : ndarray of bool or None
        Whether the query's best candidate is correct (False when it has none).
    wall_s : float
        Wall-clock time of the whole run (preparation and cluster start included).
    true_poses : list of Pose2D or None
    travel : ndarray of float or None
        Travel distance (m) at each scan.
    scan_ids : ndarray of int or None
        The log's index of each scan (:attr:`mcsmatch.scan.Scan.index`): the vertex ids of the
        g2o and CSV exports, which stay the log's with ``--every K`` or a cut log (None: the
        positions in the run). Queries and refs of the candidates are positions in the run.
    """

    matcher: str
    log: str
    outcomes: list[QueryOutcome]
    params: LoopParams
    exists: NDArray[np.bool_] | None = None
    nearest: NDArray[np.float64] | None = None
    correct: NDArray[np.bool_] | None = None
    wall_s: float = float("nan")
    true_poses: list[Pose2D] | None = field(default=None, repr=False)
    travel: NDArray[np.float64] | None = field(default=None, repr=False)
    scan_ids: NDArray[np.int64] | None = field(default=None, repr=False)

    @property
    def has_truth(self) -> bool:
        return self.exists is not None

    def scan_id(self, position: int) -> int:
        """The log's index of the scan at ``position`` in the run (the position itself when the
        scans carry none)."""
        return int(position if self.scan_ids is None else self.scan_ids[position])

    def best_scores(self) -> NDArray[np.float64]:
        """The confidence of each query's answer (:attr:`QueryOutcome.confidence`: its score,
        discounted by the sequence votes): what the threshold is swept on. -inf when a query
        has no candidate, or when its best candidate is not distinctive under
        ``params.accept == "distinct"``."""
        return np.array([o.confidence for o in self.outcomes])

    def pr_curve(self) -> tuple[NDArray, NDArray, NDArray]:
        """``(thresholds, precision, recall)``, one point per distinct best score, descending.

        At threshold ``t`` the queries whose best score is ``>= t`` are reported; precision is
        the correct fraction of them, recall the correct reported queries among those for which
        a loop exists.
        """
        if not self.has_truth:
            raise MCSMatchError("a precision-recall curve needs ground truth (true poses)")
        s = self.best_scores()
        has = np.isfinite(s)
        order = np.argsort(-s[has], kind="stable")
        s_sorted = s[has][order]
        corr = self.correct[has][order]
        tp_exists = (self.correct & self.exists)[has][order]
        cum_tp = np.cumsum(corr)
        cum_rec = np.cumsum(tp_exists)
        n = np.arange(1, s_sorted.size + 1)
        # one point per distinct score: the last index of each run of equal scores
        last = np.r_[s_sorted[1:] != s_sorted[:-1], True] if s_sorted.size else np.zeros(0, bool)
        n_exist = max(int(self.exists.sum()), 1)
        return s_sorted[last], (cum_tp / n)[last], (cum_rec / n_exist)[last]

    def recall_at_precision(self, precision: float) -> tuple[float, float | None]:
        """Highest recall with precision ``>= precision``, and the threshold giving it."""
        t, p, r = self.pr_curve()
        ok = p >= precision - 1e-12
        if not np.any(ok):
            return 0.0, None
        k = int(np.flatnonzero(ok)[np.argmax(r[ok])])
        return float(r[k]), float(t[k])

    def threshold(self) -> float:
        """The reporting threshold: at precision 0.99 with ground truth, else ``min_score``."""
        if self.has_truth:
            _, t = self.recall_at_precision(0.99)
            if t is not None:
                return t
            return math.inf
        return self.params.min_score

    def closures(self, threshold: float | None = None) -> list[LoopCandidate]:
        """The reported loop closures: answers whose confidence is at least ``threshold``."""
        t = self.threshold() if threshold is None else threshold
        return [o.answer for o in self.outcomes
                if o.answer is not None and o.confidence >= t]

    def query_times_ms(self) -> NDArray[np.float64]:
        """Per-query time (ms) of the queries that had a database."""
        return np.array([o.query_ms for o in self.outcomes if o.shortlist], dtype=float)

    def summary(self) -> dict[str, Any]:
        """The ``--json`` object of ``mcsmatch loops``."""
        times = self.query_times_ms()
        doc: dict[str, Any] = {
            "matcher": self.matcher,
            "log": self.log,
            "queries": int(sum(1 for o in self.outcomes if o.shortlist)),
            "loops_existing": None,
            "recall_at_precision_0.99": None,
            "recall_at_precision_1": None,
            "threshold_at_precision_0.99": None,
            "recall_at_precision_0.95": None,
            "recall_any_threshold": None,
            "median_query_ms": float(np.median(times)) if times.size else None,
            "p95_query_ms": float(np.percentile(times, 95)) if times.size else None,
            "wall_s": self.wall_s,
            "shortlist": self.params.shortlist,
            "min_travel_m": self.params.min_travel,
            "reported": len(self.closures()),
            "accept": self.params.accept,
            "min_margin": self.params.min_margin if self.params.accept == "distinct" else None,
            "min_support": self.params.min_support if self.params.accept == "distinct" else None,
            "path_m": self.params.path,
            "path_rejected": int(sum(o.path_rejected for o in self.outcomes)),
            "pool_m": self.params.pool,
            "pooled_answers": int(sum(1 for o in self.outcomes
                                      if o.best is not None and o.best.pooled_from >= 0)),
            "sequence_m": self.params.sequence,
            "answer": self.params.answer,
            "votes": self.params.votes,
            "pool_direction": self.params.pool_direction,
            "shortlist_more": self.params.shortlist_more,
            "more_below": self.params.more_below if self.params.shortlist_more else None,
            "rerank": self.params.rerank,
            "chance_test": self.params.chance_test,
            "heading_check_rad": self.params.heading_check,
            "heading_rejected": int(sum(o.heading_rejected for o in self.outcomes)),
        }
        if self.has_truth:
            r99, t99 = self.recall_at_precision(0.99)
            r100, _ = self.recall_at_precision(1.0)
            r95, _ = self.recall_at_precision(0.95)
            n_exist = int(self.exists.sum())
            doc["loops_existing"] = n_exist
            if n_exist:  # no loop to find: recall is undefined (null), not 0
                doc.update({
                    "recall_at_precision_0.99": r99,
                    "recall_at_precision_1": r100,
                    "threshold_at_precision_0.99": t99,
                    "recall_at_precision_0.95": r95,
                    "recall_any_threshold": float((self.correct & self.exists).sum() / n_exist),
                })
        return doc

    # --- export ----------------------------------------------------------------------------
    def to_g2o(self, threshold: float | None = None, *, sigma_xy: float = 0.1,
               sigma_theta: float = 0.05) -> str:
        """Reported closures as g2o ``EDGE_SE2 ref query x y theta`` lines with information.

        Vertex ids are the log's scan indices (:meth:`scan_id`); the measurement is
        ``T_ref_query``; the information matrix is the nominal ``diag(1/sigma_xy^2,
        1/sigma_xy^2, 1/sigma_theta^2)`` (upper triangle: I11 I12 I13 I22 I23 I33), a fifth
        of the correctness tolerance by default.
        """
        ixx, itt = 1.0 / sigma_xy ** 2, 1.0 / sigma_theta ** 2
        lines = []
        for c in self.closures(threshold):
            T = c.T_ref_query
            lines.append(f"EDGE_SE2 {self.scan_id(c.ref)} {self.scan_id(c.query)} "
                         f"{T.x:.6f} {T.y:.6f} {T.theta:.6f} {ixx:g} 0 0 {ixx:g} 0 {itt:g}")
        return "\n".join(lines) + ("\n" if lines else "")

    def to_csv(self, threshold: float | None = None) -> str:
        """Reported closures as CSV (``correct`` empty without ground truth); ``query`` and
        ``ref`` are the log's scan indices (:meth:`scan_id`)."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["query", "ref", "x", "y", "theta", "score", "overlap", "n_matched",
                    "hits", "conflicts", "agree", "disagree", "confidence", "correct"])
        for c in self.closures(threshold):
            T = c.T_ref_query
            o = self.outcomes[c.query]
            ok = "" if self.correct is None else int(bool(self.correct[c.query]))
            w.writerow([self.scan_id(c.query), self.scan_id(c.ref), f"{T.x:.6f}", f"{T.y:.6f}",
                        f"{T.theta:.6f}", f"{c.score:.6f}", f"{c.overlap:.4f}", c.n_matched, c.hits,
                        c.conflicts, o.agree, o.disagree, f"{o.confidence:.6f}", ok])
        return buf.getvalue()

    def write(self, out: str | os.PathLike) -> list[str]:
        """Write summary.json, loops.csv, loops.g2o, candidates.csv and the figures into ``out``.

        Scans are named by the log's indices in the files (:meth:`scan_id`; ``pooled_from`` of
        candidates.csv too, -1: matched). Returns the written file names. Figures need
        matplotlib (no backend is selected here).
        """
        os.makedirs(out, exist_ok=True)
        names = []

        def put(name: str, text: str) -> None:
            with open(os.path.join(out, name), "w", encoding="utf-8") as fh:
                fh.write(text)
            names.append(name)

        put("summary.json", json.dumps({**self.summary(), "params": asdict(self.params)},
                                       indent=2) + "\n")
        put("loops.csv", self.to_csv())
        put("loops.g2o", self.to_g2o())
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["query", "ref", "x", "y", "theta", "score", "overlap", "n_matched",
                    "match_ms", "best", "distinct", "margin", "support", "path_fit",
                    "pooled_from", "agree", "disagree", "nfa"])
        for o in self.outcomes:
            best = o.best
            for c in o.candidates:
                T = c.T_ref_query
                w.writerow([self.scan_id(c.query), self.scan_id(c.ref), f"{T.x:.6f}",
                            f"{T.y:.6f}", f"{T.theta:.6f}", f"{c.score:.6f}",
                            f"{c.overlap:.4f}", c.n_matched, f"{c.match_ms:.3f}",
                            int(c is best), int(o.distinct), f"{o.margin:.6f}", o.support,
                            f"{c.path_fit:.4f}",
                            -1 if c.pooled_from < 0 else self.scan_id(c.pooled_from),
                            o.agree, o.disagree, f"{c.nfa:.4g}"])
        put("candidates.csv", buf.getvalue())
        if self.has_truth:
            from .plotting_loops import write_loop_figures

            names += write_loop_figures(self, out)
        return names


def decide_outcomes(outcomes: Sequence[QueryOutcome], scans: Sequence[Scan],
                    params: LoopParams) -> list[QueryOutcome]:
    """Each query's outcome with the distinctiveness decision on its candidates.

    A candidate ``(query, ref, T_ref_query)`` implies the query pose ``T_map_ref @ T_ref_query``
    in the frame of the database: the ref scan's odometry (what the robot has; the true pose
    when a scan has no odometry). :func:`mcsmatch.recognition.acceptance.decide_distinct` then
    decides whether the best candidate is the query's answer. O(candidates).
    """
    from .recognition.acceptance import decide_distinct, implied_poses

    dp = params.distinct_params()
    frames = [s.odometry if s.odometry is not None else s.true_pose for s in scans]
    out = []
    for o in outcomes:
        if not o.candidates:
            out.append(replace(o, distinct=False))
            continue
        poses = implied_poses([frames[c.ref] for c in o.candidates],
                              [c.T_ref_query for c in o.candidates])
        d = decide_distinct(poses, [c.score for c in o.candidates], dp)
        out.append(replace(o, distinct=bool(d.accepted), margin=float(d.margin),
                           support=d.support))
    return out


def _scan_ids(scans: Sequence[Scan]) -> NDArray[np.int64] | None:
    """The scans' own indices when every scan has one and they are distinct, else None."""
    ids = np.array([s.index for s in scans], dtype=np.int64)
    if ids.size == 0 or ids.min() < 0 or np.unique(ids).size != ids.size:
        return None
    return ids


def find_loops(scans: Sequence[Scan], *, matcher: str = "mcs",
               matcher_params: dict[str, Any] | None = None, params: LoopParams | None = None,
               jobs: int = 1, scheduler: str | None = None, runner: Runner | None = None,
               log: str = "", progress=None) -> LoopResult:
    """Close loops over a run: every scan a query against the scans well before it.

    Parameters
    ----------
    scans : sequence of Scan
        The run, in order. Odometry (or true poses) give the travel distance; true poses, when
        every scan has one, give the ground truth of the protocol.
    matcher : str
        A registered matcher (``mcsmatch.MATCHERS``); ``matcher_params`` go to
        :func:`mcsmatch.get_matcher`.
    params : LoopParams, optional
    jobs, scheduler :
        Where to run (see :class:`mcsmatch.parallel.Runner`); or pass an entered ``runner``.
    log : str
        A name for the run (kept in the result).
    progress : callable, optional
        ``progress(stage, done, total)``, called in this process after each chunk of a pass:
        ``stage`` is ``"features"``, ``"queries"``, ``"propagation"``, ``"second stage"`` or
        ``"lent answers"``,
        ``done`` and ``total`` count the pass's items (scans or queries), ``done == total`` at
        its end. It does not change the result.

    Returns
    -------
    LoopResult

    Notes
    -----
    O(n log n) for the shortlist, O(n k) matches and scores for n scans and a shortlist of k.
    The result does not depend on ``jobs`` or ``scheduler``: chunks are independent and come
    back in order (the matchers are deterministic while their time limits are not reached).
    """
    from .matching import get_matcher

    t0 = time.perf_counter()
    params = params or LoopParams()
    matcher_params = dict(matcher_params or {})
    if not params.chance_test and not {"max_nfa", "acceptance"} & set(matcher_params):
        matcher_params["max_nfa"] = _NO_REFUSAL
    get_matcher(matcher, **dict(matcher_params))  # an unknown name fails here, not in a worker
    scans = list(scans)
    if not all(isinstance(s, Scan) for s in scans):
        raise ScanError("find_loops needs a sequence of Scan")
    travel = travel_distances(scans, source=params.travel_source)
    own = runner is None
    runner = runner or Runner(jobs, scheduler)
    if own:
        runner.__enter__()
    try:
        chunks = chunked(list(range(len(scans))), params.chunk_size)

        def tick(stage: str, n: int):
            """Runner.map's per-chunk callback as ``progress(stage, items done, items)``."""
            if progress is None:
                return None
            return lambda done, total: progress(
                stage, n if done >= total else min(n, done * params.chunk_size), n)

        oriented = matcher in _ORIENTED_MATCHERS or params.rerank > 0
        prepared = [x for part in runner.map(_prepare_chunk, chunks,
                                             context={"scans": scans, "oriented": oriented},
                                             progress=tick("features", len(scans)))
                    for x in part]
        context = {
            "params": params,
            "features": [p[0] for p in prepared],
            "images": [p[1] for p in prepared],
            "signatures": np.array([p[2] for p in prepared]).reshape(len(scans),
                                                                     SignatureParams().size),
            "travel": travel,
            "odometry": [sc.odometry for sc in scans],
            "matcher": matcher,
            "matcher_params": matcher_params,
            "_trees": _TreeCache(),
        }
        if params.rerank:
            context["votes"] = AnchorVotes(context["features"])
        outcomes = [o for part in runner.map(_query_chunk, chunks, context=context,
                                             progress=tick("queries", len(scans)))
                    for o in part]
        if params.propagate:
            extra = _propagation(outcomes, travel, params)
            items = [(q, refs) for q, refs in sorted(extra.items())]
            more = [o for part in runner.map(_query_chunk,
                                             chunked(items, params.chunk_size),
                                             context=context,
                                             progress=tick("propagation", len(items)))
                    for o in part]
            _merge(outcomes, more)
        if params.shortlist_more:
            items = _second_stage(outcomes, context["signatures"], travel, params)
            _merge(outcomes, [o for part in runner.map(_query_chunk,
                                                       chunked(items, params.chunk_size),
                                                       context=context,
                                                       progress=tick("second stage", len(items)))
                              for o in part])
        lent = _pool_candidates(outcomes, context["odometry"], travel, params)
        items = [(q, outcomes[q].candidates, lent[q]) for q in sorted(lent)]
        for part in runner.map(_pooled_chunk, chunked(items, params.chunk_size),
                               context=context, progress=tick("lent answers", len(items))):
            for q, kept, rejected, turned, ms in part:
                base = outcomes[q]
                outcomes[q] = replace(base, candidates=kept, query_ms=base.query_ms + ms,
                                      path_rejected=base.path_rejected + rejected,
                                      heading_rejected=base.heading_rejected + turned)
    finally:
        if own:
            runner.__exit__(None, None, None)
    if params.accept == "distinct":
        outcomes = decide_outcomes(outcomes, scans, params)
    outcomes = sequence_support(outcomes, [sc.odometry for sc in scans], travel, params)
    result = LoopResult(matcher=matcher, log=log, outcomes=outcomes, params=params,
                        travel=travel, scan_ids=_scan_ids(scans))
    if scans and all(s.true_pose is not None for s in scans):
        exists, nearest = loop_ground_truth(scans, travel, params)
        correct = np.zeros(len(scans), dtype=bool)
        for o in outcomes:
            b = o.best
            if b is None:
                continue
            T_true = scans[b.ref].true_pose.inv() @ scans[b.query].true_pose
            err = T_true.inv() @ b.T_ref_query
            correct[o.query] = (err.distance <= params.correct_distance
                                and abs(err.theta) <= params.correct_angle)
        result.exists, result.nearest, result.correct = exists, nearest, correct
        result.true_poses = [s.true_pose for s in scans]
    result.wall_s = time.perf_counter() - t0
    return result
