"""lss / lsi inside the real SUMO env: senders, channel and fusion every step."""

import numpy as np
import pytest

from callwm.bev.frame import CHANNEL_INDEX
from callwm.bev.observer import make_observer
from callwm.comm.latent_fusion import LatentFusion
from callwm.config import load_config
from callwm.sim.env import make_env


@pytest.mark.slow
@pytest.mark.parametrize("setting", ["lss", "lsi"])
def test_env_runs_with_latent_sharing(world_model, setting):
    cfg = load_config(
        "smoke",
        overrides=[
            f"setting={setting}",
            "sim.vehicles=60",
            "comm.policy=fixed",
            "comm.fixed_range=40",
            "comm.h_wire=keyframe",
        ],
    )
    fusion = LatentFusion(cfg, world_model, np.random.default_rng(0))
    env = make_env(cfg, observer=make_observer(cfg, fusion=fusion))
    intentions = 0
    try:
        env.reset(seed=0)
        for _ in range(8):
            obs, *_ = env.step({})
            intentions += sum(int(o[CHANNEL_INDEX["intentions"]].any()) for o in obs.values())
    finally:
        env.close()
    meter = fusion.link.meter
    assert meter.steps >= 8 and meter.messages > 0
    assert fusion.link.accepted > 0 and not fusion.link.rejected
    assert (intentions > 0) == (setting == "lsi")
    # comm.h_wire keyframe: h in keyframes, deltas in between
    kinds, codec = meter.kind_messages, fusion.link.codec
    assert kinds["keyframe"] > 0 and kinds["delta"] > 0
    fixed = kinds["keyframe"] * codec.length(0) + kinds["delta"] * codec.length(0, keyframe=False)
    assert meter.on_air == fixed if setting == "lss" else meter.on_air > fixed
