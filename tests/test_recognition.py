"""The recognition seam: Recogniser, candidate selectors, gate strategies, package layout."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mcsmatch.features import FeatureSet
from mcsmatch.geometry import Pose2D
from mcsmatch.matching import get_matcher
from mcsmatch.recognition import (
    GATES,
    AllPlaces,
    AnchoredGate,
    CandidateSelector,
    MutualGate,
    NoGate,
    OdometryGate,
    OdometryWindow,
    Place,
    Query,
    Recogniser,
    TopologicalMap,
    make_gate,
    match_places,
    recognise_run,
    within_gate,
)
from mcsmatch.scan import Scan

ROOT = Path(__file__).resolve().parents[1]


def _features_at(world, T, rng, radius=8.0, sigma=0.02):
    local = T.inv().apply(world)
    keep = np.hypot(*local.T) < radius
    return FeatureSet.from_points(local[keep] + rng.normal(0, sigma, (int(keep.sum()), 2)))


@pytest.fixture
def corridor(rng):
    """Scans every 0.5 m along x in a random point world; odometry = truth."""
    world = rng.uniform(-15, 15, (70, 2))
    scans, feats = [], []
    for i in range(12):
        T = Pose2D(-3.0 + 0.5 * i, 0.0, 0.03 * i)
        scans.append(Scan.from_fov([1.0, 2.0, 3.0], true_pose=T, odometry=T, index=i))
        feats.append(_features_at(world, T, rng))
    tmap = TopologicalMap.from_run(scans, [2, 6, 10], features=feats, pose_source="true_pose")
    return scans, feats, tmap


def _summary(pms):
    return [(pm.place_id, pm.candidate, pm.accepted, pm.result.n_matched, pm.validated_by,
             None if pm.predicted is None else pm.predicted.as_xytheta()) for pm in pms]


@pytest.mark.parametrize("gate", GATES)
def test_recogniser_equals_the_one_call_form_for_every_gate(corridor, gate):
    scans, feats, tmap = corridor
    matcher = get_matcher("triad", min_matches=4)
    rec = Recogniser(tmap, matcher, gate=gate)
    for i in (3, 7):
        got = rec.recognise(feats[i], odometry=scans[i].odometry)
        fresh = match_places(feats[i], tmap, matcher, odometry=scans[i].odometry, gate=gate)
        if gate == "anchored" and i == 7:
            # stateful: scan 3's recognition anchors scan 7's predictions (the one-call form
            # starts without an anchor: raw odometry); both close to the truth here
            for a, b in zip(got, fresh):
                assert not a.predicted.isclose(b.predicted, atol=1e-9)
                assert a.predicted.isclose(b.predicted, atol=0.1, atol_theta=0.02)
        else:
            assert _summary(got) == _summary(fresh)
        assert [pm.place_id for pm in got] == list(tmap.ids)
        assert any(got)  # a scan 0.5 m from a place recognises it under every gate


def test_recognise_scan_extracts_and_run_equals_recognise_run(corridor):
    scans, feats, tmap = corridor
    matcher = get_matcher("mcs")
    rec = Recogniser(tmap, matcher, gate="anchored", exclude_own=True,
                     extractor=lambda s: feats[s.index])
    seq = rec.run(scans, feats)
    ref = recognise_run(scans, tmap, matcher, features=feats, gate="anchored")
    assert [_summary(a) for a in seq] == [_summary(b) for b in ref]
    # own places excluded: scan 2 defines p0 and is not matched against it
    assert "p0" not in [pm.place_id for pm in seq[2]] and len(seq[2]) == 2
    # recognise_scan goes through the extractor and the scan's own odometry
    one = rec.recognise_scan(scans[4], index=4)
    assert [pm.place_id for pm in one] == ["p0", "p1", "p2"]
    with pytest.raises(TypeError, match="TopologicalMap"):
        Recogniser([p for p in tmap], matcher)
    with pytest.raises(ValueError, match="not both"):
        Recogniser(tmap, matcher, window=2.0, candidates=AllPlaces())


def test_a_custom_candidate_selector_decides_what_is_tried(corridor):
    scans, feats, tmap = corridor

    class Nearest:
        """Only the place nearest to the true pose (a stand-in for a shortlist)."""

        def __init__(self):
            self.calls = []

        def select(self, tmap, query, exclude=()):
            self.calls.append((query.index, tuple(exclude)))
            T = scans[query.index].true_pose
            places = [p for p in tmap.places if p.id not in exclude]
            return [min(places, key=lambda p: (p.true_pose.inv() @ T).distance)]

    sel = Nearest()
    assert isinstance(sel, CandidateSelector)
    rec = Recogniser(tmap, get_matcher("triad"), gate="none", candidates=sel, exclude_own=True)
    got = rec.recognise(feats[7], index=7)
    assert [pm.place_id for pm in got] == ["p1"] and got[0]
    rec.recognise(feats[6], index=6)  # scan 6 defines p1: excluded before selection
    assert sel.calls[-1] == (6, ("p1",))


def test_odometry_window_selector(corridor):
    scans, feats, tmap = corridor
    q = Query(feats[3], odometry=scans[3].odometry, index=3)
    assert [p.id for p in OdometryWindow(1.0).select(tmap, q)] == ["p0"]
    assert [p.id for p in OdometryWindow(3.0).select(tmap, q)] == ["p0", "p1"]
    assert [p.id for p in OdometryWindow(1.0).select(tmap, q, exclude={"p0"})] == []
    # no odometry: every place is tried
    assert len(OdometryWindow(1.0).select(tmap, Query(feats[3]))) == 3
    assert [p.id for p in AllPlaces().select(tmap, q, exclude={"p1"})] == ["p0", "p2"]
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="window"):
            OdometryWindow(bad)


def test_gate_strategies(corridor):
    scans, feats, tmap = corridor
    assert within_gate(Pose2D(0.0, 0.399, 0.099), Pose2D(), 0.4, 0.1)
    assert not within_gate(Pose2D(0.0, 0.41, 0.0), Pose2D(), 0.4, 0.1)
    assert not within_gate(Pose2D(0.0, 0.0, -0.11), Pose2D(), 0.4, 0.1)
    assert [type(make_gate(g, tmap)) for g in GATES] == [OdometryGate, AnchoredGate, NoGate,
                                                         MutualGate]
    g = MutualGate(min_support=2)
    assert make_gate(g) is g
    with pytest.raises(ValueError, match="gate must be one of"):
        make_gate("bogus")
    with pytest.raises(ValueError, match="needs the map"):
        make_gate("anchored")
    with pytest.raises(ValueError, match="min_support"):
        MutualGate(min_support=0)
    # the odometry gate passes what agrees with the prediction, whatever N says
    matcher = get_matcher("triad", min_matches=4)
    off = scans[3].odometry @ Pose2D(0.0, 1.0, 0.0)
    for odo, ok in ((scans[3].odometry, True), (off, False)):
        pms = Recogniser(tmap, matcher, gate="odometry").recognise(feats[3], odometry=odo)
        p0 = pms[0]
        assert p0.candidate and bool(p0) is ok
        assert OdometryGate().passes(p0, matcher.acceptance) is ok
        assert NoGate().passes(p0, matcher.acceptance)
    # mutual with two supporters needed: three places in view, all agree
    pms = Recogniser(tmap, matcher, gate=MutualGate(min_support=2)).recognise(feats[6])
    assert [bool(pm) for pm in pms] == [pm.candidate for pm in pms]


def test_anchored_gate_state_is_reset_between_runs(corridor):
    scans, feats, tmap = corridor
    rec = Recogniser(tmap, get_matcher("triad"), gate="anchored")
    first = rec.run(scans, feats)
    assert rec.gate.anchor.anchor is not None  # it anchored on a recognition
    again = rec.run(scans, feats)
    assert [_summary(a) for a in first] == [_summary(b) for b in again]
    rec.reset()
    assert rec.gate.anchor.anchor is None


# ---- package layout --------------------------------------------------------------------------
def _import_graph(pkg_root: Path) -> dict[str, set[str]]:
    """Static import graph of the package (every import statement, also inside functions)."""
    mods: dict[str, tuple[Path, bool]] = {}
    for p in (pkg_root / "mcsmatch").rglob("*.py"):
        parts = list(p.relative_to(pkg_root).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        mods[".".join(parts[:-1] if is_pkg else parts)] = (p, is_pkg)
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for name, (path, is_pkg) in mods.items():
        base = name.split(".") if is_pkg else name.split(".")[:-1]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    head = base[: len(base) - (node.level - 1)]
                    mod = ".".join(head + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                targets = [mod + "." + a.name if mod + "." + a.name in mods else mod
                           for a in node.names]
            graph[name].update(t for t in targets if t in mods and t != name)
    return graph


def test_no_import_cycle_through_recognition_or_evaluation():
    import networkx as nx

    g = nx.DiGraph(_import_graph(ROOT))
    g.add_nodes_from(_import_graph(ROOT))
    mine = ("mcsmatch.recognition", "mcsmatch.evaluation", "mcsmatch.places",
            "mcsmatch.plotting_eval", "mcsmatch.plotting")
    bad = [c for c in nx.simple_cycles(g) if any(m.startswith(mine) for m in c)]
    assert bad == []
    # the checker does see a cycle when there is one
    g.add_edge("mcsmatch.recognition.maps", "mcsmatch.recognition.recogniser")
    assert any("mcsmatch.recognition.maps" in c for c in nx.simple_cycles(g))


def test_library_code_never_selects_a_matplotlib_backend():
    offenders = []
    for p in (ROOT / "mcsmatch").rglob("*.py"):
        if "cli" in p.relative_to(ROOT).parts:
            continue
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr == "use" and isinstance(node.func.value, ast.Name)
                    and node.func.value.id in ("matplotlib", "mpl")):
                offenders.append(str(p.relative_to(ROOT)))
    assert offenders == []


def test_writing_figures_leaves_the_callers_backend_and_pyplot_alone(tmp_path):
    code = f"""
