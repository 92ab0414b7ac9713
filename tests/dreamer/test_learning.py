"""Learning tests on tiny synthetic tasks (XS model, 16x16 images)."""

import numpy as np
import pytest
import torch

from callwm.config import ModelConfig
from callwm.dreamer.replay import Replay
from callwm.dreamer.trainer import Trainer

from .tasks import LAMP_ACTION, MOVES, lamp_frames, moving_boxes


def open_loop_error(trainer, images, actions, context=5, k=10):
    """Mean squared error of the k-step open-loop prediction after ``context`` frames."""
    n = images.shape[0]
    out = trainer.wm.open_loop(
        torch.as_tensor(images[:, :context]),
        torch.as_tensor(actions[:, :context]),
        torch.zeros(n, context, dtype=torch.bool),
        torch.as_tensor(actions[:, context : context + k]),
    )
    truth = torch.as_tensor(images[:, context : context + k]).float() / 255
    return float(((out["image"] - truth) ** 2).mean())


@pytest.mark.slow
def test_world_model_learns_moving_boxes_open_loop():
    rng = np.random.default_rng(0)
    streams, steps = 16, 200
    images, actions = moving_boxes(rng, streams, steps)
    replay = Replay(streams, streams * steps, images.shape[2:])
    for t in range(steps):
        first = np.full(streams, t == 0)
        replay.add(images[:, t], actions[:, t], np.zeros(streams), first, np.zeros(streams, bool))
    trainer = Trainer(
        ModelConfig(size="XS", image=16, wm_lr=1e-3), channels=2, actions=len(MOVES), seed=0
    )
    test_images, test_actions = moving_boxes(np.random.default_rng(1), 32, 15)
    before = open_loop_error(trainer, test_images, test_actions)
    for _ in range(150):
        trainer.update(replay.sample(16, 16, rng), behavior=False)
    after = open_loop_error(trainer, test_images, test_actions)
    # repeating the last context frame for 10 steps: a model that ignores the motion
    last = test_images[:, 4:5].astype(np.float32) / 255
    copy_last = float(((last - test_images[:, 5:15] / 255) ** 2).mean())
    assert after <= 0.5 * before
    assert after < copy_last


@pytest.mark.slow
def test_actor_critic_learns_to_act_for_reward():
    """Reward comes only from taking the lamp action; a random policy takes it 1/3 of
    the time. Data comes from a random policy; the actor learns in imagination."""
    rng = np.random.default_rng(0)
    streams, steps = 8, 100
    replay = Replay(streams, streams * steps, (1, 16, 16))
    prev = np.zeros(streams, np.int64)
    for t in range(steps):
        reward = (prev == LAMP_ACTION).astype(np.float32)
        first = np.full(streams, t == 0)
        replay.add(lamp_frames(prev), prev, reward, first, np.zeros(streams, bool))
        prev = rng.integers(0, 3, streams)
    cfg = ModelConfig(size="XS", image=16, wm_lr=1e-3, actor_lr=1e-4, critic_lr=1e-4)
    trainer = Trainer(cfg, channels=1, actions=3, seed=0)

    def lamp_rate():
        n = 64
        prev, state, first, hits = np.zeros(n, np.int64), None, np.ones(n, bool), []
        for _ in range(10):
            action, state = trainer.policy_step(lamp_frames(prev), state, prev, first)
            prev, first = action.numpy(), np.zeros(n, bool)
            hits.append(np.mean(prev == LAMP_ACTION))
        return float(np.mean(hits))

    before = lamp_rate()
    for _ in range(40):  # the world model first, so the actor is not fit to noise
        trainer.update(replay.sample(8, 8, rng), behavior=False)
    for _ in range(80):
        trainer.update(replay.sample(8, 8, rng))
    after = lamp_rate()
    assert before < 0.5
    assert after >= 0.8
