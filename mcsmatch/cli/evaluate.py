"""``mcsmatch evaluate LOG``: place recognition along a log, judged by its corrected poses.

Builds a topological map from the log (the scans given by ``--places``, a saved map, or places
chosen automatically along the run by distinctiveness every ``--spacing`` metres), matches every
scan against the places with one matcher or all (``--matcher all``), and prints a summary. With
``--json`` it prints one JSON object per matcher, **one per line** (JSON Lines), with the keys of
:meth:`mcsmatch.evaluation.Evaluation.summary`. Figures, ``matches.csv``, ``summary.json`` and
``config.json`` go into ``--out`` (default ``results/evaluate/<log name>``).

Defaults (docs/results.md has the measurements behind them): ``--gate odometry`` (the paper's
0.4 m / 0.1 rad gate against the raw-odometry prediction): on the Intel log without it precision
is below 0.5 at N = 3 (0.46 for mcs, 0.38 for triad), while with it precision is 0.99 or better
at N = 3. The cost is recall: the raw odometry is off by more than 0.1 rad for about 15 % of scan
pairs, which costs about 0.07 of recall at 1 m. ``--min-matches 3``, the matchers' and the
paper's minimum: with the gate, a larger N only loses recall. ``--window 5``: only places within
5 m of the odometry prediction are tried (recall is reported at 1 and 2 m, and the gate rejects
anything 0.4 m off the prediction anyway; on Intel no recall figure changes); ``--window 0``
tries every place, as the paper did.

Without odometry (``--gate none`` or ``mutual``) the defaults change to what needs none: every
place is tried (``--window 0``), places are local submaps (``--place-views submap``) and a
recognition needs the sensor-model score (``--min-score``, default
:data:`mcsmatch.recognition.DEFAULT_MIN_SCORE`) and must be distinctive (``--accept distinct``,
:mod:`mcsmatch.recognition.acceptance`): of a scan's matches only the best-scoring one (and
those implying its pose in the map) is accepted, when it beats every match implying a pose
elsewhere in the map by ``--min-margin``. Every matched pose scoring at least the threshold
less 0.4 is refined by ICP and scored again, the refined pose kept when it scores better
(``--refine all``; ``on``: only those short of the threshold), a match the matcher's chance
test refused is taken when it scores 1.2 or more (``--rescue``), a recognised pose must be a
peak of the score (``--peak``: moved 1 m along either axis of the scan it must score 0.3 less;
a corridor seen along its length fixes no position along it), no single view of its place
may contradict it (``--view-check``: each view that overlaps the scan must score 0 or more on
its own), and places learn views from
every visit (``--learn-views on``, :mod:`mcsmatch.recognition.learning`). ``--confirm M``
(off by default) also asks a recognition to be confirmed by a scan within M metres of path
recognising the same place where the query's odometry between them predicts
(:mod:`mcsmatch.recognition.confirmation`): more precision, but it needs the query run's
odometry.
The text output also prints the recall bound of the run
(:func:`mcsmatch.evaluation.bound.recall_bound`), the JSON ``recall_bound_at_1m``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

from ..recognition.acceptance import PEAK_DROP, VIEW_VETO_SCORE
from ..recognition.gates import GATES
from ..recognition.recogniser import RESCUE_SCORE
from ._common import add_max_scans_argument, add_source_arguments

DEFAULT_GATE = "odometry"
DEFAULT_MIN_MATCHES = 3
DEFAULT_WINDOW = 5.0
DEFAULT_SPACING = 4.0
#: Learned views without odometry (``--learn-views``, :mod:`mcsmatch.recognition.learning`):
#: on. With the confirmation and the refinement, Intel's recall at 1 m rises from 0.622 to
#: 0.638 (21 views learned) at precision 1.000; on ACES no recognition qualifies to teach (0
#: views, nothing changes), on CSAIL one does (docs/results.md, "Places that learn views").
DEFAULT_LEARN = "on"
#: Confirmation by a neighbouring scan (``--confirm``, metres of path): off by default. It uses
#: the odometry between the query's own scans, which issue 9's "no odometry at all" excludes:
#: on a log without odometry (Örebro) it confirms nothing and ``--gate none`` recognised no
#: scan at all (0 accepted with ``--confirm 3``). With odometry it buys precision (ACES 0.972,
#: CSAIL 0.927 against 0.923 / 0.875 before this stop) for recall (CSAIL 0.130 -> 0.092,
#: seattle 0.418 -> 0.361): README "Without odometry". The distance to ask for:
#: :data:`mcsmatch.recognition.confirmation.CONFIRM_DISTANCE` (3 m; how it was chosen is there).
DEFAULT_CONFIRM = "off"
#: ICP refinement of the matched poses (``--refine``;
#: :data:`mcsmatch.recognition.recogniser.REFINE_BAND`): ``all`` without odometry gates: the
#: poses scoring just short of the threshold (``on``, stop 18) and those over it, each kept
#: only when it scores better. Chosen with :data:`DEFAULT_RESCUE` on Intel, ACES and CSAIL (the
#: issue's command; docs/results.md "Every pose refined, the chance test's refusals rescued"):
#: precision / recall at 1 m intel 0.992 / 0.659 -> 0.991 / 0.667, aces 0.925 / 0.430 -> 0.930
#: / 0.467, csail 0.930 / 0.184 -> 0.940 / 0.235; then checked, not re-tuned, on the held-out
#: logs (README "Without odometry").
DEFAULT_REFINE = "all"
#: The turned rival of the distinctiveness rule (``--turned-rival``,
#: :attr:`mcsmatch.recognition.acceptance.DistinctParams.turned`): off. On it raises precision
#: where corridors look the same both ways (ACES 0.925 -> 0.983, CSAIL 0.930 -> 0.952, Intel
#: 0.992 -> 0.997) but costs recall at 1 m on all three (Intel 0.659 -> 0.517, ACES 0.430 ->
#: 0.333): a true recognition in a symmetric corridor has the same twin as a false one, so it
#: does not meet the rule for a default (help on Intel, ACES and CSAIL without a cost
#: elsewhere); docs/results.md, "The turned rival". ``lone`` (stop 20: the margin only for an
#: answer no other place corroborates) costs less, still too much for a default: with the
#: refinement and the rescue, intel 0.994 / 0.585, aces 0.981 / 0.370, csail 0.951 / 0.235,
#: seattle 0.987 / 0.328 (precision / recall at 1 m; without it 0.991 / 0.667, 0.930 / 0.467,
#: 0.940 / 0.235, and seattle in docs/results.md).
DEFAULT_TURNED = "off"
#: Rescuing what the matcher's chance test refuses by the sensor-model score (``--rescue``):
#: :data:`mcsmatch.recognition.recogniser.RESCUE_SCORE` (1.2; how it was chosen is there) with
#: ``--gate none`` or ``mutual``, off with the odometry gates. Measured with
#: :data:`DEFAULT_REFINE` (the figures there).
DEFAULT_RESCUE = f"{RESCUE_SCORE:g}"
#: The peak test of a recognised pose (``--peak``, :func:`mcsmatch.recognition.acceptance.
#: peak_drop`): :data:`~mcsmatch.recognition.acceptance.PEAK_DROP` (0.3; how it was chosen is
#: there) with ``--gate none`` or ``mutual``, off with the odometry gates. Chosen because it
#: raised precision on Intel, ACES and CSAIL at once (issue 9's first target), at a recall cost
#: of at most 0.012 at 1 m: the issue's command on the stop-20 defaults without and with it
#: (docs/results.md "The peak"), precision / recall at 1 m: intel 0.991 / 0.667 -> 0.993 /
#: 0.659, aces 0.930 / 0.467 -> 0.961 / 0.455, csail 0.940 / 0.235 -> 0.944 / 0.235, seattle
#: (held out) 0.972 / 0.418 -> 0.977 / 0.418.
DEFAULT_PEAK = f"{PEAK_DROP:g}"
#: The views' veto of a recognised pose (``--view-check``,
#: :func:`mcsmatch.recognition.acceptance.worst_view_score`):
#: :data:`~mcsmatch.recognition.acceptance.VIEW_VETO_SCORE` (0: no single view of the place may
#: see more conflicts than hits; how it was chosen is there) with ``--gate none`` or
#: ``mutual``, off with the odometry gates (docs/results.md "The views' veto").
DEFAULT_VIEW_CHECK = f"{VIEW_VETO_SCORE:g}"
#: Hypotheses of each (scan, place) pair scored with the sensor model, the best kept
#: (``--hypotheses K``; seed 001 §III.B-E; ``Recogniser(score_hypotheses=...)``,
#: ``MCSParams.n_hypotheses``): 1, the hypothesis with the most verified features (the paper's
#: one maximum clique), with every gate. ``--hypotheses 3`` is not a default because it costs
#: precision on CSAIL and recall on seattle (held out), the issue's command with it against
#: without (stop 23, docs/results.md "Several hypotheses per pair"), precision / recall at 1 m /
#: within 90°: intel 0.993 / 0.659 / 0.792 -> 0.993 / 0.678 / 0.802 (0.91 of the bound), aces
#: 0.961 / 0.455 / 0.656 -> 0.984 / 0.461 / 0.667, csail 0.950 / 0.235 / 0.551 -> 0.949 /
#: 0.250 / 0.592, seattle 0.977 / 0.418 / 0.676 -> 0.977 / 0.393 / 0.635 (a rival place's
#: second clique now scores close to the true place: "not distinctive"), freiburg-101
#: unchanged 1.000 / 0.787 / 0.897.
DEFAULT_HYPOTHESES = 1


def register(sub) -> None:
    p = sub.add_parser(
        "evaluate", help="evaluate place recognition along a log against its ground truth",
        description="Match every scan of LOG (a CARMEN log with corrected poses, or 'sim[:SEED]') "
        "against a topological map of places and judge every match by the ground truth. "
        "With --json: one JSON object per matcher, one per line.")
    p.add_argument("log")
    add_source_arguments(p)
    p.add_argument("--matcher", default="triad",
                   help="registered matcher name, or 'all' (default: triad)")
    p.add_argument("--places", default=None,
                   help="comma-separated scan indices, or a saved map file (.json/.json.gz); "
                   "default: chosen automatically along the run")
    p.add_argument("--n-places", type=int, default=None,
                   help="choose this many places evenly by distance travelled instead "
                   "(the paper's setup: 6)")
    p.add_argument("--spacing", type=float, default=DEFAULT_SPACING,
                   help=f"automatic places: one per this many metres travelled "
                   f"(default {DEFAULT_SPACING:g})")
    p.add_argument("--select", choices=("distinctive", "distance"), default="distinctive",
                   help="automatic places: most distinctive scan of each stretch, or its first")
    p.add_argument("--place-heading", type=float, default=None, metavar="DEG",
                   help="automatic places: a revisit facing more than DEG away from the nearby "
                   "places is a new place (default: positions only)")
    p.add_argument("--gate", choices=GATES,
                   default=None,
                   help=f"acceptance gate beyond N (default {DEFAULT_GATE}; none when fewer "
                   "than half of the log's scans have odometry: there is nothing to gate with)")
    p.add_argument("--min-matches", type=int, default=DEFAULT_MIN_MATCHES,
                   help=f"N: matched features needed (default {DEFAULT_MIN_MATCHES})")
    p.add_argument("--window", type=float, default=None,
                   help=f"only try places within this odometry distance (m); 0 tries all "
                   f"(default {DEFAULT_WINDOW:g} with the odometry and anchored gates, all "
                   "places with none and mutual, which use no odometry)")
    p.add_argument("--shortlist", type=int, default=None, metavar="K",
                   help="try only the K places nearest by the global signature (no odometry; "
                   "replaces the window)")
    p.add_argument("--min-score", default=None, metavar="S",
                   help="sensor-model score a recognition needs (nats per beam in view), or "
                   "'off' (default: DEFAULT_MIN_SCORE with --gate none or mutual, off with the "
                   "odometry gates)")
    add_accept_arguments(p, "with --gate none or mutual; 'each' with the odometry gates")
    add_turned_argument(p)
    p.add_argument("--place-views", choices=("single", "submap"), default=None,
                   help="places of one scan (the paper's), or local submaps of the scans within "
                   "4 m of path that add a heading (default: submap with --gate none or "
                   "mutual, single with the odometry gates)")
    p.add_argument("--learn-views", choices=("on", "off"), default=None,
                   help="places learn views from every visit: a very confident recognition "
                   "becomes a view of its place for queries 5 m of path later "
                   f"(mcsmatch.recognition.learning; default: {DEFAULT_LEARN} with --gate "
                   "none or mutual and --accept distinct, off otherwise)")
    p.add_argument("--confirm", default=None, metavar="M",
                   help="keep a recognition only when a scan within M metres of path "
                   "recognised the same place at the pose the odometry between them predicts "
                   "(mcsmatch.recognition.confirmation; it needs the run's odometry), or "
                   "'off' (the default; e.g. --confirm 3)")
    add_refine_arguments(p, " with --gate none or mutual, off otherwise")
    add_peak_argument(p, " with --gate none or mutual, off otherwise")
    add_view_check_argument(p, " with --gate none or mutual, off otherwise")
    add_hypotheses_argument(p)
    add_alternatives_argument(p)
    p.add_argument("--see-angle", type=float, default=None, metavar="DEG",
                   help="a scan sees a place within the radius and this heading difference "
                   "(degrees); default: radius only")
    add_max_scans_argument(p)
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    p.add_argument("--json", action="store_true", help="one JSON object per matcher per line")
    p.add_argument("--out", default=None, help="results folder (default results/evaluate/NAME)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--save-map", default=None, metavar="PATH",
                   help="also save the map used (.json or .json.gz)")
    p.add_argument("--progress", action="store_true",
                   help="show progress on stderr even when it is not a terminal")
    p.set_defaults(run=run)


def add_accept_arguments(p, default_note: str, default: str = "distinct") -> None:
    """The options of the per-query acceptance rule (:mod:`mcsmatch.recognition.acceptance`),
    shared by ``evaluate``, ``recognise`` and ``loops``."""
    from ..recognition.acceptance import DEFAULT_MIN_MARGIN, DEFAULT_MIN_SUPPORT

    p.add_argument("--accept", choices=("distinct", "each"), default=None,
                   help="'distinct': of a scan's matches only the best-scoring one (and "
                   "those implying its pose) is accepted, when it beats every match "
                   "implying a pose elsewhere by --min-margin and has --min-support others "
                   "implying its pose; 'each': every match judged on its own score "
                   f"(default: {(default + ' ' + default_note).strip()})")
    p.add_argument("--min-margin", type=float, default=None, metavar="M",
                   help="distinct: score margin over the best match elsewhere, nats per beam in "
                   f"view (default {DEFAULT_MIN_MARGIN:g})")
    p.add_argument("--min-support", type=int, default=None, metavar="K",
                   help="distinct: other matches implying the same pose needed "
                   f"(default {DEFAULT_MIN_SUPPORT})")


def add_refine_arguments(p, default_note: str = "") -> None:
    """``--refine`` and ``--rescue``: the pose refinement and the rescue of the chance test's
    refusals (:class:`~mcsmatch.recognition.Recogniser` ``refine``, ``rescue``); ``evaluate``,
    ``recognise`` and ``capture --map``. ``default_note`` qualifies the defaults."""
    p.add_argument("--refine", choices=("on", "off", "all"), default=None,
                   help="refine by ICP the matched poses that score just short of --min-score "
                   "and score them again ('all': also those over it; a refined pose is kept "
                   f"when it scores better) (default: {DEFAULT_REFINE}{default_note})")
    p.add_argument("--rescue", default=None, metavar="S",
                   help="take a match the matcher's chance test refused when its sensor-model "
                   "score is at least S (nats per beam in view), or 'off' (default: "
                   f"{DEFAULT_RESCUE}{default_note}; mcsmatch.recognition.recogniser."
                   "RESCUE_SCORE)")


def refine_from_args(args: argparse.Namespace, default_on: bool) -> tuple[bool | str, float | None]:
    """``(refine, rescue)`` for :class:`~mcsmatch.recognition.Recogniser` from the
    :func:`add_refine_arguments` options; ``default_on``: the defaults apply (no odometry)."""
    mode = args.refine or (DEFAULT_REFINE if default_on else "off")
    refine = {"on": True, "off": False}.get(mode, mode)
    value = args.rescue if args.rescue is not None else (DEFAULT_RESCUE if default_on else "off")
    return refine, _number_or_off(value, "--rescue", "a score")


def _number_or_off(value, option: str, what: str) -> float | None:
    """A finite float from an option's string, or None for 'off'/'none' (MCSMatchError else)."""
    from ..errors import MCSMatchError

    if str(value).lower() in ("off", "none"):
        return None
    try:
        number = float(value)
    except ValueError:
        raise MCSMatchError(f"{option} must be {what} or 'off', got {value!r}") from None
    if not math.isfinite(number):
        raise MCSMatchError(f"{option} must be finite, got {value}")
    return number


