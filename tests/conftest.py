"""Shared fixtures: a seeded generator, the real datasets' location, every registered matcher."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import mcsmatch.matching as matching  # registers every matcher the package ships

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
