import numpy as np
import pytest

from callwm.bev.frame import CHANNEL_INDEX, CHANNELS, BevFrame
from callwm.comm.auth import Keyring
from callwm.comm.bev_fusion import fuse_bevs
from callwm.comm.bev_message import LocalBevCodec

FRAME = BevFrame(size=128, meters=32.0, ego_offset=12.0)
EGO, SEEN, SHARED = (CHANNEL_INDEX[c] for c in ("ego", "seen", "shared"))
ROUTE, INTENT = CHANNEL_INDEX["ego_route"], CHANNEL_INDEX["intentions"]


def sender_bev(route=True) -> np.ndarray:
    """(1, C, H, W): a sender's BEV holding a 4 x 2 m vehicle box at its own centre and,
    with ``route``, a one-pixel path 8 m straight ahead of it."""
    bev = np.zeros((1, len(CHANNELS), FRAME.size, FRAME.size), np.uint8)
    (u0, v0), (u1, v1) = FRAME.ego_to_pixel(np.array([[-2.0, 1.0], [2.0, -1.0]]))
    bev[0, SEEN, int(v1) : int(v0), int(u0) : int(u1)] = 255  # rows: forward is up
    if route:
        (u, v_end), (_, v_start) = FRAME.ego_to_pixel(np.array([[10.0, 0.0], [2.0, 0.0]]))
        bev[0, ROUTE, int(v_end) : int(v_start), int(u)] = 255
    return bev


def box_pixels(centre_fwd: float, centre_left: float, length: float, width: float):
    """The (rows, cols) slices of a box in the receiver's frame, centre in ego metres."""
    (u0, v0), (u1, v1) = FRAME.ego_to_pixel(
        np.array(
            [
                [centre_fwd - length / 2, centre_left + width / 2],
                [centre_fwd + length / 2, centre_left - width / 2],
            ]
        )
    )
    return slice(round(v1), round(v0)), slice(round(u0), round(u1))


def through_the_wire(masks: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The sender's masks and pose as a receiver decodes them from a signed message."""
    codec = LocalBevCodec(FRAME.size, Keyring("hmac", 16))
    payloads = codec.encode(np.array([5]), np.array([1]), np.array([100]), pose, masks)
    out, idx, rejected = codec.decode(payloads)
    assert idx.tolist() == [0] and not rejected
    return out.masks, out.pose


@pytest.mark.parametrize("receiver_yaw", [0.0, np.pi / 2, -2.0])
def test_a_fused_bev_lands_where_its_sender_stands(receiver_yaw):
    """A sender 8 m ahead of the receiver, its vehicle at its own centre: the receiver's
    shared channel holds that vehicle 8 m ahead, and nothing else."""
    receiver = np.array([[30.0, -4.0, receiver_yaw]])
    heading = np.array([np.cos(receiver_yaw), np.sin(receiver_yaw)])
    sender = np.array([[*(receiver[0, :2] + 8.0 * heading), receiver_yaw]])
    masks, pose = through_the_wire(sender_bev(), sender)
    bev = np.zeros((1, len(CHANNELS), FRAME.size, FRAME.size), np.uint8)
    out = fuse_bevs(FRAME, bev, receiver, pose.astype(float), masks)
    shared = out[0, SHARED] > 0
    rows, cols = box_pixels(8.0, 0.0, 4.0, 2.0)
    expected = np.zeros_like(shared)
    expected[rows, cols] = True
    assert (shared & expected).sum() >= 0.9 * expected.sum()
    assert (shared & ~expected).sum() <= 0.1 * expected.sum()  # a resampled edge at most
    # the path: from 10 m to 18 m ahead of the receiver, on its centre line
    intent = np.flatnonzero(out[0, INTENT].any(axis=1))  # rows holding the path
    (_, top), (_, bottom) = FRAME.ego_to_pixel(np.array([[18.0, 0.0], [10.0, 0.0]]))
    assert abs(intent.min() - top) <= 1 and abs(intent.max() + 1 - bottom) <= 1
    assert np.array_equal(out[0, :SHARED], bev[0, :SHARED])  # nothing else changed


def test_a_rotated_sender_lands_rotated_and_what_the_receiver_sees_is_not_shared():
    receiver = np.array([[0.0, 0.0, 0.0]])
    sender = np.array([[8.0, 0.0, np.pi / 2]])  # 8 m ahead, facing left
    bev = np.zeros((1, len(CHANNELS), FRAME.size, FRAME.size), np.uint8)
    out = fuse_bevs(FRAME, bev, receiver, sender, sender_bev(route=False))
    rows, cols = box_pixels(8.0, 0.0, 2.0, 4.0)  # its 4 m length now across
    expected = np.zeros((FRAME.size, FRAME.size), bool)
    expected[rows, cols] = True
    shared = out[0, SHARED] > 0
    assert (shared & expected).sum() >= 0.9 * expected.sum()
    assert (shared & ~expected).sum() <= 0.1 * expected.sum()
    seen = bev.copy()
    seen[0, SEEN, rows, cols] = 255  # the receiver sees it itself
    assert not fuse_bevs(FRAME, seen, receiver, sender, sender_bev(route=False))[0, SHARED].any()


def test_only_accepted_and_reachable_senders_are_fused():
    receivers = np.array([[0.0, 0.0, 0.0], [500.0, 0.0, 0.0]])
    sender = np.array([[8.0, 0.0, 0.0]])
    bev = np.zeros((2, len(CHANNELS), FRAME.size, FRAME.size), np.uint8)
    out = fuse_bevs(FRAME, bev, receivers, sender, sender_bev())
    assert out[0, SHARED].any() and not out[1, SHARED].any()  # the far one cannot see it
    refused = fuse_bevs(FRAME, bev, receivers, sender, sender_bev(), np.zeros((2, 1), bool))
    assert np.array_equal(refused, bev)