def add_peak_argument(p, default_note: str = "") -> None:
    """``--peak``: the peak test of a recognised pose (``Recogniser(peak=...)``); ``evaluate``
    and ``recognise``. ``default_note`` qualifies the default."""
    p.add_argument("--peak", default=None, metavar="D",
                   help="a recognised pose must score at least D (nats per beam in view) more "
                   "than the pose moved 1 m along either axis of the scan (a corridor seen "
                   "along its length fixes no position along it), or 'off' (default: "
                   f"{DEFAULT_PEAK}{default_note}; mcsmatch.recognition.acceptance.PEAK_DROP)")


def peak_from_args(args: argparse.Namespace, default_on: bool,
                   min_score: float | None) -> float | None:
    """The ``peak`` of :class:`~mcsmatch.recognition.Recogniser` from ``--peak``
    (:func:`add_peak_argument`); ``default_on``: the default applies (no odometry)."""
    return _score_test(args.peak, DEFAULT_PEAK, default_on, min_score, "--peak", "a score drop")


def add_view_check_argument(p, default_note: str = "") -> None:
    """``--view-check``: the views' veto of a recognised pose (``Recogniser(view_check=...)``);
    ``evaluate`` and ``recognise``. ``default_note`` qualifies the default."""
    p.add_argument("--view-check", default=None, metavar="S",
                   help="a recognised pose must score at least S (nats per beam in view) "
                   "against every single view of its place that overlaps the scan (a 360 "
                   "degree place whose member scans disagree is not a match where one of them "
                   f"contradicts it), or 'off' (default: {DEFAULT_VIEW_CHECK}{default_note}; "
                   "mcsmatch.recognition.acceptance.VIEW_VETO_SCORE)")


