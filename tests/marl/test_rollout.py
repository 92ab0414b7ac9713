import dataclasses

import numpy as np
import pytest

from callwm.dreamer.replay import Replay
from callwm.marl.rollout import AgentSlots, model_view
from callwm.marl.runtime import build_runtime


def test_slots_reuse_freed_streams():
    slots = AgentSlots(2)
    assert slots.assign("agent_0") == 0
    assert slots.assign("agent_1") == 1
    with pytest.raises(RuntimeError):
        slots.assign("agent_2")
    assert slots.release("agent_0") == 0
    assert slots.assign("agent_2") == 0


def test_model_view_keeps_masks_binary():
    img = np.zeros((1, 2, 8, 8), np.uint8)
    img[0, 0, :4, :4] = 255
    img[0, 1, 0, 0] = 255  # a quarter of one output pixel: below half, dropped
    small = model_view(img, 4)
    assert small.shape == (1, 2, 4, 4) and small.dtype == np.uint8
    assert (small[0, 0, :2, :2] == 255).all() and small[0, 0, 2:].max() == 0
    assert small[0, 1].max() == 0
    assert np.array_equal(model_view(img, 8), img)


def test_rollout_streams_respect_agent_lives(smoke_cfg):
    cfg = smoke_cfg
    rt = build_runtime(cfg, seed=3)
    replay = Replay(cfg.sim.agents, 4000, rt.rollout.obs.shape[1:])
    rt.rollout.on_step(lambda batch: batch.add_to(replay))
    taps = []
    rt.rollout.on_step(lambda batch: taps.extend(batch.is_first.tolist()))
    ended = 0
    try:
        for _ in range(120):  # crosses the 100-step time limit once
            ended += len(rt.rollout.step(random=True).episode_returns)
    finally:
        rt.close()
    n = int(replay.count.max())
    firsts = replay.data["is_first"][:, :n]
    terminal = replay.data["is_terminal"][:, :n]
    assert firsts[:, 0].all()  # every stream starts with a first step
    for s in range(cfg.sim.agents):
        k = int(replay.count[s])
        after_end = np.flatnonzero(terminal[s, : k - 1]) + 1
        assert firsts[s, after_end].all()  # a new life after every terminal step
        assert not (firsts[s, :k] & terminal[s, :k]).any()
    assert int(replay.count.sum()) == len(taps)  # every observation went to replay once
    assert int(firsts.sum()) == sum(taps)
    # lives started = lives ended (incl. the time-limit truncation) + lives still running
    assert sum(taps) == ended + int(rt.rollout.live.sum())
    assert ended >= cfg.sim.agents  # at least the truncation at the time limit


def test_prefill_holds_each_random_action_for_prefill_hold_steps(smoke_cfg):
    cfg = dataclasses.replace(
        smoke_cfg,
        sim=dataclasses.replace(smoke_cfg.sim, vehicles=0, agent_speed=0.0, lane_changes=0),
        train=dataclasses.replace(smoke_cfg.train, prefill_hold=5),
    )
    rt = build_runtime(cfg, seed=3)
    chosen = []
    try:
        for _ in range(20):
            chosen.append(rt.rollout.choose(explore=True, random=True))
    finally:
        rt.close()
    chosen = np.array(chosen)  # (20, A): the agents never step, so no slot is renewed
    assert (chosen.reshape(4, 5, -1) == chosen[::5][:, None]).all()  # held 5 steps
    assert len({tuple(row) for row in chosen[::5]}) > 1  # then drawn anew


def test_an_episode_on_a_busy_road_starts_with_an_agent_and_steps_on(smoke_cfg):
    """On a busy road every start point can be taken at reset (sim.respawn): the episode
    starts once traffic frees one (episode seed 8 of this two-lane road: after 2.1 s), and
    fewer than sim.agents drive while the others wait for room."""
    cfg = dataclasses.replace(
        smoke_cfg, sim=dataclasses.replace(smoke_cfg.sim, map="two_lane", vehicles=150, agents=4)
    )
    rt = build_runtime(cfg, seed=0)
    rt.rollout.episode_seed = 8
    live = []
    try:
        for _ in range(5):
            rt.rollout.step(explore=False)
            live.append(int(rt.rollout.live.sum()))
    finally:
        rt.close()
    assert 1 <= min(live) and max(live) < 4  # never empty; fewer than sim.agents
