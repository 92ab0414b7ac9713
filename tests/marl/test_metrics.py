import numpy as np
import pytest

from callwm.marl.metrics import (
    MetricsRecorder,
    average_precision,
    closing_ttc,
    latent_accuracy,
    occupancy_overlap,
    pixel_error,
    pooled_iou,
    score_counts,
)


def test_known_collision_count_gives_known_rate():
    rec = MetricsRecorder()
    rng = np.random.default_rng(0)
    hits = 0
    for step in range(50):
        collided = np.zeros(4, bool)
        if step % 10 == 0:
            collided[step % 4] = True
            hits += 1
        rec.add_step(rng.uniform(0, 10, 4), np.ones(4, bool), collided, 1000.0)
    m = rec.summary()
    assert m.agent_steps == 200
    assert hits == 5
    assert m.collision_rate == pytest.approx(100 * 5 / 200)
    assert m.bandwidth_mb == pytest.approx(0.001)


def test_known_ttc_series_gives_known_average():
    rec = MetricsRecorder()
    series = [np.array([1.0, 3.0]), np.array([2.0, 10.0]), np.array([4.0])]  # agent left
    for ttc in series:
        rec.add_step(ttc, ttc < 10.0, np.zeros(ttc.shape, bool), 0.0)
    assert rec.summary().avg_ttc == pytest.approx(20.0 / 5)


def test_closing_ttc_leaves_out_the_steps_with_nobody_closing_in():
    rec = MetricsRecorder()
    # agent 0 closes on a car 15 m ahead at 6 m/s (2.5 s), then at 3 m/s (5 s); agent 1
    # follows at the leader's speed (the cap, 10 s, and not closing); agent 2 closes in on
    # a car 195 s away (capped at 10 s, still closing)
    rec.add_step(np.array([2.5, 10.0, 10.0]), np.array([True, False, True]), np.zeros(3, bool), 0)
    rec.add_step(np.array([5.0, 10.0]), np.array([True, False]), np.zeros(2, bool), 0)
    m = rec.summary()
    assert m.avg_ttc_closing == pytest.approx((2.5 + 5.0 + 10.0) / 3)
    assert m.avg_ttc == pytest.approx(37.5 / 5)
    assert closing_ttc(np.array([10.0, 10.0]), np.zeros(2, bool)) is None  # nobody closing
    assert MetricsRecorder().summary().avg_ttc_closing is None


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


def test_latent_accuracy_of_a_perfect_and_a_partly_wrong_prediction():
    rng = np.random.default_rng(0)
    posterior = rng.integers(0, 32, (4, 6, 32))  # (windows, horizons, latents)
    assert np.all(latent_accuracy(posterior.copy(), posterior) == 100.0)
    predicted = posterior.copy()
    predicted[:, 2, :8] = (predicted[:, 2, :8] + 1) % 32  # 8 of 32 wrong at horizon 3
    acc = latent_accuracy(predicted, posterior)
    assert acc.shape == (4, 6)
    assert np.all(acc[:, 2] == 75.0) and np.all(np.delete(acc, 2, axis=1) == 100.0)


def test_occupancy_ap_of_perfect_constant_and_reversed_scores():
    rng = np.random.default_rng(1)
    true = (rng.random((3, 2, 16, 16)) < 0.1).astype(float)  # (B, K, H, W)
    base = true[:, 0].mean()
    # every occupied pixel above every vacant one, even below the IoU's threshold of 0.5
    ranked = np.where(true == 1, 0.3, 0.2)
    assert average_precision(score_counts(ranked, true)) == pytest.approx([1.0, 1.0])
    assert occupancy_overlap(ranked, true)[0].sum() == 0
    constant = np.full(true.shape, 0.7)
    assert average_precision(score_counts(constant, true))[0] == pytest.approx(base)
    # occupied pixels ranked last: every one is found only with all the vacant ones
    assert average_precision(score_counts(1 - true, true))[0] == pytest.approx(base)
    # a known case: scores 0.9 (occupied), 0.8 (vacant), 0.7 (occupied), 0.1 (vacant)
    prob = np.array([0.9, 0.8, 0.7, 0.1]).reshape(1, 1, 2, 2)
    label = np.array([1, 0, 1, 0]).reshape(1, 1, 2, 2)
    assert average_precision(score_counts(prob, label))[0] == pytest.approx((1 + 2 / 3) / 2)
    # counts add over batches; no occupied pixel at all leaves AP undefined
    halves = score_counts(ranked[:1], true[:1]) + score_counts(ranked[1:], true[1:])
    assert np.array_equal(halves, score_counts(ranked, true))
    assert np.isnan(average_precision(score_counts(constant, np.zeros_like(true)))).all()


def test_bandwidth_by_kind_is_the_mean_bytes_of_each_kind_in_mb():
    rec = MetricsRecorder()
    for latent, bev in ((3000.0, 1000.0), (1000.0, 0.0)):
        rec.add_step(np.zeros(2), np.zeros(2, bool), np.zeros(2, bool), latent + bev)
        rec.add_kind_bytes({"latent": latent, "bev": bev})
    m = rec.summary()
    assert m.bandwidth_by_kind == pytest.approx({"latent": 0.002, "bev": 0.0005})
    assert sum(m.bandwidth_by_kind.values()) == pytest.approx(m.bandwidth_mb)
    assert MetricsRecorder().summary().bandwidth_by_kind is None  # one kind: none by kind