def view_check_from_args(args: argparse.Namespace, default_on: bool,
                         min_score: float | None) -> float | None:
    """The ``view_check`` of :class:`~mcsmatch.recognition.Recogniser` from ``--view-check``
    (:func:`add_view_check_argument`); ``default_on``: the default applies (no odometry)."""
    return _score_test(args.view_check, DEFAULT_VIEW_CHECK, default_on, min_score,
                       "--view-check", "a score")


def add_hypotheses_argument(p) -> None:
    """``--hypotheses``: how many hypotheses of each match are scored, the best kept
    (``Recogniser(score_hypotheses=...)``, ``MCSParams.n_hypotheses``); ``evaluate`` and
    ``recognise``."""
    p.add_argument("--hypotheses", type=int, default=DEFAULT_HYPOTHESES, metavar="K",
                   help="score the matcher's verified hypotheses of each (scan, place) pair "
                   "with the sensor model and keep the best (mcs: K cliques, each sharing at "
                   "most half of the first's; triad: all its hypotheses), or 1: the one with "
                   f"the most verified features (default: {DEFAULT_HYPOTHESES})")


def hypotheses_from_args(args: argparse.Namespace) -> int:
    """The ``--hypotheses`` value (:func:`add_hypotheses_argument`), checked."""
    from ..errors import MCSMatchError

    if args.hypotheses < 1:
        raise MCSMatchError(f"--hypotheses must be at least 1, got {args.hypotheses}")
    return int(args.hypotheses)


