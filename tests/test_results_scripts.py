"""scripts/: filing names runs relative, the budget summary joins a run's training with its
longest measurement, and a block naming what is not there is a one-line error."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # scripts/, the programs beside the package
from scripts import renderers  # noqa: E402
from scripts.renderers.learn import budget, wilson  # noqa: E402


def test_wilson_interval_of_a_share():
    lo, hi = wilson(50.0, 100)
    assert round(lo, 1) == 40.4 and round(hi, 1) == 59.6
    lo, hi = wilson(100.0, 10)  # all successes: the interval stays below 100 %
    assert 69 < lo < 73 and hi == pytest.approx(100)


def _learn(run: str, seed: int) -> dict:
    point = {"step": 400, "updates": 90, "train_minutes": 20.0, "success_rate": 80.0}
    selected = {**point, "episodes": 20, "collision_rate": 0.0}
    return {
        "command": f"callwm bench learn --set seed={seed} --out {run}",
        "label": f"seed {seed}",
        "result": {
            "run": run,
            "setting": "local",
            "points": [point],
            "final": point,
            "eval_steps": 400,
            "selected": selected,
            "idle_reference": {"success_rate": 60.0},
        },
    }


def _measured(run: str, policy: str, rate: float) -> dict:
    res = {"run": run, "updates": 90, "steps": 3200, "policy": policy, "episodes": 160}
    return {"result": {**res, "success_rate": rate, "by_end": {}}}


def test_budget_takes_the_longest_drive_and_the_idle_of_the_same_seed():
    learn = {"name": "l", "date": "2026-12-20", "runs": [_learn("runs/A", 0), _learn("runs/B", 1)]}
    measured = {
        "name": "m",
        "date": "2026-12-21",
        "runs": [_measured("runs/A", "idle", 65.0), _measured("runs/A", "model", 90.0)],
    }
    rows = budget([learn, measured]).splitlines()[2:4]
    a, b = (row.strip("| ").split(" | ") for row in rows)
    assert a[5:9] == ["3,200", "**90.0** (84-94)", "160", "65.0"]  # measured over 3,200 steps
    assert b[5:9] == ["400", "**80.0** (58-92)", "20", "60.0"]  # its own selected point


def test_a_block_of_no_file_or_no_kind_is_an_error():
    with pytest.raises(FileNotFoundError):
        renderers.render("<!-- results no-such-file learn -->\n<!-- /results -->")
    with pytest.raises(ValueError, match="no table kind"):
        renderers.render("<!-- results bench-sim nosuchkind -->\n<!-- /results -->")


def test_render_check_passes_on_the_docs_and_says_nothing():
    done = subprocess.run(
        [sys.executable, "scripts/results.py", "render", "--check"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0 and done.stdout == "", done.stdout + done.stderr
