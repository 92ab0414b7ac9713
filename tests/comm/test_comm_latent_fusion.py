import dataclasses

import numpy as np
import pytest
import torch

from callwm.bev.frame import CHANNEL_INDEX, CHANNELS
from callwm.bev.observer import make_observer
from callwm.comm.bits import packed_bytes
from callwm.comm.latent_fusion import LatentFusion
from callwm.comm.senders import SenderStates
from callwm.config import load_config
from callwm.errors import UserError

SHARED, SEEN, INTENT = (CHANNEL_INDEX[c] for c in ("shared", "seen", "intentions"))


def scene(state_factory, road, step=0):
    # agents 0 and 5; a truck-free line of cars in three lanes
    pos = [[50, 0], [58, 0], [66, 3.5], [45, 7], [120, 0], [150, 3.5], [158, 3.5]]
    s = state_factory(pos, agents=(0, 5), step=step, waypoints=10)
    return dataclasses.replace(
        s, road=road, pos=s.pos + [step * 1.0, 0], waypoints=s.waypoints + [step * 1.0, 0]
    )


def fusion_for(setting, world_model, **comm):
    overrides = [f"setting={setting}", "comm.policy=fixed", "comm.fixed_range=20"]
    overrides += [f"comm.{k}={v}" for k, v in comm.items()]
    cfg = load_config("smoke", overrides=overrides)
    return cfg, LatentFusion(cfg, world_model, np.random.default_rng(0))


@pytest.mark.parametrize("setting", ["lss", "lsi"])
def test_observer_with_latent_fusion_shares_within_range(state_factory, road, world_model, setting):
    cfg, fusion = fusion_for(setting, world_model)
    observer = make_observer(cfg, fusion=fusion)
    local = make_observer(load_config("smoke", overrides=["setting=local"]))
    s = scene(state_factory, road)
    fused, alone = observer.batch(s).rasters, local.batch(s).rasters
    # agent 0 hears vehicles 1, 2, 3 (8, 9, 8.6 m); agent 5 hears vehicle 6 (8 m) only
    assert fusion.link.meter.messages == 4
    assert fusion.link.accepted == 4
    # fusion only adds shared and intentions; the local channels are unchanged
    others = [c for c in range(fused.shape[1]) if c not in (SHARED, INTENT)]
    assert np.array_equal(fused[:, others], alone[:, others])
    assert fused[:, SHARED].any(axis=(1, 2)).all()
    assert not (fused[:, SHARED] & fused[:, SEEN]).any()
    assert fused[:, INTENT].any(axis=(1, 2)).all() == (setting == "lsi")


def test_sender_states_carry_h_across_steps(state_factory, world_model):
    senders = SenderStates(world_model)
    bev = np.zeros((2, len(CHANNELS), 64, 64), np.uint8)
    bev[:, 4, 20:30, 30:34] = 255
    _, h1 = senders.step(np.array([3, 4]), bev)
    _, h2 = senders.step(np.array([4, 9]), bev)  # 4 continues, 9 is new
    _, fresh = SenderStates(world_model).step(np.array([9]), bev[:1])
    assert np.allclose(h2[1], fresh[0])
    assert not np.allclose(h2[0], h1[1])  # a second step from h1, not a restart
    with torch.no_grad():
        again = world_model.step(
            torch.as_tensor(bev[:1, :, ::2, ::2]),
            world_model.initial(1),
            torch.zeros(1, dtype=torch.long),
            torch.ones(1, dtype=torch.bool),
            sample=False,
        )
    assert np.allclose(h1[0], again.h.numpy()[0], atol=1e-5)


def test_thirty_percent_loss_through_the_observer(state_factory, road, world_model):
    def run(drop):
        cfg, fusion = fusion_for("lsi", world_model, drop_prob=drop, h_wire="full")
        observer = make_observer(cfg, fusion=fusion)
        for t in range(12):
            observer.batch(scene(state_factory, road, t))
        return fusion.link

    clean, lossy = run(0.0), run(0.3)
    assert clean.accepted == 12 * 4
    assert 0.5 < lossy.accepted / clean.accepted < 0.9
    assert not lossy.rejected


def test_latent_fusion_refuses_other_settings(world_model):
    cfg = load_config("smoke", overrides=["setting=full"])
    with pytest.raises(UserError, match="settings that send messages"):
        LatentFusion(cfg, world_model, np.random.default_rng(0))


def test_sender_states_use_the_previous_action(world_model):
    bev = np.zeros((2, len(CHANNELS), 64, 64), np.uint8)
    ids = np.array([1, 2])
    runs = []
    for second in ([7, 7], [0, 7]):
        senders = SenderStates(world_model)
        senders.step(ids, bev, np.array([7, 7]))
        runs.append(senders.step(ids, bev, np.array(second))[1])
    assert not np.allclose(runs[0][0], runs[1][0])  # vehicle 1 braked hard-left instead
    assert np.allclose(runs[0][1], runs[1][1])


def test_local_wp_sends_waypoints_without_latents(state_factory, road, world_model):
    s = scene(state_factory, road)
    cfg, fusion = fusion_for("local_wp", world_model)
    rasters = make_observer(cfg, fusion=fusion).batch(s).rasters
    lsi_cfg, with_latents = fusion_for("lsi", world_model)
    make_observer(lsi_cfg, fusion=with_latents).batch(s)
    # the same four messages as lsi, without z and h: header, pose, waypoints and tag
    meter = fusion.link.meter
    assert meter.messages == with_latents.link.meter.messages == 4
    fields = meter.summary()["bytes_by_field"]
    assert fields["z"] == fields["h"] == 0
    wp = fields["waypoints"]  # the count, then 14 bits per waypoint in the window
    assert wp > 1
    assert meter.on_air == 4 * (1 + 4 + 4 + 4 + 12 + wp + 64)  # Ed25519 tag
    latent = packed_bytes(32, 5) + 2 * world_model.latent.deter  # z and float16 h
    assert with_latents.link.meter.on_air == meter.on_air + 4 * latent
    assert rasters[:, INTENT].any(axis=(1, 2)).all()  # every agent hears someone's path
    assert not rasters[:, SHARED].any()  # and knows no vehicle it does not see
