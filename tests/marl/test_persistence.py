import numpy as np

from callwm.bev.frame import BevFrame
from callwm.marl.metrics import occupancy_overlap, pooled_iou
from callwm.marl.persistence import ego_compensated, held

FRAME = BevFrame(size=32, meters=32.0, ego_offset=12.0)  # 1 px per metre


def box_at(world_xy, pose, rows=2, cols=1):
    """A vehicle 2 x ``rows`` m long and 2 x ``cols`` m wide (in the image) at world point
    ``world_xy`` seen from ``pose``: (H, W) in {0, 1}."""
    img = np.zeros((FRAME.size, FRAME.size), np.float32)
    uv = FRAME.world_to_pixel(np.asarray(world_xy, float)[None], pose[:2], pose[2])[0]
    c, r = int(uv[0]), int(uv[1])
    img[max(r - rows, 0) : r + rows, max(c - cols, 0) : c + cols] = 1.0
    return img


def iou(pred, truth):
    return pooled_iou(*occupancy_overlap(pred, truth))


def test_a_static_scene_is_predicted_perfectly_by_holding_it():
    pose = np.array([0.0, 0.0, 0.0])
    last = box_at([8.0, 0.0], pose)[None]
    truth = np.repeat(last[:, None], 5, axis=1)
    assert np.all(iou(held(last, 5), truth) == 1.0)
    compensated = ego_compensated(last, pose[None], np.repeat(pose[None, None], 5, 1), FRAME)
    assert np.all(iou(compensated, truth) == 1.0)


def test_holding_a_scene_the_ego_drives_through_fails_and_compensation_follows_it():
    start = np.array([0.0, 0.0, 0.0])
    future = np.array([[2.0 * (k + 1), 0.0, 0.0] for k in range(4)])  # 2 m a step, straight
    parked = [10.0, 0.0]  # a stopped car ahead: only the ego moves
    last = box_at(parked, start)[None]
    truth = np.stack([box_at(parked, p) for p in future])[None]  # (1, K, H, W)
    hold = iou(held(last, 4), truth)
    assert hold[-1] < 0.2  # 8 m later the held box is far from the car
    comp = iou(ego_compensated(last, start[None], future[None], FRAME), truth)
    assert np.all(comp > 0.99)


def test_compensation_turns_with_the_ego():
    start = np.array([0.0, 0.0, 0.0])
    future = np.array([[0.0, 0.0, np.pi / 2]])  # a quarter turn left, on the spot
    car = [0.0, 6.0]  # to the ego's left at the start: straight ahead after the turn
    last = box_at(car, start, 2, 2)[None]  # square, so that turning it keeps its shape
    truth = box_at(car, future[0], 2, 2)[None, None]
    assert iou(held(last, 1), truth)[0] == 0.0
    assert iou(ego_compensated(last, start[None], future[None], FRAME), truth)[0] > 0.9
