"""The step's pruned pair tests agree with the plain all-pairs definitions."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from callwm.sim.collision import agents_hit, boxes_overlap
from callwm.sim.pairs import agent_view
from callwm.sim.ttc import time_to_collision

coord = st.floats(-12, 12, allow_nan=False)
angle = st.floats(-np.pi, np.pi, allow_nan=False)
side = st.floats(0.5, 6, allow_nan=False)
speed = st.floats(0, 20, allow_nan=False)
vehicle = st.tuples(coord, coord, angle, side, side, speed)
# some vehicles share coordinates, headings or sizes: touching and aligned boxes, equal gaps
fleets = st.lists(vehicle, min_size=1, max_size=12).map(np.array)


def _split(v):
    return v[:, :2], v[:, 2], v[:, 3:5], v[:, 5]


@settings(max_examples=300, deadline=None)
@given(fleets, st.integers(1, 12))
def test_broad_phase_collisions_match_the_exact_test_on_every_pair(v, a):
    a = min(a, len(v))
    pos, yaw, size, _ = _split(v)
    own = np.arange(a)
    exact = boxes_overlap(pos[:a], yaw[:a], size[:a], pos, yaw, size)
    exact[own, own] = False
    view = agent_view(pos[:a], yaw[:a], pos)
    assert np.array_equal(agents_hit(view, size[:a], yaw, size, own), exact.any(axis=1))


def _dense_ttc(pos_a, yaw_a, speed_a, size_a, pos, yaw, speed, size, own, ttc_max):
    """The module docstring's definition over every pair (the former implementation)."""
    c, s = np.cos(yaw_a)[:, None], np.sin(yaw_a)[:, None]
    d = pos[None, :, :] - pos_a[:, None, :]
    ahead = c * d[..., 0] + s * d[..., 1]
    lateral = -s * d[..., 0] + c * d[..., 1]
    gap = ahead - (size_a[:, None, 0] + size[None, :, 0]) / 2
    corridor = (ahead > 0) & (np.abs(lateral) < (size_a[:, None, 1] + size[None, :, 1]) / 2)
    corridor[np.arange(len(own)), own] = False
    closing = speed_a[:, None] - speed[None, :] * np.cos(yaw[None, :] - yaw_a[:, None])
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(corridor & (closing > 0), np.maximum(gap, 0.0) / closing, np.inf)
    t = np.where(corridor & (gap <= 0), 0.0, t)
    ttc = np.minimum(t.min(axis=1, initial=np.inf), ttc_max)
    closes = (corridor & ((closing > 0) | (gap <= 0))).any(axis=1)
    return ttc, closes, np.where(corridor, gap, np.inf).min(axis=1, initial=np.inf)


@settings(max_examples=300, deadline=None)
@given(fleets, st.integers(1, 12), st.floats(0.5, 20))
def test_corridor_pairs_give_the_all_pairs_ttc_and_leader_gap(v, a, ttc_max):
    a = min(a, len(v))
    pos, yaw, size, sp = _split(v)
    own = np.arange(a)
    args = (pos[:a], yaw[:a], sp[:a], size[:a], pos, yaw, sp, size, own, ttc_max)
    ttc, closes, gap = time_to_collision(*args)
    ref_ttc, ref_closes, ref_gap = _dense_ttc(*args)
    assert np.array_equal(ttc, ref_ttc) and np.array_equal(gap, ref_gap)
    assert np.array_equal(closes, ref_closes)
