"""The drive prediction accuracy is measured on: paired across policies, split by episode."""

import numpy as np

from callwm.config import with_overrides
from callwm.marl.evaluate import _drive
from callwm.marl.runtime import make_trainer
from callwm.progress import progress_bar


def _sequences(cfg, trainer_seed: int, on_policy: bool):
    trainer = make_trainer(cfg, seed=trainer_seed)  # another seed: another (untrained) policy
    with progress_bar() as bar:
        return _drive(cfg, 10_000, trainer, bar, "t", on_policy, record=True)


def test_keep_lane_drive_gives_every_policy_the_same_trajectories(smoke_cfg):
    cfg = with_overrides(smoke_cfg, ["eval.steps=30"])
    a, b = (_sequences(cfg, s, on_policy=False) for s in (1, 2))
    assert len(a) == len(b) > 0
    for x, y in zip(a, b, strict=True):
        assert x.actions == y.actions
        assert np.array_equal(np.stack(x.truth), np.stack(y.truth))
    # under their own policies the two runs drive differently
    p, q = (_sequences(cfg, s, on_policy=True) for s in (1, 2))
    assert any(x.actions != y.actions for x, y in zip(p, q, strict=False))


def test_a_sequence_never_spans_two_episodes(smoke_cfg):
    # agents are numbered afresh each episode, so names repeat after the first one ends
    cfg = with_overrides(smoke_cfg, ["sim.max_steps=20", "eval.steps=45"])
    seqs = _sequences(cfg, 1, on_policy=False)
    assert max(len(s.images) for s in seqs) <= cfg.sim.max_steps + 1  # the reset frame, then steps
    assert sum(len(s.images) for s in seqs) > 0
    assert all(s.actions[0] == 0 for s in seqs)  # each starts at a join: no action yet


def test_recorded_poses_put_the_static_road_where_the_ego_sees_it_next(smoke_cfg):
    # the lane markings do not move: warped by the ego's own motion (its recorded poses)
    # the frame they were seen in matches the later frame far better than holding it
    from callwm.bev.frame import CHANNEL_INDEX, BevFrame
    from callwm.marl.metrics import OccupancyScore
    from callwm.marl.persistence import ego_compensated, held

    cfg = with_overrides(smoke_cfg, ["eval.steps=40"])
    seqs = [s for s in _sequences(cfg, 1, on_policy=False) if len(s.images) > 12]
    assert seqs and all(len(s.poses) == len(s.images) for s in seqs)
    frame = BevFrame(cfg.model.image, cfg.bev.meters, cfg.bev.ego_offset)
    k, ch = 10, CHANNEL_INDEX["markings"]
    hold, moved = OccupancyScore(), OccupancyScore()
    for s in seqs:
        last = s.images[0][ch][None] / 255.0
        truth = np.stack([img[ch] for img in s.images[1 : 1 + k]])[None] / 255.0
        start, ahead = s.poses[0][None], np.stack(s.poses[1 : 1 + k])[None]
        hold.add(held(last, k), truth)
        moved.add(ego_compensated(last, start, ahead, frame), truth)
    assert np.linalg.norm(s.poses[k][:2] - s.poses[0][:2]) > 2.0  # the ego drove on
    assert moved.iou()[-1] > hold.iou()[-1] + 0.1
