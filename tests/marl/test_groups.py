"""Agent groups (``model.groups``, callwm.marl.groups): each group its own model and
replay; one group of every slot is the run without groups, bit for bit."""

import json
import shutil

import numpy as np
import pytest
import torch

from callwm.config import load_config
from callwm.dreamer.replay import Replay
from callwm.errors import ConfigError
from callwm.layout import RunDir, of_group
from callwm.marl.evaluate import evaluate, trained_agents
from callwm.marl.groups import agent_groups
from callwm.marl.loop import run
from callwm.marl.train import InProcess, train

SMOKE = ["setting=local", "train.checkpoint_every=30"]
TWO = "model.groups=[{agents: 1}, {agents: 1, seed: 5, wm_lr: 3e-4}]"


def _train(tmp_path, name, *overrides):
    cfg = load_config("smoke", overrides=[*SMOKE, *overrides])
    return RunDir(train(cfg, out=tmp_path / name))


def _weights(file):
    return torch.load(file, map_location="cpu", weights_only=True)


def _equal(a, b) -> bool:
    """Whether two loaded checkpoints hold the same values, tensors bit for bit."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b)
    return a == b


@pytest.mark.parametrize("setting", ["local", "lsi"])
def test_one_group_of_every_slot_is_the_run_without_groups(tmp_path, setting):
    plain = _train(tmp_path, "plain", f"setting={setting}")
    grouped = _train(tmp_path, "grouped", f"setting={setting}", "model.groups=[{agents: 2}]")
    assert grouped.curves.read_text() == plain.curves.read_text()
    assert _equal(_weights(grouped.model), _weights(plain.model))
    assert not of_group(grouped.model, 1).exists()
    for name in ("learner", "rollout", "ranges"):  # the checkpoint is the same run's
        progress = [
            json.loads(r.checkpoint(60).progress.read_text())[name] for r in (plain, grouped)
        ]
        assert progress[0] == progress[1], name


@pytest.fixture(scope="module")
def two_groups(tmp_path_factory):
    """A smoke run of two groups of one slot each, validated (so selected), with a
    subscriber that keeps every batch of transitions the rollout made."""
    cfg = load_config("smoke", overrides=[*SMOKE, TWO, "train.validate_every=30"])
    batches = []
    with InProcess(cfg) as source:
        source.rollout.on_step(batches.append)
        run_dir = run(cfg, source, out=tmp_path_factory.mktemp("groups") / "run")
    return cfg, RunDir(run_dir), batches


def test_two_groups_keep_their_own_weights(two_groups):
    cfg, layout, _ = two_groups
    first, second = (_weights(of_group(layout.model, i)) for i in (0, 1))
    assert first["arch"] == second["arch"]  # the same size, trained apart
    assert not _equal(first["wm"], second["wm"])
    summary = json.loads(layout.summary.read_text())
    assert summary["updates"] > 0 and "selected_step" in summary
    curves = [json.loads(line) for line in layout.curves.read_text().splitlines()]
    assert any("g0/wm/loss" in c and "g1/wm/loss" in c for c in curves)
    for i in (0, 1):  # each group's selected weights are its copy of model.pt
        assert of_group(layout.best, i).read_bytes() == of_group(layout.model, i).read_bytes()


def test_each_replay_holds_only_its_slots_streams(two_groups):
    cfg, layout, batches = two_groups
    ckpt = layout.checkpoint(cfg.train.steps)
    for group in agent_groups(cfg):
        replay = Replay.load(of_group(ckpt.replay, group.index))
        assert replay.streams == group.agents == 1
        seen = Replay(replay.streams, replay.streams * replay.length, replay.image_shape)
        for batch in batches:
            batch.add_to(seen, group=group)
        assert 0 < len(seen) == len(replay)
        for key, data in replay.data.items():
            assert np.array_equal(seen.data[key], data), (group.index, key)
    progress = json.loads(ckpt.progress.read_text())
    assert len(progress["learner"]["groups"]) == 1  # the second group's debt and generator


def test_a_two_group_run_resumes_and_evaluates(two_groups, tmp_path):
    cfg, layout, _ = two_groups
    copy = RunDir(tmp_path / "run")
    shutil.copytree(layout.path, copy.path)
    copy.latest.write_text(copy.checkpoint(30).path.name + "\n")  # killed after step 30
    for i in (0, 1):
        of_group(copy.model, i).unlink()
    assert train(None, resume=copy.path) == copy.path
    assert json.loads(copy.summary.read_text())["steps"] == cfg.train.steps
    steps = [json.loads(line)["step"] for line in copy.curves.read_text().splitlines()]
    assert steps == sorted(set(steps)) and steps[-1] == cfg.train.steps
    first, second = trained_agents(copy.path, cfg)
    assert first.updates > 0 and second.updates > 0
    metrics = json.loads(RunDir(evaluate(copy.path)).metrics.read_text())
    assert metrics["agent_steps"] > 0 and "prediction_starts" in metrics


@pytest.mark.parametrize(
    "overrides, words",
    [
        (["model.groups=[{agents: 1}]"], ["model.groups", "sim.agents"]),
        (["model.groups=[{agents: 1, size: XXL}, {agents: 1}]"], ["model.groups[0].size"]),
        (["model.groups=[{agents: 1, agent: nope}, {agents: 1}]"], ["model.groups[0].agent"]),
        (["model.groups=[{agents: 1, lr: 0.1}, {agents: 1}]"], ["model.groups[0].lr"]),
        (["model.groups=[{agents: 1, wm_lr: 2}, {agents: 1}]"], ["model.groups.wm_lr"]),
        ([TWO, "setting=local", "train.learners=2"], ["train.learners"]),
        ([TWO, "setting=local", "train.workers=2"], ["train.workers"]),
        ([TWO, "setting=lsi"], ["lsi", "model.groups"]),
    ],
)
def test_a_bad_groups_config_is_one_line(overrides, words):
    with pytest.raises(ConfigError) as info:
        load_config("smoke", overrides=overrides)
    message = str(info.value)
    assert "\n" not in message and all(w in message for w in words), message
