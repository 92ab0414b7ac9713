import dataclasses

import numpy as np

from callwm.bev.frame import CHANNELS
from callwm.comm.latent_fusion import LatentFusion
from callwm.config import load_config
from callwm.sim.dynamics import ACTIONS, IDLE, Bicycle, steering_of, step


def test_a_background_vehicle_that_brakes_hard_is_encoded_with_a_braking_action(
    state_factory, road, world_model
):
    cfg = load_config("smoke", overrides=["setting=lsi"])
    fusion = LatentFusion(cfg, world_model, np.random.default_rng(0))
    before = dataclasses.replace(state_factory([[50, 0], [60, 0], [70, 0]]), road=road)
    rasters = np.zeros((1, len(CHANNELS), cfg.bev.size, cfg.bev.size), np.uint8)
    fusion(before, before.agent_rows, rasters, np.array([cfg.comm.range_init]))
    rows = np.array([1, 2])
    assert fusion.measured_actions(before, rows).tolist() == [IDLE] * 2  # not seen before
    speed = before.speed.copy()
    speed[1] -= 0.6  # 10 -> 9.4 m/s in 0.1 s: -6 m/s^2, braking hard
    after = dataclasses.replace(before, speed=speed, step=1, time=0.1)
    action = fusion.measured_actions(after, rows)
    assert ACTIONS[action[0]].tolist() == [-2.0, 0.0]  # full braking, straight on
    assert action[1] == IDLE  # vehicle 2 kept its speed and heading


def test_steering_of_inverts_the_bicycle_model():
    car = Bicycle()
    for steer in (-0.6, -0.2, 0.0, 0.2, 0.6):
        v = np.array([8.0])
        _, _, yaw, _ = step(
            np.zeros(1), np.zeros(1), np.zeros(1), v, np.zeros(1), np.full(1, steer), 0.1, car
        )
        assert np.isclose(steering_of(v, yaw / 0.1, car)[0], steer)
