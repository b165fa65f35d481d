"""Ego-centric features: bins for poses facing walls at known distances, landmarks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mapkit import make_plan

from pingnav.building.default import default_building
from pingnav.building.model import LANDMARK_TYPES, Landmark, LandmarkType
from pingnav.mdp.features import EgoBins, EgoFeatures


@pytest.fixture(scope="module")
def corridor() -> EgoFeatures:
    """A straight corridor along x, 3.4 m wide (walls at y = +-1.7), 40 m long."""
    lms = [
        Landmark("door", LandmarkType.DOOR, 20.0, 1.5, 1, "door"),
        Landmark("desk", LandmarkType.INFORMATION, 23.0, 0.0, 1, "desk"),
    ]
    plan = make_plan([("a", 0, 0, 1), ("b", 40, 0, 1)], [("a", "b")], width=3.4, landmarks=lms)
    return EgoFeatures(plan)


def _grid(bins: np.ndarray) -> np.ndarray:
    return bins.reshape(8, 3).astype(int)


def test_facing_a_wall_at_1_7_m(corridor: EgoFeatures) -> None:
    # facing +y (north) from the corridor centre: the wall is 1.7 m ahead and behind
    g = _grid(
        corridor.obstacle_bins(np.array([10.0]), np.array([0.0]), np.array([math.pi / 2]), 1)[0]
    )
    assert g[0].tolist() == [0, 1, 1]  # ahead: nothing within 1 m, wall in 1-2 m, beyond
    assert g[4].tolist() == [0, 1, 1]  # behind
    assert g[2].tolist() == [0, 0, 0]  # left is down the corridor (-x): free for 4 m
    assert g[6].tolist() == [0, 0, 0]  # right (+x): free
    assert g[1].tolist() == [0, 1, 1]  # ahead-left diagonal meets the wall at 1.9-4.0 m


def test_wall_within_one_metre(corridor: EgoFeatures) -> None:
    # 0.7 m from the north wall (1 m off centre), facing it
    g = _grid(
        corridor.obstacle_bins(np.array([10.0]), np.array([1.0]), np.array([math.pi / 2]), 1)[0]
    )
    assert g[0].tolist() == [1, 1, 1]
    assert g[4].tolist() == [0, 0, 1]  # south wall 2.7 m behind: only the outer ring


def test_corridor_end_ahead(corridor: EgoFeatures) -> None:
    # facing the closed end of the corridor (x = 41.7 with square caps) from 3.2 m away
    g = _grid(corridor.obstacle_bins(np.array([38.5]), np.array([0.0]), np.array([0.0]), 1)[0])
    assert g[0].tolist() == [0, 0, 1]


def test_rotation_permutes_sectors(corridor: EgoFeatures) -> None:
    x, y = np.array([10.0, 10.0]), np.array([0.3, 0.3])
    a = corridor.obstacle_bins(x, y, np.array([0.0, math.pi / 2]), 1).reshape(2, 8, 3)
    # turning left by 90 deg moves what was in sector k to sector k - 2
    assert np.array_equal(np.roll(a[0], -2, axis=0), a[1])


def test_outside_walkable_space_is_all_occupied(corridor: EgoFeatures) -> None:
    o = corridor.obstacle_bins(np.array([10.0, 500.0]), np.array([5.0, 0.0]), np.zeros(2), 1)
    assert o.all()
    o2 = corridor.obstacle_bins(np.array([10.0]), np.array([0.0]), np.zeros(1), 9)  # no such floor
    assert o2.all()


def test_landmark_bins(corridor: EgoFeatures) -> None:
    lb = corridor.landmark_bins(np.array([20.0]), np.array([0.0]), np.array([0.0]), 1)[0]
    door = LANDMARK_TYPES.index(LandmarkType.DOOR)
    info = LANDMARK_TYPES.index(LandmarkType.INFORMATION)
    # door 1.5 m to the left: sector 2, ring 1; desk 3 m ahead: sector 0, ring 2
    assert set(map(tuple, np.argwhere(lb))) == {(2 * 3 + 1, door), (0 * 3 + 2, info)}
    # facing west, the desk is behind (sector 4), the door on the right (sector 6)
    lb = corridor.landmark_bins(np.array([20.0]), np.array([0.0]), np.array([math.pi]), 1)[0]
    assert set(map(tuple, np.argwhere(lb))) == {(6 * 3 + 1, door), (4 * 3 + 2, info)}


def test_encode_layout_and_dtype(corridor: EgoFeatures) -> None:
    x, y, h = np.array([20.0, 12.0]), np.array([0.0, 0.2]), np.array([0.0, 1.0])
    e = corridor.encode(x, y, h, 1)
    nb = corridor.bins.n_bins
    assert e.shape == (2, corridor.size) and e.dtype == np.float32
    assert np.array_equal(e[:, :nb], corridor.obstacle_bins(x, y, h, 1).astype(np.float32))
    lm = corridor.landmark_bins(x, y, h, 1).reshape(2, -1)
    assert np.array_equal(e[:, nb:], lm.astype(np.float32))


def test_mixed_floor_batch_matches_per_floor_calls() -> None:
    ef = EgoFeatures(default_building())
    x = np.array([5.0, 5.0, 30.0, 12.0])
    y = np.array([0.0, 0.0, 2.0, 0.0])
    h = np.array([0.0, 1.0, -2.0, 0.5])
    f = np.array([-1, 1, 1, 3])
    both = ef.encode(x, y, h, f)
    for i in range(4):
        assert np.array_equal(
            both[i], ef.encode(x[i : i + 1], y[i : i + 1], h[i : i + 1], int(f[i]))[0]
        )


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(2.0, 38.0),
    y=st.floats(-1.0, 1.0),
    h=st.floats(-math.pi, math.pi),
)
def test_obstacle_bins_agree_with_geometry(
    corridor: EgoFeatures, x: float, y: float, h: float
) -> None:
    """A bin well inside free space (all of it > 0.3 m from any wall) is never occupied,
    and a bin whose middle lies well inside a wall is occupied."""
    b = EgoBins()
    o = corridor.obstacle_bins(np.array([x]), np.array([y]), np.array([h]), 1)[0].reshape(8, 3)
    edges = b.ring_edges_m
    for s in range(8):
        for r in range(3):
            angles = h + np.radians(np.linspace(-20, 20, 9)) + s * math.pi / 4
            radii = np.linspace(edges[r] + 0.05, edges[r + 1] - 0.05, 8)
            py = y + np.outer(radii, np.sin(angles))
            px = x + np.outer(radii, np.cos(angles))
            inside_wall = (np.abs(py) > 1.7 + 0.3) | (px > 41.7 + 0.3) | (px < -1.7 - 0.3)
            clear = (np.abs(py) < 1.7 - 0.3) & (px < 41.7 - 0.3) & (px > -1.7 + 0.3)
            if clear.all():
                assert not o[s, r], (s, r)
            mid = inside_wall[len(radii) // 2, 4]
            if mid:
                assert o[s, r], (s, r)


def test_bins_config_is_checked() -> None:
    with pytest.raises(ValueError, match="divide"):
        EgoBins(heading_step_deg=7.0)
    with pytest.raises(ValueError, match="start at 0"):
        EgoBins(ring_edges_m=(0.5, 1.0))
