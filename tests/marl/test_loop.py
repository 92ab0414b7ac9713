"""The training loop's seams (callwm.marl.loop): subscribers of the rollout, the one
checkpoint every stateful part registers on, and the clocks."""

import json

import numpy as np
import pytest

from callwm.config import with_overrides
from callwm.dreamer.replay import Replay
from callwm.errors import UserError
from callwm.layout import CheckpointDir, RunDir
from callwm.marl.checkpoints import Checkpoint, saved_value
from callwm.marl.learner import Learner
from callwm.marl.loop import Every, run
from callwm.marl.train import InProcess


def test_a_clock_fires_every_n_steps_and_at_the_last():
    assert [s for s in range(1, 61) if Every(20, last=60)(s)] == [20, 40, 60]
    assert [s for s in range(1, 61) if Every(25, last=60)(s)] == [25, 50, 60]
    assert [s for s in range(1, 61) if Every(0)(s)] == []  # off
    assert [s for s in range(1, 8) if Every(3)(s)] == [3, 6]


@pytest.fixture(scope="module")
def watched(tmp_path_factory):
    """A smoke run whose rollout has one more subscriber, beside the replay, from the
    start: it keeps every batch of transitions and every agent episode."""
    from callwm.config import load_config

    cfg = load_config("smoke", overrides=["setting=local", "train.checkpoint_every=30"])
    batches, episodes = [], []
    with InProcess(cfg) as source:
        source.rollout.on_step(batches.append)
        source.rollout.on_episode(episodes.append)
        run_dir = run(cfg, source, out=tmp_path_factory.mktemp("loop") / "run")
        live = int(source.rollout.live.sum())
    return cfg, RunDir(run_dir), batches, episodes, live


def test_a_subscriber_sees_every_transition_the_replay_gets(watched):
    cfg, layout, batches, episodes, live = watched
    ckpt = layout.checkpoint(cfg.train.steps)
    replay = Replay.load(ckpt.replay)  # all the run collected: far below its capacity
    seen = Replay(replay.streams, replay.streams * replay.length, replay.image_shape)
    for batch in batches:
        batch.add_to(seen)
    assert len(seen) == len(replay) == sum(len(b.names) for b in batches) > cfg.train.steps
    assert np.array_equal(seen.count, replay.count)
    for key, data in replay.data.items():
        assert np.array_equal(seen.data[key], data), key
    # every life that began either ended as an episode or still drives at the end
    lives = sum(int(b.is_first.sum()) for b in batches)
    assert episodes and lives == len(episodes) + live
    assert all(0 <= e.reached <= e.planned for e in episodes)


def test_every_registered_part_is_saved_and_restored(watched):
    cfg, layout, *_ = watched
    ckpt = layout.checkpoint(30)
    progress = json.loads(ckpt.progress.read_text())
    assert set(progress) == {"learner", "selection", "rollout", "ranges"}
    assert progress["learner"]["step"] == 30
    with InProcess(cfg) as source:  # a fresh rollout and learner, restored from step 30
        saved = Replay.load(ckpt.replay)
        empty = Replay(cfg.sim.agents, 10, saved.image_shape)
        learner = Learner(cfg, layout.path, source.trainers, (empty,))
        checkpoint = Checkpoint(layout.path)
        checkpoint.register("learner", learner)
        checkpoint.register("selection", learner.selection)
        for name, part in source.parts().items():
            checkpoint.register(name, part)
        checkpoint.restore(ckpt.path)
        for name, part in checkpoint.parts.items():
            assert json.loads(json.dumps(part.state_dict())) == progress[name], name
        assert np.array_equal(learner.replay.count, saved.count)
        assert learner.trainer.updates > 0


class Counter:
    """A part with a state and a file of its own."""

    def __init__(self, n=0):
        self.n, self.notes = n, ""

    def state_dict(self):
        return {"n": self.n}

    def load_state_dict(self, state):
        self.n = saved_value(state, "n", int)

    def save_files(self, folder: CheckpointDir):
        (folder.path / "notes.txt").write_text(self.notes)

    def load_files(self, folder: CheckpointDir):
        self.notes = (folder.path / "notes.txt").read_text()


def test_a_part_round_trips_and_a_missing_or_damaged_one_names_file_and_key(tmp_path):
    saved = Counter(7)
    saved.notes = "seven"
    checkpoint = Checkpoint(tmp_path)
    checkpoint.register("counter", saved)
    path = checkpoint.save(12)
    assert RunDir(tmp_path).latest.read_text().strip() == path.name
    restored = Counter()
    again = Checkpoint(tmp_path)
    again.register("counter", restored)
    again.restore(path)
    assert (restored.n, restored.notes) == (7, "seven")

    other = Checkpoint(tmp_path)
    other.register("other", Counter())
    with pytest.raises(UserError, match=r"progress.json' is damaged: 'other' is missing"):
        other.restore(path)
    progress = CheckpointDir(path).progress
    progress.write_text(json.dumps({"counter": {"n": "x"}}))
    with pytest.raises(UserError, match=r"progress.json' is damaged: in 'counter', 'n' is 'x'"):
        again.restore(path)
    with pytest.raises(ValueError, match="registered already"):
        again.register("counter", Counter())


def test_the_loop_stops_where_the_in_process_hook_says(smoke_cfg, tmp_path):
    cfg = with_overrides(smoke_cfg, ["train.checkpoint_every=10"])
    seen = []

    def hook(learner, rollout):
        seen.append(learner.step)
        return learner.step == 25

    with InProcess(cfg, hook) as source:
        layout = RunDir(run(cfg, source, out=tmp_path / "run"))
    assert seen == list(range(1, 26))
    assert json.loads(layout.summary.read_text())["steps"] == 25
    assert [c.path.name for c in layout.saved_checkpoints()] == ["step-000000010", "step-000000020"]
