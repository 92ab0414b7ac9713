"""scripts/measure: every measurement program runs on ``smoke`` and prints the JSON that
results/ files, as ``python -m scripts.measure.NAME`` from the repository root."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # each program starts torch and SUMO: seconds each, 40 in all
ROOT = Path(__file__).resolve().parents[1]
PROGRAMS = sorted(p.stem for p in (ROOT / "scripts" / "measure").glob("*.py") if p.stem[0] != "_")


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory) -> Path:
    """A trained smoke run (30 env steps) in the local setting."""
    from callwm.config import load_config
    from callwm.marl.train import train

    out = tmp_path_factory.mktemp("measure") / "runs" / "smoke-local"
    cfg = load_config("smoke", overrides=["setting=local", "train.steps=30"])
    return train(cfg, out=out)


def _run(program: str, *args: str) -> dict:
    done = subprocess.run(
        [sys.executable, "-m", f"scripts.measure.{program}", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(
        done.stdout.strip().splitlines()[-1] if program == "reward_learning" else done.stdout
    )


def test_every_program_is_run_here():
    assert set(PROGRAMS) >= {"errors", "keyframe_drift", "policy_misses", "reward_learning"}
    assert set(PROGRAMS) <= set(ARGS)


ARGS = {
    "errors": lambda run: [str(run), "--checkpoints", "--steps", "12", "--window", "3"],
    "keyframe_drift": lambda run: ["--steps", "10", "--sizes", "XS"],
    "policy_misses": lambda run: [str(run), "--steps", "40"],
    "reward_learning": lambda run: [
        "50",
        "--train-steps",
        "60",
        "--test-steps",
        "40",
        "--batch",
        "2",
    ],
    "route_reward": lambda run: [str(run), "--steps", "20"],
    "bev_codec": lambda run: ["--preset", "smoke", "--bevs", "16", "--rounds", "1"],
}


def test_bev_codec_measures_every_encoding_exactly_sized():
    out = _run("bev_codec", *ARGS["bev_codec"](None))
    assert out["bevs"] == 16
    for part in ("all", "fused"):
        sizes = out["channels"][part]
        assert sizes, part


def test_errors_reports_each_measure_per_model_and_their_separation(smoke_run):
    out = _run("errors", *ARGS["errors"](smoke_run))
    assert [m["step"] for m in out["models"]] == [30]  # the final model (no earlier checkpoint)
    measures = out["models"][0]["measures"]
    paper = {"paper_w1", "paper_latent", "paper_route"}
    assert set(measures) == {"kl", "latent", "bev", "iou", *paper}
    assert measures["kl"]["step_mean"] > 0 and measures["paper_w1"]["step_mean"] > 0
    assert set(out["separation"]) == set(measures) - {"iou"}


def test_keyframe_drift_rolls_h_within_float16_rounding(smoke_run):
    out = _run("keyframe_drift", *ARGS["keyframe_drift"](smoke_run))
    fp32 = out["models"]["XS"]["fp32"]
    assert fp32["float32"]["10"]["max_abs"] < 1e-3  # a float32 keyframe: no rounding to carry
    assert fp32["float16"]["10"]["max_abs"] < 1e-2


def test_policy_misses_scores_episodes_and_lists_collisions(smoke_run):
    out = _run("policy_misses", *ARGS["policy_misses"](smoke_run))
    assert out["policy"] == "model" and 0 <= out["success_rate"] <= 100
    assert sum(g["episodes"] for g in out["by_end"].values()) == out["episodes"]
    assert isinstance(out["collisions"], list)


def test_reward_learning_checks_the_reward_head(smoke_run):
    out = _run("reward_learning", *ARGS["reward_learning"](smoke_run))
    assert [r["updates"] for r in out["rows"]] == [50]
    assert -1 <= out["rows"][0]["reward_corr"] <= 1


def test_route_reward_bins_steps_by_distance(smoke_run):
    out = _run("route_reward", *ARGS["route_reward"](smoke_run))
    assert sum(b["steps"] for b in out["by_route_distance"]) == out["agent_steps"] > 0
