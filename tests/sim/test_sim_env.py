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
                terms = [v for k, v in info[n].items() if k.startswith("reward/")]
                assert len(terms) == 8 and np.isclose(r, sum(terms))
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


COHORT = SimConfig(vehicles=20, agents=3, max_steps=60, respawn=False)


def test_a_fixed_cohort_passes_the_parallel_api_and_seed_tests_without_warnings():
    env = make_env(COHORT)
    try:
        assert env.possible_agents == ["agent_0", "agent_1", "agent_2"]
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # "not all possible_agents are done" included
            parallel_api_test(env, num_cycles=200)
    finally:
        env.close()
    made = []

    def factory():
        made.append(make_env(COHORT))
        return made[-1]

    with pytest.warns(RuntimeWarning, match="runs on traci"):
        parallel_seed_test(factory, num_cycles=40)


def test_a_cohort_starts_complete_and_its_agents_leave_for_good():
    env = make_env(COHORT)
    try:
        env.reset(seed=2)
        assert env.agents == env.possible_agents
        seen, ended = set(env.agents), set()
        while env.agents:
            _, _, term, trunc, _ = env.step(dict.fromkeys(env.agents, 14))  # brake hard, left
            ended |= {n for n in term if term[n] or trunc[n]}
            assert set(env.agents) <= seen - ended
        assert ended == seen
        assert env.world_state.step <= COHORT.max_steps
    finally:
        env.close()


def test_a_cohort_that_cannot_start_complete_is_a_clear_error():
    from callwm.errors import UserError

    env = make_env(SimConfig(vehicles=300, agents=32, section_length=150.0, respawn=False))
    try:
        with pytest.raises(UserError, match="free start point.*lower sim.agents"):
            env.reset(seed=0)
        assert env.world.session is None
    finally:
        env.close()


def test_bad_actions_name_the_agent_and_the_space():
    from gymnasium.error import InvalidAction

    env = make_env(COHORT)
    try:
        env.reset(seed=0)
        for bad, why in ((-1, r"-1; give one in \[0, 15\)"), (15, "15"),
                         (3.7, r"3.7 \(float\)"), ("3", r"'3' \(str\)"), (True, "True")):  # fmt: skip
            with pytest.raises(InvalidAction, match=f"'agent_1' is {why}"):
                env.step({"agent_0": 7, "agent_1": bad})
        with pytest.raises(InvalidAction, match="'agent_9', which is not a live agent"):
            env.step({"agent_9": 7})
        assert env.world.steps == 0  # nothing was simulated
        env.step({"agent_0": np.int64(3), "agent_1": np.array(4), "agent_2": 7})
        assert env.world.steps == 1
    finally:
        env.close()


def test_step_before_reset_and_after_the_end_raises_and_empty_steps_simulate_nothing():
    from gymnasium.error import ResetNeeded

    env = make_env(SimConfig(vehicles=20, agents=2, max_steps=5))
    try:
        with pytest.raises(ResetNeeded, match="call reset"):
            env.step({})
        env.reset(seed=0)
        for _ in range(5):
            live = list(env.agents)
            _, rew, _, trunc, _ = env.step({})
        assert env.agents == [] and set(rew) == set(live) and all(trunc.values())
        assert env.step({}) == ({}, {}, {}, {}, {})
        assert env.world.steps == 5
        with pytest.raises(ResetNeeded, match="episode has ended"):
            env.step({live[0]: 7})
    finally:
        env.close()


def test_render_gives_the_documented_rgb_frame_and_modes_are_declared():
    from callwm.errors import UserError

    with pytest.raises(UserError, match="render_mode 'ansi' is not supported"):
        make_env(COHORT, render_mode="ansi")
    assert make_env(COHORT).render() is None
    env = make_env(COHORT, render_mode="rgb_array")
    try:
        assert env.metadata["render_modes"] == ["human", "rgb_array"]
        assert env.metadata["render_fps"] == 10
        env.reset(seed=0)
        frame = env.render()
        assert frame.dtype == np.uint8 and frame.shape == (300, 600, 3)
        red = (frame[..., 0] > 200) & (frame[..., 1] < 80) & (frame[..., 2] < 80)
        assert red.sum() > 10  # the agents' boxes
        env.step(dict.fromkeys(env.agents, 12))
        assert not np.array_equal(env.render(), frame)
    finally:
        env.close()


def test_state_is_a_fixed_size_vector_in_its_space_with_the_cohort_in_its_rows():
    from callwm.sim.env import STATE_FEATURES

    env = make_env(COHORT)
    try:
        env.reset(seed=1)
        s = env.state()
        k = len(STATE_FEATURES)
        assert s.shape == env.state_space.shape == ((3 + 20) * k,)
        assert env.state_space.contains(s) and np.isfinite(env.state_space.high).all()
        rows = s.reshape(-1, k)
        assert rows[:3, 0].tolist() == [1.0, 1.0, 1.0]
        speed = {int(i): v for i, v in zip(env.world_state.ids, env.world_state.speed, strict=True)}
        assert np.allclose(rows[:3, 5], [speed[i] for i in range(3)], atol=1e-5)
        while env.agents == env.possible_agents:
            env.step(dict.fromkeys(env.agents, 14))
        rows = env.state().reshape(-1, k)
        gone = [vehicle for vehicle in range(3) if agent_name(vehicle) not in env.agents]
        assert gone and all(rows[g].tolist() == [0.0] * k for g in gone)
    finally:
        env.close()


