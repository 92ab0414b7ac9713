"""``callwm frontier``: every point trained and evaluated, the figure, the table and the
finding; a second run goes on with the finished runs; bad options are one-line errors."""

import json

import pytest

import callwm.experiments.jobs as jobs
from callwm.cli import main
from callwm.config import with_overrides
from callwm.experiments.frontier import default_cs, default_seeds, frontier
from callwm.report.frontier import Point

HORIZONS = (2, 5, 10)  # the smoke preset's


def _finished(run, seed: int, bandwidth: float, ap: float) -> None:
    """A run that is done: the metrics of its evaluation, nothing to train."""
    run.mkdir(parents=True)
    m = {"eval_seed": 10_000 + seed, "bandwidth_mb": bandwidth, "success_rate": 50.0,
         **{f"{k}@{h}": ap for k in ("occupancy_ap", "iou", "hold_occupancy_ap", "hold_iou",
                                    "hold_ego_occupancy_ap", "hold_ego_iou") for h in HORIZONS}}  # fmt: skip
    (run / "metrics.json").write_text(json.dumps(m))


def test_call_is_compared_with_the_fixed_curve_in_log_bandwidth_paired_by_seed(smoke_cfg, tmp_path):
    cfg = with_overrides(smoke_cfg, ["seeds=[0,1,2]"])
    out = tmp_path / "fr"
    for seed in (0, 1, 2):
        # the fixed curve of each seed: AP 0.2 at 1e-3 MB, 0.4 at 1e-1 MB; local sends nothing
        for name, bw, ap in (("fixed-0m", 0.0, 0.1), ("fixed-5m", 1e-3, 0.2),
                             ("fixed-60m", 1e-1, 0.4), ("full", 1.0, 0.5), ("oracle", 2.0, 0.5),
                             ("call-c4", 1e-2, 0.35 + 0.01 * seed),  # the curve there: 0.3
                             ("call-c9", 1.0, 0.9)):  # fmt: skip
            _finished(out / "runs" / f"{name}-seed{seed}", seed, bw, ap)
    frontier(cfg, out, ranges=[0, 5, 60], cs=[4, 9], jobs=1)
    table = json.loads((out / "frontier.json").read_text())
    assert [p["point"] for p in table["points"]] == [
        "fixed-0m", "fixed-5m", "fixed-60m", "call-c4", "call-c9", "full", "oracle"
    ]  # fmt: skip
    c4, c9 = table["call_above_fixed"]
    d = c4["differences"]["occupancy_ap@5"]
    assert d["interval"]["mean"] == pytest.approx(0.06)  # 0.35..0.37 against 0.3
    assert 0.05 - 1e-9 <= d["interval"]["low"] < 0.06 < d["interval"]["high"] <= 0.07 + 1e-9
    assert d["seeds"] == [10_000, 10_001, 10_002] and d["outside"] == 0
    beyond = c9["differences"]["iou@10"]  # 1 MB: beyond the fixed points' bandwidths
    assert beyond == {"interval": None, "seeds": [], "outside": 3}
    assert table["floor"] == pytest.approx(1e-4)  # a decade below a tenth of 1e-3
    report = (out / "report.md").read_text()
    header = next(line for line in report.splitlines() if line.startswith("| point |"))
    assert "no success panel" in report and "success" not in header  # world_model
    assert "c = 4 lies above the curve by 0.060 [" in report
    assert "c = 9: no run within the fixed points' bandwidths" in report
    assert "| persistence: last frame held (full obs.) | 3 |" in report
    assert "interval above 0): AP @2: c9; AP @5: c9;" in report  # 0.9 against 0.5 held
    assert (out / "frontier.png").read_bytes()[:4] == b"\x89PNG"


def _one_seed(out) -> None:
    for name, bw in (("fixed-0m", 0.0), ("fixed-5m", 1e-3), ("call-c4", 1e-2), ("full", 1.0),
                     ("oracle", 2.0)):  # fmt: skip
        _finished(out / "runs" / f"{name}-seed0", 0, bw, 0.3)


