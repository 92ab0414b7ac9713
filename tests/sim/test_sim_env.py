import warnings

import gymnasium
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import callwm.sim
from callwm.config import SimConfig, load_config
from callwm.sim.env import agent_name, make_env

CFG = SimConfig(vehicles=30, agents=3, max_steps=80)


def test_parallel_api_test_passes():
    env = make_env(CFG)
    try:
        with warnings.catch_warnings():
            # agents leave and join, so not every possible agent is done when none are left
            warnings.filterwarnings("ignore", "No agents present but not all possible_agents")
            parallel_api_test(env, num_cycles=200)
    finally:
        env.close()


def test_seed_test_runs_two_worlds_at_once_through_traci():
    made = []

    def factory():
        made.append(make_env(CFG))
        return made[-1]

    with pytest.warns(RuntimeWarning, match="runs on traci"):
        parallel_seed_test(factory, num_cycles=40)
    assert [e.world.session is None for e in made] == [True, True]


def test_second_env_in_a_process_uses_traci_and_matches_libsumo():
    a, b = make_env(CFG), make_env(CFG)
    try:
        oa, _ = a.reset(seed=4)
        with pytest.warns(RuntimeWarning, match="one env per process"):
            ob, _ = b.reset(seed=4)
        assert (a.world.session.backend, b.world.session.backend) == ("libsumo", "traci")
        for _ in range(30):
            acts = {n: int(n.split("_")[1]) % 15 for n in a.agents}
            ra = a.step(acts)
            rb = b.step(acts)
            assert ra[1] == rb[1] and ra[2] == rb[2]
        assert np.array_equal(a.world_state.pos, b.world_state.pos)
    finally:
        a.close()
        b.close()


def test_rewards_equal_the_sum_of_reported_terms_and_obs_match_the_space():
    env = callwm.sim.make_env(load_config("smoke"))
    rng = np.random.default_rng(0)
    try:
        obs, _ = env.reset(seed=1)
        space = env.observation_space(env.agents[0])
        assert all(space.contains(o) for o in obs.values())
        for _ in range(50):
            obs, rew, term, trunc, info = env.step({n: int(rng.integers(15)) for n in env.agents})
            for n, r in rew.items():
                if "reward_terms" in info[n]:
                    assert np.isclose(r, sum(info[n]["reward_terms"].values()))
                    assert info[n]["vehicle_id"] == int(n.split("_")[1])
            assert set(env.agents) <= set(obs)
            state = env.world_state
            assert set(agent_name(i) for i in state.ids[state.agent_rows]) >= set(env.agents)
    finally:
        env.close()


class CountingObserver:
    """A stand-in BEV observer: one number per agent, its row count in the state."""

    def __init__(self):
        self.resets = 0

    def observation_space(self):
        return gymnasium.spaces.Box(0, 1000, shape=(1,), dtype=np.float32)

    def reset(self, state):
        self.resets += 1

    def observe(self, state):
        return {int(i): np.array([state.n], np.float32) for i in state.ids[state.agent_rows]}


def test_observers_plug_in_and_the_episode_truncates_at_max_steps():
    obs_fn = CountingObserver()
    env = make_env(SimConfig(vehicles=20, agents=2, max_steps=12), observer=obs_fn)
    try:
        obs, _ = env.reset(seed=0)
        assert obs_fn.resets == 1 and all(o[0] == env.world_state.n for o in obs.values())
        for _ in range(12):
            obs, rew, term, trunc, _ = env.step({n: 7 for n in env.agents})
        assert env.agents == [] and all(trunc[n] or term[n] for n in rew)
    finally:
        env.close()


def test_reset_without_seed_continues_the_seed_sequence():
    env = make_env(CFG)
    try:
        env.reset(seed=3)
        first = env.world_state.pos.copy()
        env.reset()
        assert env.world_state.pos.shape != first.shape or not np.allclose(
            env.world_state.pos, first
        )
        env.reset(seed=3)
        assert np.array_equal(env.world_state.pos, first)
    finally:
        env.close()


def test_unknown_map_in_config_fails_before_sumo_starts():
    from callwm.errors import UserError

    with pytest.raises(UserError, match="unknown map"):
        make_env(SimConfig(map="atlantis"))
