"""``mcsmatch detect LOG|sim[:SEED]``: object detection against a model database.

On ``sim[:SEED]`` the corridor is simulated with objects placed beside the route
(:func:`mcsmatch.simulator.object_world`: three chairs, tables, pillars and bins), every scan is
searched for every model of the database (``--models DB``, default the built-in one) and the
detections are judged by the simulator's truth: the objects in view (at least ``--min-beams``
beams on them), those detected at the threshold (``--min-score``), the false positives, the
precision-recall curve over the score, the recall at zero false positives and its threshold.
With ``--json`` one JSON object with at least the keys ``objects``, ``detected``,
``false_positives``, ``recall_at_zero_fp`` and ``threshold_at_zero_fp`` (and ``curve``).
``--out DIR`` writes ``detect.json`` (every detection and every object in view), the
precision-recall figure and a figure of the detections on the scan with the most objects in
view. On a log without simulated objects there is no truth: the detections are counted per
model (``objects`` and the rates are null; ``per_model`` has the same shape as on sim, each
model's ``{"objects", "detected", "false_positives"}``, with ``objects`` and
``false_positives`` null and ``detected`` every detection at the threshold), and ``--out``
writes ``detect.json`` and ``detect_scan.png``, the detections on the scan with the most of
them (no precision-recall figure: there is no truth to judge them by). Library:
:mod:`mcsmatch.detection`.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from ._common import (
    add_max_scans_argument,
    add_source_arguments,
    check_max_scans,
    load_scans_from_args,
)


def register(sub) -> None:
    p = sub.add_parser(
        "detect", help="detect objects (chairs, tables, pillars, bins) in every scan",
        description="Match every scan of LOG (a scan source, or 'sim[:SEED]' for the corridor "
        "with objects placed beside the route) against a database of 2D object models, score "
        "each candidate by rendering the model into the scan's beams, and (on sim) judge the "
        "detections by the simulator's truth.")
    p.add_argument("log", help="a scan source, or sim[:SEED]")
    p.add_argument("--models", default=None, metavar="DB",
                   help="model database (JSON, see mcsmatch.objects); default: the built-in one")
    p.add_argument("--min-score", type=float, default=None,
                   help="detection threshold in nats (default 8, DetectionParams.min_score)")
    p.add_argument("--min-beams", type=int, default=10,
                   help="an object is in view with at least this many beams on it (default 10)")
    p.add_argument("--in-view", choices=("outline", "end_beams"), default="outline",
                   help="on sim, an object is in view when its whole outline is inside the "
                   "field of view (outline, default) or when neither the first nor the last "
                   "beam lands on it (end_beams, the definition before stop 20)")
    p.add_argument("--every", type=int, default=1, metavar="K",
                   help="search every K-th scan only (default 1: all)")
    add_max_scans_argument(p)
    p.add_argument("--track", type=int, default=2, metavar="W",
                   help="on sim, also judge the detections settled by the W searched scans "
                   "before and after each: candidates they confirm added, detections they "
                   "contradict removed (tracking, reported beside the per-scan figures "
                   "as 'tracked'; default 2, 0: off)")
    p.add_argument("--jobs", type=int, default=1, metavar="N",
                   help="worker processes for the per-scan search (mcsmatch.parallel.Runner, "
                   "as loops; default 1: in this process); the results are the same")
    p.add_argument("--progress", type=int, nargs="?", const=10, default=None, metavar="N",
                   help="a line on stderr every N searched scans and at the end (N default "
                   "10; with --jobs, after each batch of scans; default: off)")
    p.add_argument("--json", action="store_true",
                   help="one JSON object (default: a text summary)")
    p.add_argument("--out", default=None,
                   help="write detect.json and the figures here (default: none)")
    add_source_arguments(p)
    p.set_defaults(run=run)


def sim_seed(source: str) -> int | None:
    """The simulator's seed named by ``source`` (``"sim"``: 0, ``"sim:SEED"``: SEED), or None
    for any other scan source.

    Raises
    ------
    MCSMatchError
        ``sim:`` followed by anything but a whole number.

    >>> sim_seed("sim"), sim_seed("sim:7"), sim_seed("intel.log")
    (0, 7, None)
    """
    if source == "sim":
        return 0
    if source.startswith("sim:"):
        text = source[4:]
        if not text.isdigit():
            from ..errors import MCSMatchError

            raise MCSMatchError(f"{source!r}: the seed after 'sim:' must be a whole number >= 0")
        return int(text)
    return None


def run(args) -> int:
    from ..detection import DetectionParams, detect_scans, evaluate_detection
    from ..errors import MCSMatchError
    from ..objects import ModelDatabase, default_database
    from ..parallel import Runner

    database = ModelDatabase.load(args.models) if args.models else default_database()
    params = DetectionParams() if args.min_score is None else DetectionParams(
        min_score=args.min_score)
    if args.every < 1:
        raise MCSMatchError(f"--every must be at least 1, got {args.every}")
    if args.track < 0:
        raise MCSMatchError(f"--track must be at least 0, got {args.track}")
    if args.min_beams < 1:
        raise MCSMatchError(f"--min-beams must be at least 1, got {args.min_beams}")
    if args.jobs < 1:
        raise MCSMatchError(f"--jobs must be at least 1, got {args.jobs}")
    if args.progress is not None and args.progress < 1:
        raise MCSMatchError(f"--progress must be at least 1 scan, got {args.progress}")
    check_max_scans(args)
    seed = sim_seed(args.log)
    world = None
    if seed is not None:
        from ..simulator import object_world, simulate_run

        world = object_world(seed=seed, database=database)  # the database's models placed
        scans = simulate_run(seed=seed, world=world, n_scans=args.max_scans).scans
    else:
        scans = load_scans_from_args(args)
    scans = scans[::args.every]
    if not scans:
        raise MCSMatchError(f"{args.log}: no scans to search")
    progress = None if args.progress is None else ProgressLines(
        f"detect {args.log}", args.progress)
    with Runner(args.jobs) as runner:
        if world is not None:
            ev = evaluate_detection(scans, world, database, params, min_beams=args.min_beams,
                                    track_window=args.track, in_view=args.in_view,
                                    progress=progress, runner=runner)
        else:
            ev = None
            per_scan, _ = detect_scans(scans, database, params, runner=runner,
                                       progress=progress)
    if world is not None:
        summary = {"log": args.log, "in_view": args.in_view, **ev.summary(),
                   "curve": ev.curve()}
        records = {"detections": ev.detections, "truth": ev.truth}
        if ev.tracked is not None:
            summary["tracked"] = {"window": args.track, **ev.tracked.summary(),
                                  "curve": ev.tracked.curve()}
            records["tracked"] = {"detections": ev.tracked.detections,
                                  "truth": ev.tracked.truth, "removed": ev.tracked.removed}
    else:
        # the same shape as on sim (DetectionEvaluation.summary's per_model): without truth the
        # objects and false positives are unknown (null), "detected" counts every detection
        per_model: dict[str, dict] = {m.name: {"objects": None, "detected": 0,
                                               "false_positives": None} for m in database}
        found = []
        for k, dets in enumerate(per_scan):
            for d in dets:
                per_model[d.model]["detected"] += 1
                found.append({"scan": k * args.every, **d.to_dict()})
        summary = {"log": args.log, "scans": len(scans), "objects": None,
                   "detected": len(found), "false_positives": None, "recall_at_zero_fp": None,
                   "threshold_at_zero_fp": None, "threshold": params.min_score,
                   "per_model": per_model}
        records = {"detections": found}
    if args.out:
        folder = Path(args.out)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "detect.json").write_text(json.dumps({"summary": summary, **records},
                                                       indent=1, default=jsonable))
        if ev is not None:
            write_figures(ev, scans, world, database, params, folder)
        else:
            _log_figure(found, scans, args.every, database, params, folder)
    if args.json:
        print(json.dumps(summary, default=jsonable))
    else:
        _print(summary)
    sys.stdout.flush()
    return 0


class ProgressLines:
    """``progress(done, total)`` that writes one line to ``stream`` (stderr) each time ``done``
    passes a multiple of ``every`` scans, and at the end: ``LABEL: 20/141 scans, 17 s, eta
    103 s``. Lines, not a redrawn line: meant for a log file as much as a terminal.

    >>> import io
    >>> out = io.StringIO()
    >>> p = ProgressLines("detect sim", 2, stream=out)
    >>> for k in range(1, 6):
    ...     p(k, 5)
    >>> [line.split(",")[0] for line in out.getvalue().splitlines()]
    ['detect sim: 2/5 scans', 'detect sim: 4/5 scans', 'detect sim: 5/5 scans']
    """

    def __init__(self, label: str, every: int, *, stream=None) -> None:
        import time

        self.label, self.every = label, int(every)
        self.stream = sys.stderr if stream is None else stream
        self._t0 = time.monotonic()
        self._last = 0

    def __call__(self, done: int, total: int) -> None:
        import time

        if done // self.every == self._last // self.every and done < total:
            return
        self._last = done
        elapsed = time.monotonic() - self._t0
        eta = elapsed / done * (total - done) if done else float("nan")
        self.stream.write(f"{self.label}: {done}/{total} scans, {elapsed:.0f} s, eta "
                          f"{eta:.0f} s\n")
        self.stream.flush()


def jsonable(value):
    """``json.dumps``'s ``default`` for detection records: a pose as ``[x, y, theta]``.

    >>> from mcsmatch.geometry import Pose2D
    >>> jsonable(Pose2D(1.0, 2.0, 0.5))
    [1.0, 2.0, 0.5]
    """
    if hasattr(value, "as_xytheta"):
        return list(value.as_xytheta())
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _fmt(x, spec: str = ".3f") -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def _print(s: dict) -> None:
    if s["objects"] is None:
        print(f"{s['log']}: {s['detected']} detections in {s['scans']} scans at score >= "
              f"{s['threshold']:g} (no ground truth): "
              + ", ".join(f"{k} {v['detected']}" for k, v in s["per_model"].items()))
        return
    print(f"{s['log']}: {s['scans']} scans, {s['objects']} objects in view (>= {s['min_beams']} "
          f"beams)")
    print(f"  at score >= {s['threshold']:g}: {s['detected']} detected (recall "
          f"{_fmt(s['recall'])}), {s['false_positives']} false positives (precision "
          f"{_fmt(s['precision'])})")
    print(f"  zero false positives: recall {_fmt(s['recall_at_zero_fp'])} at score >= "
          f"{_fmt(s['threshold_at_zero_fp'], '.2f')} (highest false positive "
          f"{_fmt(s['max_false_positive_score'], '.2f')})")
    for name, pm in s["per_model"].items():
        print(f"  {name:>8}: {pm['detected']}/{pm['objects']} detected, "
              f"{pm['false_positives']} false positives")
    t = s.get("tracked")
    if t is not None:
        print(f"  tracked over {t['window']} views either side (beside the per-scan figures): "
              f"recall {_fmt(t['recall_at_zero_fp'])} at zero false positives (score >= "
              f"{_fmt(t['threshold_at_zero_fp'], '.2f')}, highest false positive "
              f"{_fmt(t['max_false_positive_score'], '.2f')}); at score >= {t['threshold']:g}: "
              f"{t['detected']} detected, {t['false_positives']} false positives")
        gone = t.get("removed") or {}
        if gone:
            print("  removed by tracking (a neighbouring view contradicts them; by their per-scan "
                  "judgement): " + "; ".join(
                      f"{rule} " + ", ".join(f"{k} {v}" for k, v in sorted(c.items()))
                      for rule, c in sorted(gone.items())))


def write_figures(ev, scans, world, database, params, folder: Path) -> None:
    """What ``detect sim --out DIR`` draws: ``detect_precision_recall.png`` (per scan and, when
    tracked, tracked: the whole curve, and beside it the region where the curves leave precision
    1, zoomed; :func:`~mcsmatch.detection.precision_recall_zoom`) and ``detect_scan.png``, the
    detections on the searched scan with the most objects in view (the earliest of a tie), true
    objects dashed. ``ev`` is the run's :class:`~mcsmatch.detection.DetectionEvaluation`,
    ``scans`` the searched scans."""
    import matplotlib

    matplotlib.use("Agg")  # the CLI draws to files (the library never calls this)
    import matplotlib.pyplot as plt

    from ..detection import (
        detect_objects,
        mark_zoom,
        plot_detections,
        plot_precision_recall,
        precision_recall_zoom,
    )
    from ..simulator import visible_objects

    zoom = precision_recall_zoom(ev, ev.tracked)
    if zoom is None:
        fig, ax = plt.subplots(figsize=(6, 5))
        plot_precision_recall(ax, ev, tracked=ev.tracked)
        ax.set_title("object detection: precision against recall over the score")
    else:
        # the whole curve, and beside it the region where the curves leave precision 1 and
        # differ (on the 0-1 axes a strip a few per cent high)
        fig, (ax, az) = plt.subplots(1, 2, figsize=(11, 5),
                                     gridspec_kw={"width_ratios": [1.0, 0.85]})
        plot_precision_recall(ax, ev, tracked=ev.tracked)
        mark_zoom(ax, zoom)
        ax.set_title("precision against recall over the score", fontsize=10)
        plot_precision_recall(az, ev, tracked=ev.tracked, zoom=zoom)
        az.set_title(f"zoomed: recall {zoom[0]:.2f}-{zoom[1]:.2f}, precision "
                     f"{zoom[2]:.3f}-{zoom[3]:.3f}", fontsize=10)
    fig.tight_layout()
    fig.savefig(folder / "detect_precision_recall.png", dpi=120)
    plt.close(fig)
    counts: dict[int, int] = {}
    for t in ev.truth:
        counts[t["scan"]] = counts.get(t["scan"], 0) + 1
    if not counts:
        return
    k = max(counts, key=lambda i: (counts[i], -i))
    scan = scans[k]
    truth = visible_objects(world, scan.true_pose, time=scan.timestamp)
    dets = detect_objects(scan, database, params, min_score=-math.inf)
    fig, ax = plt.subplots(figsize=(8, 6))
    plot_detections(ax, scan, dets, database, truth=truth, threshold=params.min_score)
    ax.set_title(f"scan {scan.index}: detections (score >= {params.min_score:g} labelled; "
                 "faint: below), true objects dashed")
    fig.tight_layout()
    fig.savefig(folder / "detect_scan.png", dpi=120)
    plt.close(fig)


def _log_figure(found: list[dict], scans, every: int, database, params, folder: Path) -> None:
    """``detect_scan.png`` on a log without truth: the searched scan with the most detections
    at the threshold (the earliest of a tie; the first scan when none has any), every candidate
    drawn, those below the threshold faint."""
    import matplotlib

    matplotlib.use("Agg")  # the CLI draws to files (the library never calls this)
    import matplotlib.pyplot as plt

    from ..detection import detect_objects, plot_detections

    counts: dict[int, int] = {}
    for d in found:
        counts[d["scan"] // every] = counts.get(d["scan"] // every, 0) + 1
    k = max(counts, key=lambda i: (counts[i], -i)) if counts else 0
    scan = scans[k]
    dets = detect_objects(scan, database, params, min_score=-math.inf)
    fig, ax = plt.subplots(figsize=(8, 6))
    plot_detections(ax, scan, dets, database, threshold=params.min_score)
    # the view: the readings within 10 m and every detection at the threshold (a far reading
    # of a long corridor would shrink the objects to dots)
    import numpy as np

    pts = scan.points()
    near = pts[np.hypot(pts[:, 0], pts[:, 1]) <= 10.0]
    keep = np.array([[d.pose.x, d.pose.y] for d in dets if d.score >= params.min_score])
    box = np.vstack([near, keep.reshape(-1, 2), [[0.0, 0.0]]])
    lo, hi = box.min(axis=0) - 0.5, box.max(axis=0) + 0.5
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    n = counts.get(k, 0)
    ax.set_title(f"scan {scan.index}: {n} detection{'' if n == 1 else 's'} at score >= "
                 f"{params.min_score:g} (labelled; faint: below), no ground truth; readings "
                 "within 10 m", fontsize=9)
    fig.tight_layout()
    fig.savefig(folder / "detect_scan.png", dpi=120)
    plt.close(fig)
