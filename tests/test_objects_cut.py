"""Object models cut out of a scan (issue 11 item 5: models "cut out of a real scan")."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mcsmatch.detection import detect_objects
from mcsmatch.geometry import Pose2D
from mcsmatch.objects import ModelDatabase, ModelFormatError, default_database, model_from_readings
from mcsmatch.simulator import World, render_scan

DB = default_database()


def _box_scan(model, at, rng=0):
    segs, circles = model.primitives(at)
    return render_scan(World(walls=segs, circles=circles, circle_labels=("x",) * len(circles)),
                       Pose2D(), rng=rng)


def _readings_near(scan, at, radius=0.45):
    pts = scan.points()
    return pts[np.hypot(pts[:, 0] - at.x, pts[:, 1] - at.y) < radius]


@pytest.mark.parametrize("name", ["pillar", "bin"])
def test_a_box_seen_across_a_corner_gives_its_own_rectangle(name):
    true = DB[name]
    sides = np.ptp(true.polygons[0], axis=0)
    # two faces towards the sensor at moderate angles (a face seen at a grazing angle is
    # sampled too sparsely to place its end to 3 cm)
    for at in (Pose2D(2.0, 0.0, 0.785), Pose2D(1.6, 0.5, 1.1)):
        for rng in range(3):
            m = model_from_readings(_readings_near(_box_scan(true, at, rng), at), "cut")
            got = np.sort(np.ptp(m.polygons[0], axis=0))
            assert np.all(np.abs(got - np.sort(sides)) < 0.03), (at, rng, got)
            assert m.symmetry == true.symmetry


def test_the_cut_model_is_detected_where_the_object_stands_in_another_scan():
    # cut from one view of a pillar, the model finds the same pillar seen from elsewhere (an
    # other pose, other noise); beside the built-in bin, a bin is still a bin
    seen = Pose2D(2.0, 0.0, 0.785)
    cut = model_from_readings(_readings_near(_box_scan(DB["pillar"], seen), seen), "cut_pillar")
    db = ModelDatabase((cut,))
    at = Pose2D(3.2, -0.8, 2.2)
    found = detect_objects(_box_scan(DB["pillar"], at, rng=5), db)
    assert found and found[0].model == "cut_pillar"
    assert math.hypot(found[0].pose.x - at.x, found[0].pose.y - at.y) < 0.05
    both = ModelDatabase((cut, DB["bin"]))
    assert [d.model for d in detect_objects(_box_scan(DB["bin"], at, rng=5), both)] == ["bin"]
    assert [d.model for d in detect_objects(_box_scan(DB["pillar"], at, rng=5), both)] == [
        "cut_pillar"]


def test_one_face_or_too_few_readings_is_a_clear_error():
    face = np.column_stack([np.full(12, 2.0), np.linspace(-0.2, 0.2, 12)])
    face[:, 0] += np.random.default_rng(0).normal(0.0, 0.01, 12)
    with pytest.raises(ModelFormatError, match="one face"):
        model_from_readings(face, "wall")
    with pytest.raises(ModelFormatError, match="3 readings"):
        model_from_readings(face[:3], "few")
    with pytest.raises(ModelFormatError, match="0 readings"):
        model_from_readings(np.full((6, 2), np.nan), "none")
