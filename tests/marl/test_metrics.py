import numpy as np
import pytest

from callwm.marl.metrics import MetricsRecorder, occupancy_overlap, pixel_error, pooled_iou


def test_known_collision_count_gives_known_rate():
    rec = MetricsRecorder()
    rng = np.random.default_rng(0)
    hits = 0
    for step in range(50):
        collided = np.zeros(4, bool)
        if step % 10 == 0:
            collided[step % 4] = True
            hits += 1
        rec.add_step(rng.uniform(0, 10, 4), collided, 1000.0)
    m = rec.summary()
    assert m.agent_steps == 200
    assert hits == 5
    assert m.collision_rate == pytest.approx(100 * 5 / 200)
    assert m.bandwidth_mb == pytest.approx(0.001)


def test_known_ttc_series_gives_known_average():
    rec = MetricsRecorder()
    series = [np.array([1.0, 3.0]), np.array([2.0, 10.0]), np.array([4.0])]  # agent left
    for ttc in series:
        rec.add_step(ttc, np.zeros(ttc.shape, bool), 0.0)
    assert rec.summary().avg_ttc == pytest.approx(20.0 / 5)


def test_success_rate_counts_waypoints_not_episodes():
    rec = MetricsRecorder()
    rec.add_episode(10.0, reached=3, planned=4)
    rec.add_episode(-5.0, reached=1, planned=6)
    m = rec.summary()
    assert m.success_rate == pytest.approx(100 * 4 / 10)
    assert m.avg_return == pytest.approx(2.5)
    assert m.episodes == 2
    with pytest.raises(ValueError):
        rec.add_episode(0.0, reached=5, planned=4)


def test_pooled_iou_and_pixel_error():
    true = np.zeros((3, 1, 8, 8))
    true[:2, :, 2:4, 2:4] = 1  # 4 pixels in images 0 and 1; image 2 is empty
    pred = np.zeros((3, 1, 8, 8))
    pred[0, :, 2:4, 2:4] = 1  # exact
    pred[1, :, 2:4, 3:5] = 1  # half overlap: inter 2, union 6
    inter, union = occupancy_overlap(pred, true)
    assert inter.tolist() == [6] and union.tolist() == [10]
    assert pooled_iou(inter, union)[0] == pytest.approx(0.6)
    # an empty image predicted empty adds nothing: predicting nothing scores 0, not 1/3
    i0, u0 = occupancy_overlap(np.zeros_like(true), true)
    assert pooled_iou(i0, u0)[0] == 0.0
    assert pooled_iou(np.zeros(1), np.zeros(1))[0] == 1.0
    a = np.zeros((1, 2, 4, 4), np.uint8)
    b = a.copy()
    b[0, 0, 0, 0] = 255
    assert pixel_error(a, b)[0] == pytest.approx(255 / 32)
