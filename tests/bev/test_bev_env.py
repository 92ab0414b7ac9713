"""The BEV observers inside the real SUMO env (smoke preset: a few seconds)."""

import imageio.v3 as iio
import numpy as np

from callwm.bev.frame import CHANNEL_INDEX
from callwm.bev.observer import make_observer
from callwm.cli import main
from callwm.config import load_config
from callwm.sim.env import agent_name, make_env


def test_env_serves_each_agent_its_bev():
    cfg = load_config("smoke", overrides=["setting=oracle"])
    observer = make_observer(cfg)
    env = make_env(cfg, observer=observer)
    try:
        env.reset(seed=0)
        for _ in range(5):
            obs, *_ = env.step({})
        state = env.world_state
        again = observer.batch(state)
    finally:
        env.close()
    rows = state.agent_rows
    assert sorted(obs) == sorted(agent_name(i) for i in state.ids[rows])
    space = observer.observation_space()
    for i, r in enumerate(rows):
        o = obs[agent_name(state.ids[r])]
        assert space.contains(o)
        assert np.array_equal(o, again.rasters[i])  # the env's observation is this state's
        # heading up, ego 12 m above the bottom: its box is centred on (row 40, column 32)
        ys, xs = np.nonzero(o[CHANNEL_INDEX["ego"]])
        assert abs(ys.mean() - 39.5) < 0.6 and abs(xs.mean() - 31.5) < 0.6
        assert (o[CHANNEL_INDEX["drivable"]][ys, xs] > 0).mean() > 0.9  # it drives on the road
        assert o[CHANNEL_INDEX["markings"]].any() and o[CHANNEL_INDEX["ego_route"]].any()


def test_render_writes_one_frame_per_step(tmp_path):
    out = tmp_path / "run.gif"
    assert main(["render", "--preset", "smoke", "--steps", "3", "-q", "--out", str(out)]) == 0
    frames = iio.imread(out, index=None)
    assert frames.shape[0] == 4  # the reset state and three steps
    assert frames.shape[2] == 2 * 128  # two agents' views side by side
    assert (
        main(["render", "--preset", "smoke", "--steps", "3", "--out", str(tmp_path / "x.avi")]) == 2
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.gif"]
