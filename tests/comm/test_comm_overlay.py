import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from callwm.bev.frame import CHANNEL_INDEX, CHANNELS, BevFrame
from callwm.comm.message import quantise_waypoints
from callwm.comm.overlay import Overlay, pixel_transforms

FRAME = BevFrame(size=128, meters=32.0, ego_offset=12.0)
SHARED, SEEN, INTENT = CHANNEL_INDEX["shared"], CHANNEL_INDEX["seen"], CHANNEL_INDEX["intentions"]


def box(frame, centre, yaw, ego_pos, ego_yaw, length=4.6, width=2.0):
    """A vehicle box rasterised in an ego's frame (the expected pixels)."""
    c, s = np.cos(yaw), np.sin(yaw)
    half = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * [length / 2, width / 2]
    corners = centre + half @ np.array([[c, s], [-s, c]])
    uv = frame.world_to_pixel(corners, np.asarray(ego_pos, float), np.asarray(ego_yaw, float))
    img = np.zeros((frame.size, frame.size), np.uint8)
    cv2.fillPoly(img, [np.round(uv * 16).astype(np.int32)], 255, shift=4)
    return img


def iou(a, b):
    a, b = a > 0, b > 0
    return (a & b).sum() / (a | b).sum()


@pytest.mark.parametrize(
    "sender,receiver",
    [
        ((10.0, 0.0, 0.0), (0.0, 0.0, 0.0)),  # straight ahead
        ((-3.0, 6.0, 2.0), (1.0, -2.0, np.pi / 2)),  # rotated frames
        ((105.0, 48.0, -0.7), (100.0, 50.0, 0.4)),
    ],
)
def test_decoded_vehicle_lands_on_the_right_receiver_pixels(sender, receiver):
    sp, rp = np.array([sender]), np.array([receiver])
    other = np.array([sender[0] + 3.0 * np.cos(sender[2]), sender[1] + 3.0 * np.sin(sender[2])])
    # the sender's layer: itself and a car 3 m ahead of it, in its own frame
    layer = box(FRAME, sp[0, :2], sender[2], sp[0, :2], sender[2]) | box(
        FRAME, other, sender[2] + 0.3, sp[0, :2], sender[2]
    )
    bev = np.zeros((1, len(CHANNELS), 128, 128), np.uint8)
    out = Overlay(FRAME).draw(bev, rp, np.array([[True]]), sp, layer[None])
    expected = box(FRAME, sp[0, :2], sender[2], rp[0, :2], receiver[2]) | box(
        FRAME, other, sender[2] + 0.3, rp[0, :2], receiver[2]
    )
    assert expected.sum() > 0
    assert iou(out[0, SHARED], expected) > 0.85
    others = [i for i in range(len(CHANNELS)) if i != SHARED]
    assert not out[0, others].any()


def test_shared_is_not_written_where_the_receiver_sees_directly():
    sp, rp = np.array([[8.0, 0.0, 0.0]]), np.zeros((1, 3))
    layer = box(FRAME, sp[0, :2], 0.0, sp[0, :2], 0.0)
    bev = np.zeros((1, len(CHANNELS), 128, 128), np.uint8)
    bev[0, SEEN, :, :64] = 255  # the receiver sees the left half
    out = Overlay(FRAME).draw(bev, rp, np.array([[True]]), sp, layer[None])
    assert out[0, SHARED, :, 64:].any()
    assert not out[0, SHARED, :, :64].any()
    assert np.array_equal(out[0, SEEN], bev[0, SEEN])


def test_only_accepted_messages_are_fused():
    sp = np.array([[8.0, 0.0, 0.0], [0.0, 5.0, 0.0]])
    layers = np.stack([box(FRAME, p[:2], 0.0, p[:2], 0.0) for p in sp])
    bev = np.zeros((2, len(CHANNELS), 128, 128), np.uint8)
    rp = np.zeros((2, 3))
    out = Overlay(FRAME).draw(bev, rp, np.array([[True, False], [False, False]]), sp, layers)
    assert iou(out[0, SHARED], box(FRAME, sp[0, :2], 0.0, rp[0, :2], 0.0)) > 0.85
    assert not out[1].any()