def with_hypotheses(matchers: dict, k: int, **params) -> dict:
    """``matchers`` (by name) with the MCS matcher offering ``k`` cliques
    (``MCSParams.n_hypotheses``; built again with ``params``, as the others were)."""
    if k > 1 and "mcs" in matchers:
        from ..matching import get_matcher

        matchers = dict(matchers, mcs=get_matcher("mcs", n_hypotheses=k, **params))
    return matchers


def _score_test(given, default: str, default_on: bool, min_score: float | None, option: str,
                what: str) -> float | None:
    """A test on a recognised pose's score (``--peak``, ``--view-check``): the option's value
    (``given``, or ``default`` when ``default_on``, else off) as a number or None; it needs the
    score threshold, so without one the default is off and a given value an error."""
    from ..errors import MCSMatchError

    value = given if given is not None else (default if default_on else "off")
    number = _number_or_off(value, option, what)
    if number is None:
        return None
    if min_score is None:
        if given is None:
            return None  # the default needs the score threshold; without one there is none
        raise MCSMatchError(f"{option} needs a score threshold (--min-score)")
    return number


def add_turned_argument(p) -> None:
    """``--turned-rival``: the query turned by pi in its best place is a rival
    (:func:`mcsmatch.recognition.acceptance.turned_score`); ``evaluate`` and ``recognise``."""
    p.add_argument("--turned-rival", choices=("on", "off", "lone"), default=None,
                   help="distinct: the best place fitted with the scan turned by pi is a rival "
                   "too (a corridor that looks the same both ways; mcsmatch.recognition."
                   "acceptance); 'lone': the usual margin over it for an answer no other place "
                   "corroborates, only not to be beaten for a corroborated one "
                   f"(default: {DEFAULT_TURNED})")


