"""Confirmation of a recognition by a neighbouring scan (mcsmatch.recognition.confirmation)."""

from __future__ import annotations

import math

import pytest

from mcsmatch.geometry import Pose2D
from mcsmatch.recognition.confirmation import confirmed

# the robot drives along x, 0.5 m per scan, turning a little
ODO = [Pose2D(0.5 * i, 0.0, 0.05 * i) for i in range(10)]
LEN = [0.5 * i for i in range(10)]
PLACE = Pose2D(1.0, 0.5, 0.3)  # the place's pose in the odometry frame


def _truth(i: int) -> Pose2D:
    return PLACE.inv() @ ODO[i]


def test_consistent_neighbours_confirm_each_other_and_a_lone_or_wrong_one_is_not():
    wrong = _truth(4) @ Pose2D(1.5, 0.0, 0.0)  # slid 1.5 m along the corridor
    turned = _truth(6) @ Pose2D(0.0, 0.0, 0.4)
    scans = [1, 2, 4, 6, 9]
    T = [_truth(1), _truth(2), wrong, turned, _truth(9)]
    ok = confirmed(scans, ["p"] * 5, T, LEN, ODO)
    # 1 and 2 agree; 4 is off by 1.5 m, 6 by 0.4 rad; 9 has no right neighbour within 3 m
    assert ok.tolist() == [True, True, False, False, False]
    # two scans 3.5 m of path apart confirm only with a longer neighbourhood
    assert not confirmed([2, 9], ["p", "p"], [_truth(2), _truth(9)], LEN, ODO).any()
    assert confirmed([2, 9], ["p", "p"], [_truth(2), _truth(9)], LEN, ODO, distance=3.5).all()


def test_another_place_or_no_odometry_does_not_confirm():
    assert not confirmed([1, 2], ["p", "q"], [_truth(1), _truth(2)], LEN, ODO).any()
    blind = list(ODO)
    blind[2] = None
    assert not confirmed([1, 2], ["p", "p"], [_truth(1), _truth(2)], LEN, blind).any()
    assert not confirmed([1, 2], ["p", "p"], [_truth(1), None], LEN, ODO).any()
    assert confirmed([], [], [], LEN, ODO).shape == (0,)


def test_tolerances_are_the_documented_ones():
    for shift, turn, expect in ((0.45, 0.0, True), (0.55, 0.0, False),
                                (0.0, 0.29, True), (0.0, 0.31, False)):
        T = [_truth(3), _truth(4) @ Pose2D(shift, 0.0, turn)]
        assert confirmed([3, 4], ["p", "p"], T, LEN, ODO).all() == expect, (shift, turn)


def test_bad_input_is_a_clear_error():
    with pytest.raises(ValueError, match=">= 0"):
        confirmed([1], ["p"], [_truth(1)], LEN, ODO, distance=-1.0)
    with pytest.raises(ValueError, match=">= 0"):
        confirmed([1], ["p"], [_truth(1)], LEN, ODO, max_turn=math.nan)
    with pytest.raises(ValueError, match="same length"):
        confirmed([1, 2], ["p"], [_truth(1)], LEN, ODO)
