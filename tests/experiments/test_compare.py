import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from callwm.config import load_config, with_overrides
from callwm.errors import ConfigError
from callwm.experiments.compare import _setting_config, compare
from callwm.experiments.sweep import sweep


@pytest.mark.slow
def test_smoke_compare_trains_evaluates_and_reports(smoke_cfg, tmp_path):
    cfg = with_overrides(smoke_cfg, ["eval.maps=[crossroad]"])
    out = compare(cfg, tmp_path / "cmp", settings=("local", "lsi"), jobs=2)
    report = (out / "report.md").read_text()
    for heading in (
        "## Testing results",
        "## Bandwidth and prediction accuracy",
        "## Vehicle-occupancy prediction",
        "## Pixel error of the whole BEV",
        "## Finding",
        "## Generalisation to other roads",
        "## Prediction against persistence",
        "## LSI (CALL): range and prediction error per slot",
    ):
        assert heading in report
    for column in ("avg TTC, every step (s)", "avg TTC, closing in (s)", "latent accuracy @5 (%)"):
        assert column in report
    assert "| Local obs. |" in report and "| LSI (CALL) |" in report
    assert "LSI against Local obs.: success " in report  # a paired difference, with interval
    assert "95 % interval" in report
    figures = ("learning_curves.png", "prediction_error.png", "bev_pixel_error.png")
    for fig in (*figures, "prediction_strip_lsi.png", "slot_ranges_lsi.png"):
        assert (out / "figures" / fig).read_bytes()[:4] == b"\x89PNG"
    for setting in ("local", "lsi"):
        run = out / "runs" / f"{setting}-seed0"
        m = json.loads((run / "metrics.json").read_text())
        assert m["setting"] == setting
        per = m["per_episode"]  # the episodes the report's intervals are drawn over
        assert len(per["reached"]) == m["episodes"] and sum(per["steps"]) == m["agent_steps"]
        assert isinstance(m["collapsed"], bool) and 0.0 < m["action_share"] <= 100.0
        for h in smoke_cfg.eval.horizons:
            assert 0.0 <= m[f"iou@{h}"] <= 1.0 and 0.0 <= m[f"occupancy_ap@{h}"] <= 1.0
            assert 0.0 <= m[f"latent_accuracy@{h}"] <= 100.0
            assert 0.0 <= m[f"hold_iou@{h}"] <= 1.0 and 0.0 <= m[f"hold_ego_iou@{h}"] <= 1.0
        k = max(smoke_cfg.eval.horizons)
        for curve in ("pixel_error_curve", "pixel_error_accumulated", "pixel_error_single_step"):
            assert len(m[curve]) == k and all(0.0 <= e <= 255.0 for e in m[curve])
        # one step ahead of the context, both whole-BEV curves score the same prediction
        assert m["pixel_error_single_step"][0] == pytest.approx(m["pixel_error_accumulated"][0])
        closing = m["avg_ttc_closing"]
        assert closing is None or 0.0 <= closing <= smoke_cfg.sim.reward.ttc_max
        assert (run / "config.yaml").is_file() and (run / "versions.json").is_file()
        assert any((run / "tb").iterdir())  # TensorBoard events
    lsi = json.loads((out / "runs" / "lsi-seed0" / "curves.jsonl").read_text().splitlines()[-1])
    assert "comm/range" in lsi and "comm/pred_error" in lsi

    # held-out road (eval.maps): the model trained on four_lane evaluated on the crossroad
    for setting in ("local", "lsi"):
        m = json.loads(
            (out / "runs" / f"{setting}-seed0" / "eval-crossroad" / "metrics.json").read_text()
        )
        assert m["map"] == "crossroad" and m["setting"] == setting
        assert m["agent_steps"] > 0 and m["episodes"] >= smoke_cfg.sim.agents
    assert "| Local obs. | `crossroad` |" in report

    # the scale experiment, in this process alone: its run at the preset's vehicle count
    # gives the same numbers as that of the compare above
    n = smoke_cfg.sim.vehicles
    alone = compare(smoke_cfg, tmp_path / "alone", settings=("local",), jobs=1, vehicles=[n, 2 * n])
    a, b = (
        json.loads((d / "runs" / name / "metrics.json").read_text())
        for d, name in ((alone, f"local-{n}v-seed0"), (out, "local-seed0"))
    )
    a.pop("run"), b.pop("run")
    assert a == b
    scale = (alone / "report.md").read_text().split("## Scale", 1)[1]
    assert f"| Local obs. | {n} |" in scale and f"| Local obs. | {2 * n} |" in scale


def test_sweep_rejects_a_bad_value_before_running(smoke_cfg, tmp_path):
    with pytest.raises(ConfigError, match="comm.c"):
        sweep(smoke_cfg, "comm.c", ["10", "abc"], tmp_path / "sw")
    assert not (tmp_path / "sw").exists()
    assert with_overrides(smoke_cfg, ["comm.c=10"]).comm.c == 10.0


def _children(pid: int) -> set[int]:
    """Live processes whose parent is ``pid`` (Linux /proc)."""
    out = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            out.add(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _wait(condition, limit_s: float = 120.0) -> bool:
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.2)
    return condition()


def _start_compare(tmp_path) -> tuple[subprocess.Popen, set[int]]:
    """``callwm compare --jobs 2`` on the smoke preset, once its two workers run."""
    cmd = [sys.executable, "-m", "callwm.cli", "compare", "-q", "--preset", "smoke"]
    cmd += ["--settings", "local,lsi", "--jobs", "2", "--out", str(tmp_path / "cmp")]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # two pool workers (and multiprocessing's resource tracker) once the pool is up
    assert _wait(lambda: len(_children(proc.pid)) >= 3), "the compare never started workers"
    return proc, _children(proc.pid)


@pytest.mark.skipif(sys.platform != "linux", reason="reads /proc")
def test_sigterm_to_compare_ends_its_worker_processes(tmp_path):
    proc, workers = _start_compare(tmp_path)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "interrupted" in err
    assert _wait(lambda: not any(map(_alive, workers))), "workers outlived the compare"


@pytest.mark.skipif(sys.platform != "linux", reason="reads /proc")
def test_workers_of_a_killed_compare_exit_by_themselves(tmp_path):
    proc, workers = _start_compare(tmp_path)
    proc.kill()  # SIGKILL: no cleanup in the parent at all
    proc.communicate(timeout=60)
    assert _wait(lambda: not any(map(_alive, workers))), "orphaned workers kept running"


GROUPS = "model.groups=[{agents: 1}, {agents: 1, seed: 5}]"


def test_compare_gives_model_groups_to_the_settings_that_can_hold_them():
    cfg = load_config("smoke", overrides=["setting=hetero", GROUPS])
    lsi, local = (_setting_config(cfg, s, 3) for s in ("lsi", "local"))
    assert lsi.model.groups == () and lsi.setting == "lsi" and lsi.seed == 3
    assert len(local.model.groups) == 2 and local.setting == "local"


def test_compare_of_groups_without_a_setting_to_hold_them_is_one_line(tmp_path):
    out = tmp_path / "cmp"
    proc = subprocess.run(
        [sys.executable, "-m", "callwm.cli", "compare", "--preset", "smoke", "--settings",
         "lsi,lss", "--set", GROUPS, "--out", str(out)],
        capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2 and "needs 'hetero'" in proc.stderr
    assert "Traceback" not in proc.stderr and not out.exists()
