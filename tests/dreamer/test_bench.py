import json

import pytest
import torch

from callwm.cli import main


def run_json(capsys, *args):
    assert main(["bench", "model", "--json", *args]) == 0
    return json.loads(capsys.readouterr().out)


def test_bench_model_params_counts_every_part(capsys):
    s = run_json(capsys, "--size", "S", "--params")
    parts = s["params_world_model"] + s["params_actor"] + s["params_critic"]
    assert s["params_total"] == parts
    assert s["params_world_model"] > s["params_encoder"] + s["params_rssm"] + s["params_decoder"]
    large = run_json(capsys, "--size", "L", "--params")
    assert 70e6 < large["params_total"] < 85e6  # the paper's "77M" for L
    assert "updates_per_s" not in large


def test_bench_model_reports_throughput(capsys):
    out = run_json(
        capsys, "--size", "XS", "--image", "16", "--batch", "2", "--length", "4",
        "--updates", "1", "--agents", "3",
    )  # fmt: skip
    for key in ("updates_per_s", "transitions_per_s", "policy_step_ms"):
        assert out[key] > 0
    rate = 2 * 4 * out["updates_per_s"]  # batch x length transitions per update
    assert abs(out["transitions_per_s"] - rate) <= 0.01 * rate + 0.1
    assert out["policy_agents"] == 3
    table = out["phases"]
    assert set(table) == {
        "wm_forward", "wm_backward", "imagination", "ac_heads", "ac_losses", "ac_backward",
        "optimiser",
    }  # fmt: skip
    assert abs(sum(p["share"] for p in table.values()) - 1.0) < 0.01
    # matmuls and convolutions in every phase but the optimiser; backward costs more
    assert all(table[p]["gflop"] > 0 for p in table if p != "optimiser")
    assert table["wm_backward"]["gflop"] > table["wm_forward"]["gflop"]
    assert out["gflop_per_update"] == pytest.approx(
        sum(p["gflop"] for p in table.values()), abs=1e-3
    )
    assert out["peak_gflops"] > 0 and 0 < out["peak_share"] == pytest.approx(
        out["gflops"] / out["peak_gflops"], rel=0.01
    )


def test_bench_model_bad_image_is_one_line_error(capsys):
    assert main(["bench", "model", "--image", "48", "--params"]) == 2
    err = capsys.readouterr().err
    assert "power of two" in err and err.count("\n") == 1


def test_bench_model_times_by_the_clock_it_is_given(capsys, monkeypatch):
    from callwm.bench import model

    ticks = iter(range(10**6))  # a clock that advances 1 s per reading
    monkeypatch.setitem(model.CLOCKS, "cpu", lambda: float(next(ticks)))
    out = run_json(
        capsys, "--size", "XS", "--image", "16", "--batch", "2", "--length", "4",
        "--updates", "1", "--agents", "3", "--clock", "cpu",
    )  # fmt: skip
    assert out["clock"] == "cpu"
    assert out["s_per_update"] == 1.0  # one reading before and one after the update
    assert out["policy_step_ms"] == pytest.approx(1000 / 20)  # 20 steps, 1 s
    blocks = {name: 2.0 if name == "optimiser" else 1.0 for name in out["phases"]}
    assert {name: p["s"] for name, p in out["phases"].items()} == blocks  # blocks per update


def test_bench_model_cpu_clock_refuses_a_gpu(capsys, monkeypatch):
    class OnGpu:  # what the bench sees of a trainer on a CUDA device
        def __init__(self, *args, **kwargs):
            self.device = torch.device("cuda")

    monkeypatch.setattr("callwm.bench.model.Trainer", OnGpu)
    assert main(["bench", "model", "--size", "XS", "--image", "16", "--clock", "cpu"]) == 2
    assert "--clock cpu" in capsys.readouterr().err
