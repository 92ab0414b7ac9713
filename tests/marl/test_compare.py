import json

import pytest

from callwm.config import with_overrides
from callwm.errors import ConfigError
from callwm.marl.compare import compare, sweep
from callwm.marl.evaluate import evaluate


@pytest.mark.slow
def test_smoke_compare_trains_evaluates_and_reports(smoke_cfg, tmp_path):
    out = compare(smoke_cfg, tmp_path / "cmp", settings=("local", "lsi"), jobs=2)
    report = (out / "report.md").read_text()
    for heading in ("## Testing results", "## Bandwidth and prediction accuracy", "## Finding"):
        assert heading in report
    assert "| Local obs. |" in report and "| LSI (CALL) |" in report
    assert "LSI better" in report or "LSI not better" in report
    for fig in ("learning_curves.png", "prediction_error.png", "prediction_strip_lsi.png"):
        assert (out / "figures" / fig).read_bytes()[:4] == b"\x89PNG"
    for setting in ("local", "lsi"):
        run = out / "runs" / f"{setting}-seed0"
        m = json.loads((run / "metrics.json").read_text())
        assert m["setting"] == setting
        assert 0.0 <= m["iou@5"] <= 1.0
        assert len(m["pixel_error_curve"]) == max(smoke_cfg.eval.horizons)
        assert (run / "config.yaml").is_file() and (run / "versions.json").is_file()
        assert any((run / "tb").iterdir())  # TensorBoard events
    lsi = json.loads((out / "runs" / "lsi-seed0" / "curves.jsonl").read_text().splitlines()[-1])
    assert "comm/range" in lsi and "comm/pred_error" in lsi

    # held-out road: the model trained on four_lane evaluates on the crossroad
    held_out = evaluate(out / "runs" / "local-seed0", "crossroad")
    m = json.loads((held_out / "metrics.json").read_text())
    assert held_out.name == "eval-crossroad" and m["map"] == "crossroad"
    assert m["agent_steps"] > 0 and m["episodes"] >= smoke_cfg.sim.agents

    # the same run trained in this process, alone, gives the same numbers
    alone = compare(smoke_cfg, tmp_path / "alone", settings=("local",), jobs=1)
    a, b = (
        json.loads((d / "runs" / "local-seed0" / "metrics.json").read_text()) for d in (alone, out)
    )
    a.pop("run"), b.pop("run")
    assert a == b


def test_sweep_rejects_a_bad_value_before_running(smoke_cfg, tmp_path):
    with pytest.raises(ConfigError, match="comm.c"):
        sweep(smoke_cfg, "comm.c", ["10", "abc"], tmp_path / "sw")
    assert not (tmp_path / "sw").exists()
    assert with_overrides(smoke_cfg, ["comm.c=10"]).comm.c == 10.0