def seg_dist(p, a, b):
    """Distance of points p (P, 2) to the segment a-b."""
    t = np.clip(((p - a) @ (b - a)) / max((b - a) @ (b - a), 1e-12), 0, 1)
    return np.linalg.norm(p - (a + t[:, None] * (b - a)), axis=1)


def test_received_waypoints_drawn_into_intentions():
    sender = np.array([[20.0, 3.0, 0.2]])
    route = sender[0, :2] + np.arange(1, 6)[:, None] * np.array([np.cos(0.2), np.sin(0.2)]) * 3.0
    cells, n = quantise_waypoints(FRAME, route[None], np.ones((1, 5), bool), sender)
    assert n.tolist() == [5]
    receiver = np.array([[18.0, 0.0, 0.1]])
    bev = np.zeros((1, len(CHANNELS), 128, 128), np.uint8)
    out = Overlay(FRAME).draw(bev, receiver, np.array([[True]]), sender, None, cells, n)
    img = out[0, INTENT]
    path = np.concatenate([sender[:, :2], route])
    uv = FRAME.world_to_pixel(path, receiver[0, :2], receiver[0, 2])
    assert ((uv >= 0) & (uv < 128)).all()
    for u, v in uv:  # every waypoint is on the drawn path
        assert img[int(v), int(u)] == 255
    # and every drawn pixel lies on the path (0.5 m stroke = 2 px, 0.25 m grid cells)
    rows, cols = np.nonzero(img)
    px = np.column_stack([cols + 0.5, rows + 0.5])
    d = np.min([seg_dist(px, uv[i], uv[i + 1]) for i in range(len(uv) - 1)], axis=0)
    assert d.max() < 2.5
    assert not out[0, SHARED].any()


def test_waypoints_outside_the_window_are_left_out():
    sender = np.array([[0.0, 0.0, 0.0]])
    pts = np.array([[[5.0, 0.0], [30.0, 0.0], [-20.0, 0.0], [10.0, 1.0]]])  # 30 m ahead is out
    cells, n = quantise_waypoints(FRAME, pts, np.array([[True, True, True, False]]), sender)
    assert n.tolist() == [1]
    assert cells[0, 0].tolist() == [64, 128 - 17 * 4]
    assert not cells[0, 1:].any()


def test_senders_whose_window_cannot_reach_the_receiver_are_skipped():
    # identical result whether or not a far sender (and its path) is accepted
    sp = np.array([[8.0, 0.0, 0.0], [300.0, 0.0, np.pi]])
    layers = np.full((2, 128, 128), 255, np.uint8)
    cells = np.zeros((2, 10, 2), int)
    cells[:, :3] = [[64, 40], [64, 30], [64, 20]]
    n = np.array([3, 3])
    bev = np.zeros((1, len(CHANNELS), 128, 128), np.uint8)
    overlay = Overlay(FRAME)
    near = overlay.draw(bev, np.zeros((1, 3)), np.array([[True, False]]), sp, layers, cells, n)
    both = overlay.draw(bev, np.zeros((1, 3)), np.array([[True, True]]), sp, layers, cells, n)
    assert np.array_equal(near, both) and near[0, SHARED].any()


@settings(max_examples=50, deadline=None)
@given(
    st.tuples(*[st.floats(-200, 200)] * 2, st.floats(-7, 7)),
    st.tuples(*[st.floats(-200, 200)] * 2, st.floats(-7, 7)),
    st.integers(0, 127),
    st.integers(0, 127),
)
def test_pixel_transform_maps_pixel_centres_like_the_frame(sender, receiver, row, col):
    sp, rp = np.array([sender]), np.array([receiver])
    mat = pixel_transforms(FRAME, sp, rp)[0, 0]  # (2, 3) on pixel indices
    got = mat @ np.array([col, row, 1.0])
    centre = np.array([col + 0.5, row + 0.5])
    world = FRAME.ego_to_world(FRAME.pixel_to_ego(centre)[None], sp[0, :2], sp[0, 2])
    want = FRAME.world_to_pixel(world, rp[0, :2], rp[0, 2])[0] - 0.5
    assert np.allclose(got, want, atol=1e-6)
