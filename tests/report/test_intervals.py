"""The report's 95 % intervals against distributions whose answer is known."""

import numpy as np
import pytest

from callwm.report.intervals import Interval, episode_interval, run_interval, seed_interval


def _bernoulli(rng, p: float, n: int) -> dict:
    """n episodes of one waypoint each, reached with probability p."""
    hit = rng.random(n) < p
    return {
        "reached": hit.astype(int).tolist(),
        "planned": [1] * n,
        "returns": rng.normal(5.0, 2.0, n).tolist(),
        "steps": [100] * n,
        "collided": (~hit).tolist(),
    }


def test_success_interval_matches_the_binomial_and_covers_the_truth():
    rng = np.random.default_rng(1)
    n, p = 400, 0.7
    covered, widths = 0, []
    for _ in range(40):
        iv = episode_interval([_bernoulli(rng, p, n)], "success_rate")
        covered += iv.low <= 100 * p <= iv.high
        widths.append(iv.high - iv.low)
    half = 100 * 1.96 * np.sqrt(p * (1 - p) / n)  # the normal approximation: 4.5 points
    assert np.mean(widths) == pytest.approx(2 * half, rel=0.1)
    assert covered >= 34  # 95 % nominal coverage: at least 85 % of 40 draws


def test_return_and_collision_intervals_over_episodes():
    rng = np.random.default_rng(2)
    rec = _bernoulli(rng, 0.9, 2000)
    ret = episode_interval([rec], "avg_return")
    assert ret.low < 5.0 < ret.high and ret.high - ret.low == pytest.approx(0.175, rel=0.15)
    hit = episode_interval([rec], "collision_rate")  # 10 % of episodes over 100 steps each
    assert hit.low < 0.1 < hit.high


def test_seeds_that_disagree_widen_the_interval_and_pairing_cancels_them():
    rng = np.random.default_rng(3)
    a = [_bernoulli(rng, p, 300) for p in (0.3, 0.5, 0.7, 0.9)]
    alone = episode_interval(a[:1], "success_rate")
    pooled = episode_interval(a, "success_rate")
    assert pooled.high - pooled.low > 3 * (alone.high - alone.low)
    same = episode_interval(a, "success_rate", minus=a)
    assert same.mean == 0.0 and same.low < 0 < same.high and same.high - same.low < 15


def test_seed_interval_of_plain_values():
    assert seed_interval([None]) is None
    assert seed_interval([2.0, None]) == Interval(2.0, 2.0, 2.0)
    iv = seed_interval([1.0, 2.0, 3.0, 4.0])
    assert iv.mean == 2.5 and 1.0 <= iv.low < 2.5 < iv.high <= 4.0
    assert iv.cell(1) == f"2.5 [{iv.low:.1f}, {iv.high:.1f}]"
    # runs without episode records fall back to their values over seeds
    assert run_interval([{"success_rate": 60.0}], "success_rate").cell(1) == "60.0"
