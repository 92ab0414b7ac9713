"""TorchRL's PettingZooWrapper on the fixed cohort, unchanged: specs in group and mask mode,
and rollouts where agents leave one by one (the MAPPO loop is in docs/rl-libraries.md)."""

import pytest

from callwm.config import load_config
from callwm.sim import make_env

pytest.importorskip("torchrl", reason="the rl extra is not installed")

COHORT = load_config("smoke", overrides=["sim.respawn=false", "sim.max_steps=60"])


def _wrap(cfg, observer=None, **mode):
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    return PettingZooWrapper(
        make_env(cfg, observer=observer, seed=0), categorical_actions=True, **mode
    )


def test_group_mode_passes_check_env_specs_and_ends_with_the_first_agent():
    from torchrl.envs.utils import check_env_specs

    env = _wrap(COHORT)
    try:
        check_env_specs(env)
        info = env.observation_spec["agent", "info"]
        assert "reward/safety" in info.keys() and "end" in info.keys()
        td = env.rollout(200)  # stops at the first done
        done = td["next", "agent", "done"]
        assert done[-1].any() and not done[:-1].any()
    finally:
        env.close()


def test_mask_mode_passes_check_env_specs_and_agents_leave_one_by_one():
    from torchrl.envs.utils import check_env_specs

    env = _wrap(COHORT, use_mask=True, done_on_any=False)
    try:
        check_env_specs(env)
        td = env.rollout(200, break_when_any_done=False)  # several episodes
        mask = td["agent", "mask"]
        assert mask.all(-1).any() and (mask.sum(-1) == 1).any()  # a partial cohort
        ignored = td["next", "agent", "info", "ignored_actions"]
        partial = mask.sum(-1) == 1
        assert (ignored[partial][mask[partial]] == 1).all()  # the ended agent's, ignored
        rewards = td["next", "agent", "reward"].squeeze(-1)
        assert (rewards[~mask] == 0).all()
    finally:
        env.close()


def test_mask_mode_with_bev_observations_passes_check_env_specs():
    from torchrl.envs.utils import check_env_specs

    from callwm.bev.observer import make_observer

    cfg = load_config("smoke", overrides=["sim.respawn=false", "setting=local", "bev.size=32"])
    env = _wrap(cfg, make_observer(cfg), use_mask=True, done_on_any=False)
    try:
        check_env_specs(env)
        assert env.observation_spec["agent", "observation"].shape[-3:] == (8, 32, 32)
    finally:
        env.close()
