"""A policy that evaluates as one action is flagged in its testing metrics."""

import numpy as np

from callwm.marl.evaluate import idle_metrics
from callwm.marl.metrics import MetricsRecorder, action_spread
from callwm.marl.runtime import make_trainer
from callwm.progress import progress_bar


def test_a_constant_policy_is_flagged_as_collapsed(smoke_cfg):
    trainer = make_trainer(smoke_cfg, seed=0)
    with progress_bar() as bar:  # every agent keeps its lane and speed: one action
        m = idle_metrics(smoke_cfg, trainer, bar)
    assert m["collapsed"] is True and m["action_share"] == 100.0 and m["action_entropy"] == 0.0


def test_spread_actions_are_not_collapsed_and_the_thresholds_bite():
    rec = MetricsRecorder()
    rng = np.random.default_rng(0)
    for _ in range(50):
        rec.add_step(np.ones(4), np.zeros(4), np.zeros(4), 0.0, rng.integers(15, size=4))
    m = rec.summary()
    assert not m.collapsed and m.action_entropy > 2.0 and m.action_share < 20.0
    # one action in 93 % of steps: flagged, though its entropy is 0.39 nats
    share, entropy = action_spread([7] * 92 + list(range(8)))
    assert share == 93.0 and entropy > 0.3
    rec = MetricsRecorder()
    rec.add_step(np.ones(100), np.zeros(100), np.zeros(100), 0.0, [7] * 92 + list(range(8)))
    assert rec.summary().collapsed
    assert MetricsRecorder().summary().collapsed is False  # no action at all: no verdict
