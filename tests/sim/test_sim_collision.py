import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from callwm.sim.collision import box_corners, boxes_overlap

coord = st.floats(-8, 8, allow_nan=False)
angle = st.floats(-np.pi, np.pi, allow_nan=False)
side = st.floats(0.5, 6, allow_nan=False)
box = st.tuples(coord, coord, angle, side, side)


def _polygon(b):
    x, y, yaw, length, width = b
    return Polygon(box_corners(np.array([x, y]), np.array(yaw), np.array([length, width])))


@settings(max_examples=400, deadline=None)
@given(box, box)
def test_overlap_matches_polygon_intersection(a, b):
    pa, pb = _polygon(a), _polygon(b)
    inter = pa.intersection(pb).area
    got = boxes_overlap(
        np.array([a[:2]]), np.array([a[2]]), np.array([a[3:]]),
        np.array([b[:2]]), np.array([b[2]]), np.array([b[3:]]),
    )[0, 0]  # fmt: skip
    # skip boxes that only graze each other (within float tolerance of touching)
    if inter > 1e-6:
        assert got
    elif pa.distance(pb) > 1e-6:
        assert not got


@settings(max_examples=50, deadline=None)
@given(st.lists(box, min_size=1, max_size=6), st.lists(box, min_size=1, max_size=6))
def test_pairwise_matrix_is_every_pair(boxes_a, boxes_b):
    a, b = np.array(boxes_a), np.array(boxes_b)
    m = boxes_overlap(a[:, :2], a[:, 2], a[:, 3:], b[:, :2], b[:, 2], b[:, 3:])
    assert m.shape == (len(a), len(b))
    for i, ba in enumerate(boxes_a):
        for j, bb in enumerate(boxes_b):
            single = boxes_overlap(
                np.array([ba[:2]]), np.array([ba[2]]), np.array([ba[3:]]),
                np.array([bb[:2]]), np.array([bb[2]]), np.array([bb[3:]]),
            )[0, 0]  # fmt: skip
            assert m[i, j] == single


def test_corners_of_a_rotated_box():
    c = box_corners(np.array([1.0, 2.0]), np.array(np.pi / 2), np.array([4.0, 2.0]))
    # facing north: front-left corner is 2 m north and 1 m west of the centre
    assert np.allclose(c[0], [0.0, 4.0])
    assert np.allclose(c.mean(axis=0), [1.0, 2.0])
