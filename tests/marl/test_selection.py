"""Model selection (``train.validate_every``): the run ends with its best validated policy."""

import dataclasses
import json

import pytest
import torch

from callwm.config import with_overrides
from callwm.layout import RunDir
from callwm.marl.selection import VALIDATION_SEED_OFFSET
from callwm.marl.train import train


def weights(path):
    data = torch.load(path, map_location="cpu", weights_only=True)
    return data["behavior"], data["updates"]


@pytest.fixture(scope="module")
def selected(tmp_path_factory):
    from callwm.config import load_config

    root = tmp_path_factory.mktemp("sel")
    cfg = load_config(
        "smoke",
        overrides=[
            "setting=local",
            f"run_root={root / 'runs'}",
            "train.steps=60",
            "train.validate_every=20",
            "train.checkpoint_every=30",
        ],
    )
    return cfg, train(cfg, out=root / "run")


def test_every_validation_is_recorded_on_its_own_seed(selected):
    cfg, run = selected
    record = json.loads(RunDir(run).selection.read_text())
    assert record["validation_seed"] == cfg.seed + VALIDATION_SEED_OFFSET
    steps = [p["step"] for p in record["points"]]
    assert steps == [40, 60]  # step 20 is in the prefill: nothing learned to validate yet
    best = max(record["points"], key=lambda p: (p["success_rate"], p["avg_return"]))
    assert record["best"] == best
    assert all(p["episodes"] > 0 for p in record["points"])
    curves = [json.loads(line) for line in RunDir(run).curves.read_text().splitlines()]
    assert [c["step"] for c in curves if "val/success_rate" in c] == [40, 60]


def test_the_final_model_is_the_selected_one(selected):
    _, run = selected
    layout = RunDir(run)
    record = json.loads(layout.selection.read_text())
    summary = json.loads(layout.summary.read_text())
    assert summary["selected_step"] == record["best"]["step"]
    assert layout.model.read_bytes() == layout.best.read_bytes()
    _, updates = weights(layout.model)
    assert updates == record["best"]["updates"]


def test_a_checkpoint_carries_the_selection_into_a_resume(selected, tmp_path):
    _, run = selected
    layout = RunDir(run)
    ckpt = layout.checkpoint_named(layout.latest.read_text().strip())
    progress = json.loads(ckpt.progress.read_text())
    assert progress["selection"] == json.loads(layout.selection.read_text())
    saved = ckpt.copy_of(layout.best)
    assert saved.read_bytes() == layout.best.read_bytes()
    for file in (layout.best, layout.selection, layout.model):
        file.unlink()
    train(None, resume=run)  # at its last step already: restores, then finishes
    assert json.loads(layout.selection.read_text()) == progress["selection"]
    assert layout.model.read_bytes() == saved.read_bytes()


def test_without_validation_the_final_model_is_the_last(smoke_cfg, tmp_path):
    cfg = with_overrides(smoke_cfg, ["train.steps=30", "train.checkpoint_every=30"])
    assert dataclasses.asdict(cfg)["train"]["validate_every"] == 0
    layout = RunDir(train(cfg, out=tmp_path / "run"))
    assert not layout.best.exists() and not layout.selection.exists()
    summary = json.loads(layout.summary.read_text())
    assert "selected_step" not in summary
    _, updates = weights(layout.model)
    assert updates == summary["updates"]
