"""The sweep's table: mean and 95 % interval over seeds and episodes, on runs already
finished (a sweep resumed with --out keeps them and trains nothing)."""

import json

import numpy as np

from callwm.config import with_overrides
from callwm.experiments.sweep import sweep


def _finished(run, success: int, seed: int) -> None:
    run.mkdir(parents=True)
    reached = [10] * success + [0] * (10 - success)
    per = {"reached": reached * 4, "planned": [10] * 40, "returns": [float(r) for r in reached] * 4,
           "steps": [50] * 40, "collided": [r == 0 for r in reached] * 4}  # fmt: skip
    m = {"eval_seed": seed, "success_rate": 10.0 * success, "avg_return": float(np.mean(reached)),
         "bandwidth_mb": 0.01, "iou@2": 0.2 + seed / 100, "per_episode": per}  # fmt: skip
    (run / "metrics.json").write_text(json.dumps(m))


def test_sweep_table_gives_each_value_an_interval_over_seeds_and_episodes(smoke_cfg, tmp_path):
    cfg = with_overrides(smoke_cfg, ["seeds=[0,1]"])
    out = tmp_path / "sw"
    for value, success in (("1", 2), ("4", 8)):
        for seed in (0, 1):
            _finished(out / "runs" / f"comm.c={value}-seed{seed}", success, seed)
    sweep(cfg, "comm.c", ["1", "4"], out)
    rows = json.loads((out / "sweep.json").read_text())
    high = rows[1]["success_rate_interval"]
    assert high["mean"] == 80.0 and 60.0 < high["low"] < 80.0 < high["high"] <= 100.0
    assert rows[0]["success_rate_interval"]["high"] < high["low"]  # the two values apart
    table = [r for r in (out / "report.md").read_text().splitlines() if r.startswith("| 4 |")]
    assert table[0].startswith(f"| 4 | 80.0000 [{high['low']:.4f}, {high['high']:.4f}] |")
    assert rows[0]["final_range_interval"] is None  # no ranges.json: left undefined
    assert (out / "sweep.png").read_bytes()[:4] == b"\x89PNG"
