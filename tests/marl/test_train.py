import json
import os
import signal
import time

import pytest
from callwm_process import cli

SMOKE = ["--preset", "smoke", "--set", "setting=local"]


@pytest.mark.slow
def test_resume_after_sigkill(tmp_path):
    run = tmp_path / "run"
    args = [*SMOKE, "--set", "train.steps=60", "--set", "train.checkpoint_every=15"]
    proc = cli("train", *args, "--out", str(run))
    latest = run / "checkpoints" / "latest"
    deadline = time.monotonic() + 600
    while not latest.is_file() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    assert proc.poll() is None, "training ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (run / "model.pt").exists()
    killed_at = json.loads(
        (run / "checkpoints" / latest.read_text().strip() / "progress.json").read_text()
    )["learner"]["step"]
    assert 15 <= killed_at < 60

    resumed = cli("train", "--resume", str(run))
    out, err = resumed.communicate(timeout=900)
    assert resumed.returncode == 0, err
    summary = json.loads((run / "train_summary.json").read_text())
    assert summary["steps"] == 60
    steps = [json.loads(line)["step"] for line in (run / "curves.jsonl").read_text().splitlines()]
    assert steps == sorted(set(steps))  # no interval logged twice across the kill
    assert steps[-1] == 60
    assert (run / "model.pt").is_file()


def test_resume_without_checkpoint_is_a_clear_error(tmp_path):
    (tmp_path / "config.yaml").write_text("seed: 0\n")
    proc = cli("train", "--resume", str(tmp_path))
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2
    assert "no checkpoint" in err and "Traceback" not in err
