"""comm.error: paper end to end: a smoke run in process whose ranges follow the paper's
K-step error, evaluated from the ranges it ended with."""

import json

import numpy as np
import pytest

from callwm.config import load_config
from callwm.marl.checkpoints import load_ranges
from callwm.marl.evaluate import evaluate
from callwm.marl.train import train

# smoke: 20 prefill steps without errors, then a decision every 5 steps up to step 60
PAPER = ["setting=lsi", "comm.policy=call", "comm.error=paper", "comm.error_window=3"]


@pytest.mark.slow
def test_a_smoke_run_under_the_paper_error_widens_on_it_and_evaluates(tmp_path):
    cfg = load_config("smoke", overrides=[*PAPER, "comm.c=0", f"run_root={tmp_path}"])
    run = train(cfg, out=tmp_path / "run")
    curves = [json.loads(line) for line in (run / "curves.jsonl").read_text().splitlines()]
    errors = [c["comm/pred_error"] for c in curves if "comm/pred_error" in c]
    assert errors and all(e > 0 for e in errors)
    # every decision after the prefill, and its first K steps, widens: steps 25 ... 60
    assert load_ranges(run)["ranges"] == [45.0, 45.0]
    metrics = json.loads((evaluate(run) / "metrics.json").read_text())
    assert metrics["setting"] == "lsi" and np.isfinite(metrics["avg_return"])
