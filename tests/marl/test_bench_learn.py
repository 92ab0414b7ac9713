import json

import pytest

from callwm.cli import main


@pytest.mark.slow
def test_bench_learn_evaluates_at_the_start_every_interval_and_the_end(capsys, tmp_path):
    out = tmp_path / "learn"
    args = ["bench", "learn", "--json", "--preset", "smoke", "--setting", "local"]
    args += ["--set", "train.steps=40", "--eval-every", "20", "--out", str(out)]
    assert main(args) == 0
    result = json.loads(capsys.readouterr().out)
    assert [p["step"] for p in result["points"]] == [1, 20, 40]
    assert result["points"][0]["updates"] == 0 < result["points"][-1]["updates"]
    assert all("iou@5" in p and 0 <= p["success_rate"] <= 100 for p in result["points"])
    assert all(
        0 <= p["latent_accuracy@5"] <= 100 and "avg_ttc_closing" in p for p in result["points"]
    )
    assert not any("pixel_error_accumulated" in p for p in result["points"])  # curves left out
    assert 0 <= result["idle_reference"]["success_rate"] <= 100
    assert json.loads((out / "learn.json").read_text())["points"] == result["points"]
    assert (out / "learn.png").stat().st_size > 0 and (out / "model.pt").is_file()


def test_bench_learn_bad_budget_is_one_line_error(capsys, tmp_path):
    out = tmp_path / "never"
    assert main(["bench", "learn", "--minutes", "0", "--out", str(out)]) == 2
    assert "--minutes" in capsys.readouterr().err and not out.exists()
