"""callwm's envs under the field's RL libraries: SuperSuit + Stable-Baselines3 and
``make_vec_env`` (the ``rl`` extra)."""

import numpy as np
import pytest

from callwm.config import load_config

pytest.importorskip("stable_baselines3", reason="the rl extra is not installed")

SMOKE = ["sim.max_steps=60"]


def _episodes(model) -> list[dict]:
    eps = list(model.ep_info_buffer)
    assert eps, "SB3 logged no finished episode"
    assert all(np.isfinite(e["r"]) and e["l"] >= 1 for e in eps)
    return eps


def test_vec_env_slots_keep_the_sb3_vec_env_contract():
    from stable_baselines3.common.vec_env import VecCheckNan

    import callwm.sim

    env = callwm.sim.make_vec_env(load_config("smoke", overrides=SMOKE), seed=1)
    venv = VecCheckNan(env, raise_exception=True)
    rng = np.random.default_rng(0)
    try:
        space = env.observation_space
        venv.seed(7)
        first = venv.reset()
        assert first.shape == (2, *space.shape) and first.dtype == space.dtype
        assert [i["active"] for i in env.reset_infos] == [True, True]
        venv.seed(7)
        assert np.array_equal(venv.reset(), first)  # the seed decides the episode
        ends, cut = 0, 0
        for t in range(1, 121):
            obs, rew, done, infos = venv.step(rng.integers(15, size=2))
            assert rew.shape == (2,) and rew.dtype == np.float32 and done.dtype == bool
            for i in range(2):
                if infos[i]["active"]:
                    assert space.contains(obs[i])
                else:
                    assert not obs[i].any() and rew[i] == 0
                if done[i]:
                    ends += 1
                    assert space.contains(infos[i]["terminal_observation"])
                    assert np.isfinite(infos[i]["episode"]["r"]) and infos[i]["episode"]["l"] >= 1
                    truncated = infos[i]["TimeLimit.truncated"]
                    assert truncated == (infos[i]["end"] == 0)  # END_REASONS[0]: "none"
                    cut += truncated
            if t % 60 == 0:  # the time limit: every slot with an agent is cut
                assert all(d or not i["active"] for d, i in zip(done, infos, strict=True))
        assert ends >= 4 and cut >= 2
    finally:
        venv.close()


@pytest.mark.slow
def test_ppo_trains_through_the_standard_supersuit_recipe():
    import supersuit as ss
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    from callwm.sim import make_env

    cfg = load_config("smoke", overrides=[*SMOKE, "sim.respawn=false"])
    env = ss.black_death_v3(make_env(cfg, seed=0))
    env = ss.pettingzoo_env_to_vec_env_v1(env)
    env = VecMonitor(ss.concat_vec_envs_v1(env, 1, num_cpus=0, base_class="stable_baselines3"))
    try:
        model = PPO("MlpPolicy", env, n_steps=512, batch_size=256, n_epochs=2)
        before = [p.detach().clone() for p in model.policy.parameters()]
        model.learn(total_timesteps=2048)
        eps = _episodes(model)
        assert all(e["l"] <= 61 for e in eps)  # cohort episodes end by the time limit
        after = list(model.policy.parameters())
        assert any(not b.equal(a) for b, a in zip(before, after, strict=True))
    finally:
        env.close()


@pytest.mark.slow
def test_ppo_trains_on_make_vec_env_with_vector_and_bev_observations():
    from stable_baselines3 import PPO

    import callwm.sim
    from callwm.bev.observer import make_observer

    env = callwm.sim.make_vec_env(load_config("smoke", overrides=SMOKE))
    try:
        model = PPO("MlpPolicy", env, n_steps=512, batch_size=256, n_epochs=2, seed=0)
        model.learn(total_timesteps=2048)
        _episodes(model)
    finally:
        env.close()
    cfg = load_config("smoke", overrides=[*SMOKE, "setting=local", "bev.size=64"])
    env = callwm.sim.make_vec_env(cfg, observer=make_observer(cfg))
    try:
        model = PPO("CnnPolicy", env, n_steps=128, batch_size=128, n_epochs=1, seed=0)
        assert type(model.policy.features_extractor).__name__ == "NatureCNN"
        model.learn(total_timesteps=256)
        _episodes(model)
    finally:
        env.close()
