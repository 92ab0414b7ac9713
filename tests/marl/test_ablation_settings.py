import json

import numpy as np
import pytest

from callwm.bev.frame import CHANNEL_INDEX
from callwm.config import load_config
from callwm.marl.evaluate import evaluate
from callwm.marl.train import train

SHARED, INTENT = CHANNEL_INDEX["shared"], CHANNEL_INDEX["intentions"]


@pytest.mark.slow
@pytest.mark.parametrize("setting", ["local_wp", "full_nowp"])
def test_the_ablations_train_and_evaluate(setting, tmp_path):
    cfg = load_config("smoke", overrides=[f"setting={setting}", f"run_root={tmp_path}"])
    seen = {"shared": 0, "intentions": 0}

    def watch(learner, rollout):
        seen["shared"] += int(rollout.obs[:, SHARED].any(axis=(1, 2)).sum())
        seen["intentions"] += int(rollout.obs[:, INTENT].any(axis=(1, 2)).sum())
        return False

    run = train(cfg, out=tmp_path / "run", on_step=watch)
    metrics = json.loads((evaluate(run) / "metrics.json").read_text())
    assert metrics["setting"] == setting
    assert metrics["bandwidth_mb"] > 0  # waypoint messages, or the raw BEVs of full
    assert np.isfinite(metrics["avg_return"])
    assert seen["shared"] == 0  # neither knows a vehicle through sharing
    if setting == "local_wp":
        assert seen["intentions"] > 0  # the neighbours' waypoints arrive
    else:
        assert seen["intentions"] == 0  # full observation, without the others' intentions
