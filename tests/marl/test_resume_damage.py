"""``--resume`` on run files that are readable but wrong: one line naming file and fault."""

import json
import logging
import shutil

import numpy as np
import pytest
import torch

from callwm.config import load_config
from callwm.errors import UserError
from callwm.marl.train import train

STEPS = ["train.steps=20", "train.prefill=20", "train.checkpoint_every=10", "train.log_every=5"]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    cfg = load_config("smoke", overrides=["setting=local", *STEPS])
    return train(cfg, out=tmp_path_factory.mktemp("done") / "run")


@pytest.fixture
def run(finished, tmp_path):
    """A copy of the finished run, set back to its step-10 checkpoint."""
    path = shutil.copytree(finished, tmp_path / "run")
    (path / "checkpoints" / "latest").write_text("step-000000010\n")
    for name in ("model.pt", "train_summary.json"):
        (path / name).unlink()
    return path


def ckpt(run):
    return run / "checkpoints" / "step-000000010"


def _progress(run, edit):
    file = ckpt(run) / "progress.json"
    data = json.loads(file.read_text())
    edit(data)
    file.write_text(json.dumps(data))


def _trainer_without_wm(run):
    file = ckpt(run) / "trainer.pt"
    data = torch.load(file, weights_only=True)
    del data["wm"]
    torch.save(data, file)


def _replay_short_reward(run):
    file = ckpt(run) / "replay.npz"
    with np.load(file) as f:
        arrays = {k: f[k] for k in f.files}
    arrays["reward"] = arrays["reward"][:, :-1]
    with open(file, "wb") as out:
        np.savez(out, **arrays)


def _curves_middle_line(run):
    file = run / "curves.jsonl"
    lines = file.read_text().splitlines()
    lines[1] = lines[1][:7]
    file.write_text("\n".join(lines) + "\n")


DAMAGE = {
    "no rng": (
        lambda r: _progress(r, lambda d: d["learner"].pop("rng")),
        "progress.json",
        "in 'learner', 'rng' is missing",
    ),
    "bad rng": (
        lambda r: _progress(r, lambda d: d["learner"].update(rng={"state": 1})),
        "progress.json",
        "not a generator state",
    ),
    "step text": (
        lambda r: _progress(r, lambda d: d["learner"].update(step="ten")),
        "progress.json",
        "in 'learner', 'step' is 'ten'",
    ),
    "no episode seed": (
        lambda r: _progress(r, lambda d: d["rollout"].pop("episode_seed")),
        "progress.json",
        "in 'rollout', 'episode_seed' is missing",
    ),
    "earlier format": (
        lambda r: _progress(r, lambda d: [d.update(d.pop("learner")), d.pop("rollout")]),
        "progress.json",
        "of an earlier callwm",
    ),
    "trainer without wm": (_trainer_without_wm, "trainer.pt", "no 'wm'"),
    "replay shapes": (_replay_short_reward, "replay.npz", "'reward' has shape"),
    "curves middle": (_curves_middle_line, "curves.jsonl", "line 2"),
}


@pytest.mark.parametrize("case", list(DAMAGE))
def test_damaged_run_files_are_one_line_naming_file_and_fault(run, case):
    damage, file, words = DAMAGE[case]
    damage(run)
    with pytest.raises(UserError) as info:
        train(None, resume=run)
    message = str(info.value)
    assert "\n" not in message and file in message and words in message
    assert not (run / "model.pt").exists()


def test_a_torn_last_curve_line_is_dropped_with_a_warning(run, caplog):
    with open(run / "curves.jsonl", "a") as f:
        f.write('{"step": 25, "upd')  # a kill in the middle of a write
    with caplog.at_level(logging.WARNING):
        train(None, resume=run)
    assert any("torn last line" in r.getMessage() for r in caplog.records)
    steps = [json.loads(line)["step"] for line in (run / "curves.jsonl").read_text().splitlines()]
    assert steps == [5, 10, 15, 20]
    assert json.loads((run / "train_summary.json").read_text())["steps"] == 20


def test_out_on_an_existing_run_refuses_and_names_resume(finished):
    cfg = load_config("smoke", overrides=["setting=local", *STEPS])
    before = (finished / "curves.jsonl").read_text()
    with pytest.raises(UserError, match="--resume"):
        train(cfg, out=finished)
    assert (finished / "curves.jsonl").read_text() == before