import sys, matplotlib
matplotlib.use("svg")
from mcsmatch.evaluation import evaluate_run, write_results
from mcsmatch.recognition import TopologicalMap
from mcsmatch.synthetic import random_scene
from mcsmatch.scan import Scan
from mcsmatch.geometry import Pose2D
sc = random_scene(12, rng=1)
scans = [Scan.from_fov([1.0, 2.0], true_pose=Pose2D(0.1 * i, 0, 0), odometry=Pose2D(0.1 * i, 0, 0),
                       index=i) for i in range(3)]
feats = [sc.ref, sc.query, sc.ref]
tmap = TopologicalMap.from_run(scans, [0], features=feats)
evs = evaluate_run(scans, tmap, "triad", features=feats)
w = write_results(evs, {str(tmp_path)!r}, tmap=tmap, scans=scans)
assert matplotlib.get_backend() == "svg", matplotlib.get_backend()
assert "matplotlib.pyplot" not in sys.modules
print(sorted(w))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=str(ROOT), timeout=120)
    assert out.returncode == 0, out.stderr
    assert "fig10_within_gate" in out.stdout
    assert (tmp_path / "fig10_within_gate.png").read_bytes()[:4] == b"\x89PNG"


def test_former_module_names_still_import():
    import mcsmatch.evaluation as ev
    import mcsmatch.places as places
    import mcsmatch.plotting_eval as pe

    assert places.TopologicalMap is TopologicalMap and places.Place is Place
    assert callable(ev.evaluate_run) and callable(pe.plot_map)
    assert set(places.__all__) <= set(dir(places)) and set(pe.__all__) <= set(dir(pe))
