"""The scripted driver knows the other vehicles only from its BEV: it brakes for a car in
its path that the full observation shows and its own short-range sensor does not."""

import dataclasses

import numpy as np

from callwm.bev.observer import make_observer
from callwm.config import load_config
from callwm.marl.scripted import ScriptedDriver
from callwm.sim.dynamics import ACTIONS
from callwm.sim.env import make_env


def test_brakes_for_a_car_only_full_shows():
    cfg = load_config("smoke", overrides=["sim.agents=1", "bev.sensor_range=8"])
    env = make_env(cfg)
    try:
        env.reset(seed=3)
        fleet, state = env.world.fleet, env.world_state
        fleet.v = np.array([10.0])  # stopping takes 25 m: a car 14 m on is too close
        ahead = int(fleet.idx[0] + 14.0 / fleet.step_len[0])  # on its route, past its sensor
        car = [fleet.path_x[0, ahead], fleet.path_y[0, ahead]]
        me = int(state.agent_rows[0])
        rows = np.array([me, me])  # the agent, and one car in its path
        two = {f.name: getattr(state, f.name)[rows] for f in dataclasses.fields(state)
               if isinstance(getattr(state, f.name), np.ndarray)}  # fmt: skip
        two["ids"] = np.array([state.ids[me], state.ids[me] + 1])
        two["pos"] = np.array([state.pos[me], car])
        two["is_agent"] = np.array([True, False])
        scene = dataclasses.replace(state, **two)
        accel = {}
        for setting in ("local", "full"):
            observer = make_observer(dataclasses.replace(cfg, setting=setting))
            bev = observer.batch(scene).rasters[0]
            driver = ScriptedDriver(observer.frame)
            accel[setting] = ACTIONS[driver.act(fleet, [bev])[0], 0]
            assert (len(driver.vehicles(bev)) > 0) == (setting == "full")  # seen or not
    finally:
        env.close()
    assert accel["full"] < 0.0 <= accel["local"]
