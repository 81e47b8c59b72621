"""A scan against a map of thousands of points (issue 10 item 5): time and peak memory.

Run::

    .venv/bin/pytest benchmarks/bench_map.py --benchmark-enable --benchmark-only \\
        --benchmark-json=results/bench_map.json
    .venv/bin/python benchmarks/bench_map.py results/bench_map.json      # the table

Scenes (``tests/test_map_association.py::map_scene``): ``n_map`` random points at 0.075 per m^2
(the density of the 20 m benchmark scenes), a 30-point scan of the map points nearest a random
pose, half of it clutter, sigma 0.03 m. Timed: :func:`mcsmatch.map_association.match_to_map`
(sparse graph, clique, pose, verification against the whole map, chance test) and, apart,
:func:`~mcsmatch.map_association.build_map_association_graph`. Beside the time, in
``extra_info``: the graph's size, the dense graph's candidates, whether the true pose was found,
and the peak of Python allocations during one untimed call (``tracemalloc``: numpy's buffers
included, the C kernel's own scratch not). Time is never asserted.
"""

from __future__ import annotations

import json
import sys
from functools import lru_cache
from pathlib import Path

import pytest

from mcsmatch.map_association import build_map_association_graph, match_to_map

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from _helpers import peak_mib  # noqa: E402  (benchmarks/, on sys.path as the rootdir of these files)
from test_map_association import map_scene  # noqa: E402

SIZES = [1_000, 3_000, 10_000]


@lru_cache(maxsize=1)
def _scene(n_map: int):
    return map_scene(n_map, rng=n_map + 1)


@pytest.mark.parametrize("n_map", SIZES)
def test_match_to_map(benchmark, n_map):
    world, scan, T, truth = _scene(n_map)
    benchmark.group = "map"
    result = benchmark.pedantic(match_to_map, args=(scan, world), rounds=3, iterations=1,
                                warmup_rounds=1)
    g = result.info.get("map_graph", {})
    benchmark.extra_info.update(
        stage="match", n_map=n_map, accepted=bool(result), n_matched=int(result.n_matched),
        pose_ok=bool(result and result.T_ref_query.isclose(T, atol=0.1, atol_theta=0.02)),
        n_vertices=g.get("vertices"), dense_vertices=g.get("candidates"),
        n_edges=g.get("edges"), peak_mib=peak_mib(lambda: match_to_map(scan, world)))


@pytest.mark.parametrize("n_map", SIZES)
def test_build_map_graph(benchmark, n_map):
    world, scan, _, _ = _scene(n_map)
    benchmark.group = "map"
    g = benchmark.pedantic(build_map_association_graph, args=(world, scan), rounds=3,
                           iterations=1, warmup_rounds=1)
    benchmark.extra_info.update(stage="graph", n_map=n_map, n_vertices=g.n_vertices,
                                n_edges=g.n_edges,
                                peak_mib=peak_mib(lambda: build_map_association_graph(world,
                                                                                       scan)))


def table(path: str) -> str:
    """A Markdown table of medians, graph sizes and peaks from a ``--benchmark-json`` file."""
    rows: dict = {}
    for b in json.load(open(path))["benchmarks"]:
        info = b["extra_info"]
        rows.setdefault(info["n_map"], {})[info["stage"]] = (b["stats"]["median"], info)
    out = ["| map points | candidates (dense) | vertices kept | edges | graph ms | graph peak "
           "MiB | match ms | match peak MiB | true pose |", "|" + "---|" * 9]
    for n in sorted(rows):
        (tg, ig), (tm, im) = rows[n]["graph"], rows[n]["match"]
        out.append(f"| {n:,} | {im['dense_vertices']:,} | {ig['n_vertices']:,} | "
                   f"{ig['n_edges']:,} | {tg * 1e3:.0f} | {ig['peak_mib']:.0f} | "
                   f"{tm * 1e3:.0f} | {im['peak_mib']:.0f} | "
                   f"{'yes' if im['pose_ok'] else 'NO'} ({im['n_matched']} matched) |")
    return "\n".join(out)


if __name__ == "__main__":
    print(table(sys.argv[1]))
