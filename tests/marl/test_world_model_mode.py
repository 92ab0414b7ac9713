"""``train.mode: world_model``: after the random prefill every agent keeps its lane and
speed, and the updates the train ratio owes train the world model alone."""

import pytest
import torch

from callwm.config import with_overrides
from callwm.errors import ConfigError
from callwm.marl.runtime import make_trainer
from callwm.marl.train import train
from callwm.sim.dynamics import IDLE


def _weights(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def test_world_model_mode_trains_the_world_model_alone_on_the_keep_lane_drive(smoke_cfg, tmp_path):
    cfg = with_overrides(smoke_cfg, ["setting=lsi", "train.mode=world_model"])
    start = make_trainer(cfg, seed=cfg.seed)  # the weights a run of this seed starts from
    actor, critic, wm = (
        _weights(m) for m in (start.behavior.actor, start.behavior.critic, start.wm)
    )
    seen = {"updates": [], "behavior": [], "actions": []}

    def watch(learner, rollout) -> bool:
        if not seen["updates"]:  # wrap the learner's trainer once: record each update's kind
            update = learner.trainer.update

            def recorded(batch, behavior=True):
                seen["behavior"].append(behavior)
                return update(batch, behavior=behavior)

            learner.trainer.update = recorded
            seen["updates"].append(True)
        if learner.step > cfg.train.prefill:  # this step was the driver's
            seen["actions"].extend(rollout.prev_action[rollout.live & ~rollout.is_first].tolist())
        return False

    run = train(cfg, out=tmp_path / "wm", on_step=watch)
    trained = make_trainer(cfg, seed=cfg.seed)
    trained.load(run / "model.pt")
    assert trained.updates > 0 and seen["behavior"] and not any(seen["behavior"])
    after = (_weights(m) for m in (trained.behavior.actor, trained.behavior.critic, trained.wm))
    for before, now, learns in zip((actor, critic, wm), after, (False, False, True), strict=True):
        changed = any(not torch.equal(before[k], now[k]) for k in before)
        assert changed == learns
    assert seen["actions"] and set(seen["actions"]) == {IDLE}  # the keep-lane driver


@pytest.mark.parametrize("key", ["train.workers=2", "train.validate_every=20"])
def test_world_model_mode_refuses_what_needs_a_policy_or_ray(smoke_cfg, key):
    with pytest.raises(ConfigError, match="train.mode=world_model trains no policy"):
        with_overrides(smoke_cfg, ["train.mode=world_model", key])
