"""Shared fixtures: a seeded generator, the real datasets' location, every registered matcher."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

import mcsmatch.matching as matching  # registers every matcher the package ships

# no per-example deadline: the suite shares its cores (make test runs one worker per core, and CI
# machines are shared), and a 200 ms deadline then fails pure functions for the machine's load
settings.register_profile("mcsmatch", deadline=None)
settings.load_profile("mcsmatch")

DATASETS = Path(__file__).resolve().parents[2] / "shared" / "datasets"
INTEL = DATASETS / "carmen" / "intel-corrected.log.gz"


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture(params=matching.available_matchers())
def matcher_name(request) -> str:
    """The name of each registered matcher in turn: one contract suite, every implementation."""
    return request.param


@pytest.fixture
def intel_path() -> Path:
    if not INTEL.exists():
        pytest.skip(f"real data not found at {INTEL}")
    return INTEL


@pytest.fixture(scope="session")
def back_and_forth_poses() -> list:
    """Poses of a run along the simulated corridor's bottom (y = 2 m): out facing +x from
    x = 8 to 14, a turn there, back facing -x, out again to x = 12, a turn, and a last pass
    facing about -x (170 deg): the places at its first scan and at x = 14 are seen from
    behind and from aside, what learned views are for (tests of learning, recognise, capture)."""
    import math

    from mcsmatch.geometry import Pose2D

    poses = [Pose2D(x, 2.0, 0.0) for x in np.arange(8.0, 14.01, 0.5)]
    poses += [Pose2D(14.0, 2.0, math.radians(a)) for a in (40, 80, 80)]
    poses += [Pose2D(x, 2.0, math.pi) for x in np.arange(13.5, 7.9, -0.5)]
    poses += [Pose2D(8.0, 2.0, 0.0)] + [Pose2D(x, 2.0, 0.0) for x in np.arange(8.5, 12.01, 0.5)]
    poses += [Pose2D(12.0, 2.0, math.radians(a)) for a in (60, 120, 170)]
    poses += [Pose2D(x, 2.0, math.radians(170)) for x in (12.5, 13.0, 13.5, 14.0, 14.5)]
    return poses
