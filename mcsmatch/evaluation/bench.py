"""The synthetic benchmark harness behind ``mcsmatch bench``: speed versus feature count and false
matches versus outlier ratio, on :func:`mcsmatch.synthetic.random_scene` pairs."""

from __future__ import annotations

import csv
import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .results import write_json
from .run import resolve_matchers

__all__ = ["bench_matchers", "write_bench", "bench_table"]


def bench_matchers(
    matchers: Any = "all",
    *,
    feature_counts: Sequence[int] = (10, 20, 30, 40),
    outlier_ratios: Sequence[float] = (0.0, 0.25, 0.5, 0.75),
    repeats: int = 5,
    seed: int = 0,
    sigma: float = 0.03,
    n_lines: int = 0,
    progress: Callable[[int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """Speed versus feature count and false matches versus outlier ratio, on synthetic scenes.

    For every (feature count, outlier ratio) ``repeats`` random scenes
    (:func:`mcsmatch.synthetic.random_scene`, seeded from ``seed``) are matched by every matcher:
    the related pair (query and ref share the inliers) and an unrelated pair (the query of another
    scene: any acceptance is false). Scenes are built outside the timed region.

    Returns
    -------
    list of dict
        One row per (matcher, n_features, outlier_ratio): ``median_ms``, ``p95_ms`` (related
        pairs), ``recovered`` (accepted with the true pose within 0.1 m / 0.02 rad), ``wrong_pose``
        (accepted with another pose), ``false_on_unrelated`` (accepted on unrelated pairs),
        ``false_match_rate`` (all false acceptances over all pairs), ``mean_matched``,
        ``optimal`` (fraction proven optimal), ``unrelated_max_matched`` (the most features
        matched on an unrelated pair: a threshold N above it rejects every such false match).
    """
    from ..synthetic import random_scene

    resolved = resolve_matchers(matchers)
    for matcher in resolved.values():  # one-time imports out of the first cell's timings
        matcher.warm_up()
    rows: list[dict[str, Any]] = []
    total = len(feature_counts) * len(outlier_ratios)
    done = 0
    for n in feature_counts:
        for ratio in outlier_ratios:
            ss = np.random.SeedSequence([seed, int(n), int(round(ratio * 1000))])
            gens = [np.random.default_rng(s) for s in ss.spawn(repeats + 1)]
            scenes = [random_scene(int(n), outlier_ratio=float(ratio), sigma=sigma,
                                   n_lines=n_lines, rng=g) for g in gens]
            for name, matcher in resolved.items():
                ms, rec, wrong, unrel, matched, optimal = [], 0, 0, 0, [], 0
                unrel_matched = []
                for k in range(repeats):
                    sc, other = scenes[k], scenes[k + 1]
                    t = time.perf_counter()
                    res = matcher.match(sc.ref, sc.query)
                    ms.append(1000.0 * (time.perf_counter() - t))
                    matched.append(res.n_matched)
                    optimal += bool(res.optimal)
                    if res:
                        if res.T_ref_query.isclose(sc.T_ref_query, atol=0.1, atol_theta=0.02):
                            rec += 1
                        else:
                            wrong += 1
                    res_u = matcher.match(sc.ref, other.query)
                    unrel_matched.append(res_u.n_matched if res_u.T_ref_query is not None else 0)
                    if res_u:
                        unrel += 1
                rows.append({
                    "matcher": name, "n_features": int(n), "outlier_ratio": float(ratio),
                    "repeats": repeats, "median_ms": float(np.median(ms)),
                    "p95_ms": float(np.percentile(ms, 95)), "recovered": rec / repeats,
                    "wrong_pose": wrong / repeats, "false_on_unrelated": unrel / repeats,
                    "false_match_rate": (wrong + unrel) / (2 * repeats),
                    "mean_matched": float(np.mean(matched)), "optimal": optimal / repeats,
                    "unrelated_max_matched": int(max(unrel_matched))})
            done += 1
            if progress is not None:
                progress(done, total)
    return rows


def write_bench(rows: Sequence[Mapping[str, Any]], out_dir: str | os.PathLike, *,
                config: Mapping[str, Any] | None = None) -> dict[str, Path]:
    """Write the benchmark table (``bench.csv``, ``bench.md``), ``bench.json`` and
    ``bench.png`` (time versus features; false-match rate versus outlier ratio)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    if not rows:
        raise ValueError("no benchmark rows to write")
    cols = list(rows[0])
    with open(out / "bench.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)
    written["csv"] = out / "bench.csv"
    (out / "bench.md").write_text(bench_table(rows), encoding="utf-8")
    written["md"] = out / "bench.md"
    written["json"] = write_json(out / "bench.json", {"config": dict(config or {}),
                                                       "rows": list(rows)})
    from matplotlib.figure import Figure

    from .figures import save_figure
    from .plots import plot_bench_false, plot_bench_speed

    fig = Figure(figsize=(10, 3.8))
    axes = fig.subplots(1, 2)
    plot_bench_speed(axes[0], rows)
    plot_bench_false(axes[1], rows)
    save_figure(fig, out / "bench.png")
    written["png"] = out / "bench.png"
    return written


def bench_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The benchmark rows as a Markdown table."""
    head = ["matcher", "features", "outliers", "median ms", "p95 ms", "recovered",
            "wrong pose", "false (unrelated)", "matched", "max matched (unrelated)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        lines.append(
            f"| {r['matcher']} | {r['n_features']} | {r['outlier_ratio']:.2f} | "
            f"{r['median_ms']:.2f} | {r['p95_ms']:.2f} | {r['recovered']:.2f} | "
            f"{r['wrong_pose']:.2f} | {r['false_on_unrelated']:.2f} | {r['mean_matched']:.1f} | "
            f"{r['unrelated_max_matched']} |")
    return "\n".join(lines) + "\n"