def add_alternatives_argument(p) -> None:
    """``--alternative-rivals``: the scored alternative hypotheses implying a pose elsewhere
    are rivals (``DistinctParams.alternatives``); ``evaluate`` and ``recognise``."""
    p.add_argument("--alternative-rivals", choices=("on", "off"), default="off",
                   help="distinct, with --hypotheses 2 or more: every scored hypothesis of the "
                   "scan's matches that implies a pose elsewhere is a rival too (default off)")


def distinct_from_args(args: argparse.Namespace, default_on: bool):
    """The :class:`~mcsmatch.recognition.acceptance.DistinctParams` of ``args`` (or None)."""
    from ..errors import MCSMatchError
    from ..recognition.acceptance import DistinctParams

    mode = args.accept or ("distinct" if default_on else "each")
    turned = getattr(args, "turned_rival", None)
    if mode == "each":
        if args.min_margin is not None or args.min_support is not None:
            raise MCSMatchError("--min-margin and --min-support need --accept distinct")
        if turned in ("on", "lone"):
            raise MCSMatchError(f"--turned-rival {turned} needs --accept distinct")
        if getattr(args, "alternative_rivals", "off") == "on":
            raise MCSMatchError("--alternative-rivals on needs --accept distinct")
        return None
    kw = {}
    if getattr(args, "alternative_rivals", "off") == "on":
        if getattr(args, "hypotheses", 1) < 2:
            raise MCSMatchError("--alternative-rivals on needs --hypotheses 2 or more (with one "
                                "hypothesis per pair there is no alternative)")
        kw["alternatives"] = True
    if hasattr(args, "turned_rival"):
        from ..recognition.acceptance import TURNED_SUPPORT_MARGIN

        turned = turned or DEFAULT_TURNED
        kw["turned"] = turned in ("on", "lone")
        if turned == "lone":
            kw["turned_support_margin"] = TURNED_SUPPORT_MARGIN
    if args.min_margin is not None:
        if not math.isfinite(args.min_margin):
            raise MCSMatchError(f"--min-margin must be a finite number, got {args.min_margin}")
        kw["min_margin"] = args.min_margin
    if args.min_support is not None:
        if args.min_support < 0:
            raise MCSMatchError(f"--min-support must be 0 or more, got {args.min_support}")
        kw["min_support"] = args.min_support
    return DistinctParams(**kw)