def test_pickled_copies_draw_their_own_episodes():
    import pickle

    env = make_env(CFG)
    a, b = pickle.loads(pickle.dumps(env)), pickle.loads(pickle.dumps(env))
    try:
        a.reset()
        with pytest.warns(RuntimeWarning, match="runs on traci"):
            b.reset()
        assert a.world.session.backend == "libsumo"
        assert a.world_state.pos.shape != b.world_state.pos.shape or not np.allclose(
            a.world_state.pos, b.world_state.pos
        )
    finally:
        a.close()
        b.close()


def _check_flat(infos: dict, names) -> None:
    from callwm.sim.env import END_REASONS, INFO_KEYS

    assert set(infos) == set(names)
    for info in infos.values():
        assert list(info) and set(info) == set(INFO_KEYS)
        assert all(isinstance(v, int | float) for v in info.values())  # bools are ints
        assert 0 <= info["end"] < len(END_REASONS)


def test_infos_are_the_same_flat_numbers_at_reset_on_joining_and_at_every_step():
    env = make_env(CFG)
    try:
        obs, infos = env.reset(seed=5)
        _check_flat(infos, env.agents)
        assert all(i["joined"] and i["ttc"] > 0 and i["reward/time"] == 0 for i in infos.values())
        joins, ends = 0, set()
        while env.agents:
            _, rew, term, trunc, infos = env.step(dict.fromkeys(env.agents, 12))  # speed up
            _check_flat(infos, set(rew))
            joins += sum(i["joined"] for i in infos.values())
            ends |= {env.metadata["end_reasons"][i["end"]] for i in infos.values()}
            for n, i in infos.items():
                assert np.isclose(rew[n], sum(v for k, v in i.items() if k.startswith("reward/")))
                assert (i["end"] != 0) == term[n]
        assert joins > 0 and "none" in ends and len(ends) > 1
    finally:
        env.close()


def test_rich_infos_keep_the_reward_terms_together_and_the_end_reason_named():
    from callwm.sim.reward import TERMS

    env = make_env(COHORT, infos="rich")
    try:
        _, infos = env.reset(seed=2)
        assert all(i["reward_terms"] == dict.fromkeys(TERMS, 0.0) for i in infos.values())
        ends = set()
        while env.agents:
            _, rew, _, _, infos = env.step(dict.fromkeys(env.agents, 14))
            for n, i in infos.items():
                assert np.isclose(rew[n], sum(i["reward_terms"].values()))
                ends.add(i["end"])
        assert None in ends and ends - {None} <= {"collision", "offroad", "destination"}
    finally:
        env.close()


def test_actions_for_agents_that_ended_are_ignored_and_counted():
    from gymnasium.error import InvalidAction

    env = make_env(COHORT)
    try:
        env.reset(seed=2)
        while env.agents == env.possible_agents:
            env.step(dict.fromkeys(env.agents, 14))  # brake hard, left: off the road
        gone = [n for n in env.possible_agents if n not in env.agents]
        with pytest.raises(InvalidAction, match=f"'{gone[0]}' is 15"):
            env.step({**dict.fromkeys(env.agents, 7), gone[0]: 15})
        with pytest.raises(InvalidAction, match="'agent_9', which is not a live agent"):
            env.step({"agent_9": 7})
        steps = env.world.steps
        _, rew, _, _, infos = env.step(dict.fromkeys(env.possible_agents, 7))
        assert env.world.steps == steps + 1 and set(rew).isdisjoint(gone)
        assert [i["ignored_actions"] for i in infos.values()] == [len(gone)] * len(infos)
    finally:
        env.close()


BUSY = SimConfig(map="two_lane", vehicles=150, agents=4, max_steps=100)  # reset seed 8: full


def test_an_episode_on_a_busy_road_waits_for_a_free_start_point_and_never_starts_empty():
    env = make_env(BUSY)
    try:
        _, infos = env.reset(seed=8)  # every start point is taken after the warm-up
        assert env.agents and set(infos) == set(env.agents)
        assert 0 < env.world.start_wait < 100 and env.world.steps == 0
        assert env.world_state.step == 0 and env.world.fleet.age.tolist() == [0] * len(env.agents)
    finally:
        env.close()


def test_a_road_that_frees_no_start_point_in_time_is_a_clear_error(monkeypatch):
    from callwm.errors import UserError
    from callwm.sim import world

    monkeypatch.setattr(world, "START_WAIT", 5)
    env = make_env(BUSY)
    try:
        with pytest.raises(UserError, match=r"^no agent in 0.5 s of traffic \(sim.agents=4\) "
                           r"found a free start point on map 'two_lane' at sim.vehicles=150"):  # fmt: skip
            env.reset(seed=8)
        assert env.world.session is None
    finally:
        env.close()


def test_a_process_that_never_closes_its_envs_exits_without_a_sumo_message():
    import subprocess
    import sys

    code = (
        "import warnings; warnings.simplefilter('ignore')\n"
        "from callwm.config import SimConfig\n"
        "from callwm.sim.env import make_env\n"
        "a, b = make_env(SimConfig(vehicles=20, agents=2)), make_env(SimConfig(vehicles=20, agents=2))\n"
        "a.reset(seed=0); b.reset(seed=0)  # b on traci: a sumo subprocess\n"
        "b.step(dict.fromkeys(b.agents, 7)); print(b.world.session.backend)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert (proc.stdout, proc.stderr) == ("traci\n", "")


def test_an_env_dropped_without_close_frees_libsumo_for_the_next():
    import gc

    env = make_env(COHORT)
    env.reset(seed=0)
    del env
    gc.collect()
    env = make_env(COHORT)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no traci fallback
            env.reset(seed=0)
        assert env.world.session.backend == "libsumo"
    finally:
        env.close()
