"""The single-agent Gymnasium env (callwm.sim.make_gym_env) and its registered ids."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import callwm.sim
from callwm.config import load_config

SMOKE = load_config("smoke", overrides=["sim.max_steps=40"])


def test_the_registered_ids_pass_gymnasiums_check_env_on_their_own_road():
    from callwm.sim.gym_env import TASKS

    assert [i for i in gymnasium.registry if i.startswith("callwm/")] == [
        f"callwm/{t}-v0" for t in TASKS
    ]
    env = gymnasium.make("callwm/TwoLane-v0", config=SMOKE)
    try:
        assert env.unwrapped.env.cfg.map == "two_lane" and env.unwrapped.env.cfg.agents == 1
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "libsumo already runs", RuntimeWarning)
            warnings.filterwarnings("ignore", "render_mode='human' has no display")
            check_env(env.unwrapped)  # its render modes through the spec, human included
    finally:
        env.close()


def test_stable_baselines3_check_env_passes():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = callwm.sim.make_gym_env(SMOKE)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # SB3 warns about anything it finds odd
            sb3_checker.check_env(env)
    finally:
        env.close()


def test_an_episode_is_the_egos_and_a_seed_repeats_it():
    env = callwm.sim.make_gym_env(SMOKE)
    try:
        runs = []
        for _ in range(2):
            obs, info = env.reset(seed=3)
            assert env.observation_space.contains(obs) and info["joined"]
            rewards, done = [], False
            while not done:
                obs, r, term, trunc, info = env.step(np.int64(12))
                rewards.append(r)
                done = term or trunc
            assert (info["end"] != 0) == term and len(rewards) <= 40
            runs.append((rewards, obs))
        assert runs[0][0] == runs[1][0] and np.array_equal(runs[0][1], runs[1][1])
        assert len(env.env.world_state.ids) > 1  # the background traffic drives on
    finally:
        env.close()