def test_full_mode_adds_the_success_panel(smoke_cfg, tmp_path):
    out = tmp_path / "fr"
    _one_seed(out)
    frontier(smoke_cfg, out, ranges=[0, 5], cs=[4], mode="full", jobs=1)
    report = (out / "report.md").read_text()
    header = next(line for line in report.splitlines() if line.startswith("| point |"))
    assert "success (%)" in header and "Mode: full training" in report
    assert (
        json.loads((out / "frontier.json").read_text())["points"][0]["success_rate"]["mean"] == 50
    )


def test_the_command_prints_frontier_json(tmp_path, capsys):
    out = tmp_path / "fr"
    _one_seed(out)
    args = ["--seeds", "0", "--ranges", "0,5", "--c", "4", "--out", str(out), "--json"]
    assert main(["-q", "frontier", "--preset", "smoke", *args]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads((out / "frontier.json").read_text())
    assert printed["meta"]["seeds"] == [0] and printed["finding"].startswith(
        "In vehicle-occupancy AP"
    )


@pytest.mark.slow
def test_smoke_frontier_writes_every_point_and_resumes(smoke_cfg, tmp_path, monkeypatch):
    out = frontier(smoke_cfg, tmp_path / "fr", ranges=[0, 10], cs=[4], jobs=2)
    names = ["fixed-0m", "fixed-10m", "call-c4", "full", "oracle"]
    table = json.loads((out / "frontier.json").read_text())
    assert [p["point"] for p in table["points"]] == names
    for name in names:
        run = out / "runs" / f"{name}-seed0"
        m = json.loads((run / "metrics.json").read_text())
        assert m["setting"] == {"fixed-0m": "local", "full": "full", "oracle": "oracle"}.get(
            name, "lsi"
        )
        for h in HORIZONS:
            assert 0.0 <= m[f"iou@{h}"] <= 1.0
        assert json.loads((run / "train_summary.json").read_text())["updates"] > 0
    assert (
        json.loads((out / "runs" / "fixed-0m-seed0" / "metrics.json").read_text())["bandwidth_mb"]
        == 0
    )
    report = (out / "report.md").read_text()
    assert "## Finding" in report and "| LSI, call c = 4 | 1 |" in report
    assert (out / "frontier.png").read_bytes()[:4] == b"\x89PNG"

    def again(*args, **kwargs):
        raise AssertionError("a finished run trained or evaluated again")

    monkeypatch.setattr(jobs, "train", again)
    monkeypatch.setattr(jobs, "evaluate", again)
    before = (out / "frontier.json").read_text()
    frontier(smoke_cfg, out, ranges=[0, 10], cs=[4], jobs=1)
    assert (out / "frontier.json").read_text() == before


@pytest.mark.parametrize(
    "option",
    [
        ["--ranges", "5,ten"],
        ["--ranges", "-5"],
        ["--ranges", "5,5"],
        ["--c", ""],
        ["--seeds", "0,0"],
        ["--seeds", "1.5"],
        ["--mode", "policy"],
    ],
)
def test_bad_options_are_one_line_errors_and_leave_no_directory(option, tmp_path, capsys):
    out = tmp_path / "fr"
    assert main(["frontier", "--preset", "smoke", "--out", str(out), *option]) == 2
    err = capsys.readouterr().err
    assert err.startswith("callwm: error: ") and err.count("\n") == 1
    assert not out.exists()


def test_defaults_span_c_and_make_up_three_seeds(smoke_cfg):
    cs = default_cs(smoke_cfg)  # kl: C_SWEEP 0 .. 50 without its ends, the config's 4 between
    assert cs == [2.0, 4.0, 12.0]
    assert default_seeds(smoke_cfg) == (0, 1, 2)
    assert default_seeds(with_overrides(smoke_cfg, ["seeds=[4,1,7,9]"])) == (4, 1, 7, 9)
    assert Point("fixed", 0.0).label == "Local obs. (0 m)" and Point("call", 4.0).name == "call-c4"
