"""The compare report's paper columns, ablation figures, generalisation and scale tables,
on run directories written here (metrics.json and curves.jsonl as evaluate and train write
them)."""

import json

from callwm.marl.evaluate import map_eval_dir
from callwm.report.experiment import write_report
from callwm.report.paper import PAPER

HORIZONS = [5, 30, 60]


def _metrics(setting: str, success: float, accuracy: float, road: str) -> dict:
    m = {
        "setting": setting,
        "map": road,
        "eval_seed": 1000,
        "success_rate": success,
        "collision_rate": 0.5,
        "avg_ttc": 9.0,
        "avg_ttc_closing": 2.0,
        "avg_return": 10.0,
        "bandwidth_mb": 0.001,
        "agent_steps": 100,
        "episodes": 4,
    }
    for h in HORIZONS:
        m[f"iou@{h}"] = 0.1
        m[f"latent_accuracy@{h}"] = accuracy - h / 10
    return m


def _run(path, setting: str, success: float, accuracy: float, roads=("crossroad",)):
    path.mkdir(parents=True)
    (path / "metrics.json").write_text(
        json.dumps(_metrics(setting, success, accuracy, "four_lane"))
    )
    curve = [{"step": s, "train/return": s / 10} for s in (10, 20, 30)]
    (path / "curves.jsonl").write_text("\n".join(json.dumps(r) for r in curve))
    for road in roads:  # the same run evaluated on another road: 20 points less success
        folder = map_eval_dir(path, road)
        folder.mkdir()
        m = _metrics(setting, success - 20, accuracy - 10, road)
        (folder / "metrics.json").write_text(json.dumps(m))
    return path


def _meta(**kw) -> dict:
    meta = {"preset": "t", "seeds": [0], "steps": 1000, "eval_steps": 400, "map": "four_lane"}
    return {**meta, "vehicles": 150, "agents": 4, "horizons": HORIZONS, **kw}


def _table(report: str, heading: str) -> list[str]:
    """The Markdown table rows under ``heading``."""
    part = report.split(f"## {heading}\n", 1)[1]
    return [line for line in part.split("\n## ")[0].splitlines() if line.startswith("| ")]


def test_tables_set_the_papers_numbers_beside_ours(tmp_path):
    runs = {
        s: [_run(tmp_path / "runs" / f"{s}-seed0", s, 70.0, 60.0)]
        for s in ("local", "lsi", "lss", "local_wp")
    }
    report = write_report(tmp_path, runs, _meta(eval_maps=["crossroad"])).read_text()

    testing = _table(report, "Testing results")
    assert testing[0].endswith("| paper: success / TTC / collision |")
    lsi = next(r for r in testing if r.startswith("| LSI (CALL) |"))
    paper = PAPER["lsi"]
    assert lsi.endswith(f"| {paper['success_rate']:g} / {paper['avg_ttc']:g} / 0.28 |")
    assert next(r for r in testing if r.startswith("| Local obs. |")).endswith("| - |")
    accuracy = _table(report, "Bandwidth and prediction accuracy")
    local = next(r for r in accuracy if r.startswith("| Local obs. |"))
    assert local.endswith("| - / 75 / 63 / 58 |")  # no bandwidth figure for local in the paper
    assert "map `four_lane` (the paper: CARLA Town04)" in report
    assert "1,000 training steps (the paper: 300k+)" in report

    for pair in ("lsi_lss", "local_local_wp"):
        assert (tmp_path / "figures" / f"ablation_{pair}.png").read_bytes()[:4] == b"\x89PNG"
    assert "## Ablation: Waypoints alone: local against local + WP" in report

    roads = _table(report, "Generalisation to other roads")
    lsi_rows = [r for r in roads if r.startswith("| LSI (CALL) |")]
    assert [r.split(" | ")[1] for r in lsi_rows] == ["`four_lane` (trained)", "`crossroad`"]
    assert lsi_rows[0].split(" | ")[2] == "70.000" and lsi_rows[1].split(" | ")[2] == "50.000"
    assert "## Scale" not in report


def test_scale_table_has_a_row_per_setting_and_vehicle_count(tmp_path):
    scale = {
        n: {s: [_run(tmp_path / "runs" / f"{s}-{n}v-seed0", s, success, 60.0, roads=())]}
        for n, success in ((150, 80.0), (250, 60.0))
        for s in ("local",)
    }
    report = write_report(tmp_path, scale[150], _meta(), scale).read_text()
    rows = _table(report, "Scale")
    assert [r.split(" | ")[1:3] for r in rows[1:]] == [["150", "80.000"], ["250", "60.000"]]
    assert "## Generalisation to other roads" not in report


def test_the_hetero_section_sets_hetero_beside_lsi_and_local_by_message_kind(tmp_path):
    runs = {}
    for setting, success, kinds in (
        ("hetero", 60.0, {"latent": 0.0006, "bev": 0.0002}),
        ("lsi", 50.0, None),
        ("local", 40.0, None),
    ):
        path = _run(tmp_path / setting, setting, success, 50.0, roads=())
        m = json.loads((path / "metrics.json").read_text())
        m["bandwidth_mb"] = 0.0 if setting == "local" else 0.0008
        m["bandwidth_by_kind"] = kinds
        (path / "metrics.json").write_text(json.dumps(m))
        runs[setting] = [path]
    report = write_report(tmp_path, runs, _meta()).read_text()
    rows = _table(report, "Heterogeneous agents")
    by = {r.split(" | ")[0].removeprefix("| "): r.split(" | ") for r in rows}
    hetero, lsi, local = (by[k] for k in ("Hetero (BEV across groups)", "LSI (CALL)", "Local obs."))
    assert hetero[-2:] == ["0.00060", "0.00020 |"]  # latents within its group, BEVs across
    assert lsi[-2:] == ["0.00080", "0.00000 |"]  # one shared model: every message latents
    assert local[-3:] == ["0.00000", "0.00000", "0.00000 |"]
    assert "Hetero against LSI (CALL): success +10.0" in report
    assert "Hetero against Local obs.: success +20.0" in report
    assert (tmp_path / "figures" / "hetero.png").stat().st_size > 0


def test_no_hetero_section_without_a_hetero_run(tmp_path):
    runs = {s: [_run(tmp_path / s, s, 50.0, 50.0, roads=())] for s in ("lsi", "local")}
    assert "## Heterogeneous agents" not in write_report(tmp_path, runs, _meta()).read_text()
