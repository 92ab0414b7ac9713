"""The image loss's per-channel weight of occupied pixels."""

import math

import pytest
import torch

from callwm.dreamer.nets import bce_sum
from callwm.dreamer.sizes import get_size
from callwm.dreamer.world_model import WorldModel


def test_pos_weight_scales_only_occupied_pixels_of_its_channel():
    logits = torch.zeros(1, 2, 2, 2)  # p = 0.5 everywhere: each pixel costs log 2
    target = torch.zeros(1, 2, 2, 2, dtype=torch.uint8)
    target[0, 0, 0, 0] = 255  # one occupied pixel in channel 0
    target[0, 1, 0, 0] = 255  # and one in channel 1
    plain = bce_sum(logits, target).item()
    weighted = bce_sum(logits, target, torch.tensor([4.0, 1.0]).view(2, 1, 1)).item()
    assert plain == pytest.approx(8 * math.log(2))
    # channel 0's occupied pixel now counts 4 times; empty pixels and channel 1 unchanged
    assert weighted == pytest.approx(plain + 3 * math.log(2))


def test_world_model_checks_and_keeps_its_weight_out_of_checkpoints():
    with pytest.raises(ValueError, match="one weight per channel"):
        WorldModel(get_size("XS"), 3, 16, 4, pos_weight=[1.0, 2.0])
    wm = WorldModel(get_size("XS"), 3, 16, 4, pos_weight=[1.0, 2.0, 5.0])
    assert wm.pos_weight.flatten().tolist() == [1.0, 2.0, 5.0]
    assert "pos_weight" not in wm.state_dict()


def test_config_weights_the_vehicle_and_route_channels():
    from callwm.bev.frame import CHANNELS
    from callwm.config import load_config
    from callwm.marl.runtime import make_trainer

    cfg = load_config(
        "smoke", overrides=["model.vehicle_weight=5", "model.route_weight=3", "model.threads=1"]
    )
    weight = make_trainer(cfg, seed=0).wm.pos_weight.flatten().tolist()
    expected = {"seen": 5.0, "shared": 5.0, "ego_route": 3.0}
    assert weight == [expected.get(name, 1.0) for name in CHANNELS]