def _log_name(log: str) -> str:
    name = os.path.basename(log.rstrip("/")) or log
    for suffix in (".gz", ".log", ".txt"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
    return name.replace(":", "-")


def build_map(args: argparse.Namespace, scans, features):
    """The map for ``args``: a saved file, the given indices, evenly spaced, or automatic."""
    from ..errors import MCSMatchError
    from ..recognition import TopologicalMap, choose_places, choose_places_evenly

    if args.places is not None and (Path(args.places).is_file()
                                    or args.places.endswith((".json", ".gz"))):
        tmap = TopologicalMap.load(args.places)
        if len(tmap) == 0:
            raise MCSMatchError(f"{args.places}: the map has no places, so nothing can be "
                                "recognised; build one with places (evaluate --save-map)")
        return tmap
    scores = None
    if args.places is not None:
        try:
            idx = [int(t) for t in args.places.split(",") if t.strip()]
        except ValueError:
            raise MCSMatchError(f"--places must be comma-separated scan indices or a map file, "
                                f"got {args.places!r}") from None
        bad = [i for i in idx if not 0 <= i < len(scans)]
        if bad:
            raise MCSMatchError(f"--places index {bad[0]} out of range: the log has "
                                f"{len(scans)} scans")
    elif args.n_places is not None:
        if args.n_places < 1:
            raise MCSMatchError("--n-places must be at least 1")
        idx = choose_places_evenly(scans, args.n_places)
    else:
        if not args.spacing > 0:
            raise MCSMatchError("--spacing must be positive")
        heading = None if args.place_heading is None else math.radians(args.place_heading)
        idx, scores = choose_places(scans, features, spacing=args.spacing, method=args.select,
                                    same_heading=heading, return_scores=True)
    if not idx:
        raise MCSMatchError("no places: the run is too short or has too few features")
    meta = {"log": args.log, "selection": "given" if args.places else (
        "evenly" if args.n_places else f"{args.select} every {args.spacing:g} m")}
    submap = _place_views(args) == "submap"
    meta["place_views"] = "submap" if submap else "single"
    return TopologicalMap.from_run(scans, idx, features=features, scores=scores, meta=meta,
                                   submap=submap)


def _odometry_free(args: argparse.Namespace) -> bool:
    return args.gate in ("none", "mutual")


def _place_views(args: argparse.Namespace) -> str:
    if args.place_views is not None:
        return args.place_views
    return "submap" if _odometry_free(args) else "single"


def _min_score(args: argparse.Namespace):
    from ..errors import MCSMatchError
    from ..recognition import DEFAULT_MIN_SCORE

    if args.min_score is None:
        return DEFAULT_MIN_SCORE if _odometry_free(args) else None
    if str(args.min_score).lower() in ("off", "none"):
        return None
    try:
        value = float(args.min_score)
    except ValueError:
        raise MCSMatchError(f"--min-score must be a number or 'off', got {args.min_score!r}"
                            ) from None
    if not math.isfinite(value):
        raise MCSMatchError(f"--min-score must be finite, got {args.min_score}")
    return value


def _learn(args: argparse.Namespace, distinct):
    """The :class:`~mcsmatch.recognition.learning.LearnParams` of ``args`` (or None)."""
    from ..errors import MCSMatchError
    from ..recognition.learning import LearnParams

    mode = args.learn_views
    if mode is None:
        mode = DEFAULT_LEARN if (_odometry_free(args) and distinct is not None) else "off"
    if mode == "off":
        return None
    if distinct is None:
        raise MCSMatchError("--learn-views on needs --accept distinct (only a recognition with a "
                            "margin over its rivals may teach a view)")
    if args.gate == "anchored":
        raise MCSMatchError("--learn-views on cannot be combined with the anchored gate")
    return LearnParams()


def _confirm(args: argparse.Namespace):
    """The confirmation distance of ``args`` (m of path), or None."""
    from ..errors import MCSMatchError

    value = args.confirm
    if value is None:
        value = DEFAULT_CONFIRM if _odometry_free(args) else "off"
    if str(value).lower() in ("off", "none"):
        return None
    try:
        m = float(value)
    except ValueError:
        raise MCSMatchError(f"--confirm must be a distance in metres or 'off', got {value!r}"
                            ) from None
    if not (math.isfinite(m) and m > 0):
        raise MCSMatchError(f"--confirm must be a positive distance (m), got {value}")
    return m


def run(args: argparse.Namespace) -> int:
    from ..errors import MCSMatchError
    from ..evaluation import evaluate_run, extract_all, resolve_matchers, write_results
    from ._common import Progress, executor_for, load_scans_from_args, matcher_names

    if args.jobs < 1:
        raise MCSMatchError("--jobs must be at least 1")
    if args.min_matches < 3:
        raise MCSMatchError("--min-matches must be at least 3")
    for flag in ("window", "see_angle", "spacing", "place_heading"):
        value = getattr(args, flag, None)
        if value is not None and not math.isfinite(value):
            raise MCSMatchError(f"--{flag.replace('_', '-')} must be a finite number, got {value}"
                                + (" (use --window 0 to try every place)" if flag == "window"
                                   else ""))
    for flag in ("see_angle", "place_heading"):  # heading differences: 0-180 degrees
        value = getattr(args, flag, None)
        if value is not None and not 0 < value <= 180:
            raise MCSMatchError(f"--{flag.replace('_', '-')} is a heading difference in degrees, "
                                f"in (0, 180], got {value:g}")
    t0 = time.perf_counter()
    scans = load_scans_from_args(args)  # checks --max-scans first
    if args.gate is None:  # the odometry gate needs odometry: without it, the scans alone
        with_odometry = sum(s.odometry is not None for s in scans)
        args.gate = DEFAULT_GATE if 2 * with_odometry >= len(scans) else "none"
        if args.gate != DEFAULT_GATE:
            print(f"mcsmatch evaluate: note: {with_odometry} of {len(scans)} scans have "
                  "odometry: --gate none (the sensor-model score, no odometry) instead of the "
                  f"{DEFAULT_GATE} gate", file=sys.stderr, flush=True)
    if args.shortlist is not None:
        if args.shortlist < 1:
            raise MCSMatchError(f"--shortlist must be at least 1, got {args.shortlist}")
        if args.window not in (None, 0.0):
            raise MCSMatchError("--shortlist replaces the odometry window: drop --window")
        args.window = 0.0
    if args.window is None:
        args.window = 0.0 if _odometry_free(args) else DEFAULT_WINDOW
    min_score = _min_score(args)
    if args.gate == "anchored" and args.accept == "distinct":
        raise MCSMatchError("--accept distinct judges a scan's matches together; the anchored "
                            "gate re-gates them in run order: use one or the other")
    distinct = distinct_from_args(args, _odometry_free(args))
    learn = _learn(args, distinct)
    confirm = _confirm(args)
    refine, rescue = refine_from_args(args, _odometry_free(args))
    peak = peak_from_args(args, _odometry_free(args), min_score)
    view_check = view_check_from_args(args, _odometry_free(args), min_score)
    hypotheses = hypotheses_from_args(args)
    if refine and min_score is None:
        raise MCSMatchError("--refine on needs a score threshold (--min-score)")
    if args.window < 0:
        raise MCSMatchError(f"--window must be 0 (every place) or positive, got {args.window:g}")
    if all(s.true_pose is None for s in scans):
        raise MCSMatchError(f"{args.log}: no ground-truth poses (a corrected log is needed)")
    try:
        matchers = with_hypotheses(resolve_matchers(matcher_names(args.matcher),
                                                    min_matches=args.min_matches),
                                   hypotheses, min_matches=args.min_matches)
    except ValueError as exc:
        raise MCSMatchError(str(exc)) from None
    with executor_for(args.jobs) as executor:
        features = extract_all(scans, executor=executor)
        tmap = build_map(args, scans, features)
        if args.save_map:
            tmap.save(args.save_map)
        progress = Progress(f"evaluate {_log_name(args.log)}", stream=sys.stderr,
                            force=args.progress)
        see_angle = None if args.see_angle is None else math.radians(args.see_angle)
        window = args.window if args.window and args.window > 0 else None
        evaluations = evaluate_run(scans, tmap, matchers, gate=args.gate, window=window,
                                   see_angle=see_angle, executor=executor, progress=progress,
                                   features=features, log=args.log, min_score=min_score,
                                   shortlist=args.shortlist, distinct=distinct,
                                   learn=learn, confirm=confirm, refine=refine,
                                   rescue=rescue, peak=peak, view_check=view_check,
                                   score_hypotheses=hypotheses > 1)
    from ..evaluation.bound import recall_bound

    bound, bound_pairs = recall_bound(scans, tmap)
    wall = time.perf_counter() - t0
    out = Path(args.out) if args.out else Path("results") / "evaluate" / _log_name(args.log)
    config = {key: value for key, value in vars(args).items() if key != "run"}
    config["wall_seconds"] = wall
    write_results(evaluations, out, config, figures=not args.no_figures, tmap=tmap, scans=scans)
    summaries = []
    for e in evaluations.values():
        s = e.summary()
        s["wall_seconds"] = wall
        s["results"] = str(out)
        s["place_views"] = tmap.meta.get("place_views", "single")
        s["accept"] = "each" if distinct is None else "distinct"
        s["min_margin"] = None if distinct is None else distinct.min_margin
        s["min_support"] = None if distinct is None else distinct.min_support
        s["turned_rival"] = None if distinct is None else distinct.turned
        s["learn_views"] = learn is not None
        s["confirm"] = confirm
        s["refine"] = refine
        s["rescue"] = rescue
        s["peak"] = peak
        s["view_check"] = view_check
        s["hypotheses"] = hypotheses
        s["alternative_rivals"] = None if distinct is None else distinct.alternatives
        s["views_learned"] = len(e.config.get("learned_views") or [])
        s["recall_bound_at_1m"] = None if math.isnan(bound) else bound
        s["bound_pairs_at_1m"] = bound_pairs
        summaries.append(s)
    if args.json:
        for s in summaries:
            print(json.dumps(s, allow_nan=False))
        return 0
    score_txt = "off" if min_score is None else f"{min_score:g}"
    accept_txt = ("each match on its own" if distinct is None else
                  f"distinct (margin {distinct.min_margin:g}, support {distinct.min_support})")
    print(f"{args.log}: {len(scans)} scans, {len(tmap)} places "
          f"({tmap.meta.get('place_views', 'single')}), gate {args.gate}, N={args.min_matches}, "
          f"min score {score_txt}, accept {accept_txt}, {wall:.1f} s in all; results in {out}")
    head = (f"{'matcher':<8} {'tried':>7} {'accepted':>8} {'true':>6} {'false':>6} "
            f"{'precision':>9} {'R@1m':>6} {'R@2m':>6} {'med ms':>7} {'p95 ms':>7}")
    print(head)
    for s in summaries:
        print(f"{s['matcher']:<8} {s['matches_attempted']:>7} {s['accepted']:>8} "
              f"{s['true_accepted']:>6} {s['false_accepted']:>6} {_f(s['precision']):>9} "
              f"{_f(s.get('recall_at_1m')):>6} {_f(s.get('recall_at_2m')):>6} "
              f"{_f(s['median_match_ms'], 2):>7} {_f(s['p95_match_ms'], 2):>7}")
    from .demo import recall_note

    print(recall_note(summaries))
    if not math.isnan(bound):
        print(f"bound: {bound:.3f} of the {bound_pairs} pairs within 1 m can be recognised at "
              "all (the query faces within 90 degrees of the place, or a view the place could "
              "hold does: its own visit within 4 m of path, or 5 m of path before the query); "
              + ", ".join(f"{s['matcher']} reaches "
                          f"{(s['recall_at_1m'] or 0.0) / bound:.0%} of it" for s in summaries))
    for s in summaries:
        rates = ", ".join(f"{k}: {100 * v:.0f}%" for k, v in
                          s["false_match_rate_by_features"].items())
        print(f"{s['matcher']}: false matches by features matched (before the gate): {rates}",
              file=sys.stdout)
    return 0


def _f(v, digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}f}"
