import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from callwm.bev.frame import CHANNEL_INDEX
from callwm.config import CurriculumStage, load_config
from callwm.errors import ConfigError
from callwm.layout import RunDir
from callwm.marl.curriculum import Stage, stages
from callwm.marl.distributed import RolloutWorker
from callwm.marl.train import train

BOUNDARY = 20  # the second stage's step
CURRICULUM = (
    "train.curriculum=[{step: 0, vehicles: 4, ego_path: fixed, waypoints: false},"
    f" {{step: {BOUNDARY}, vehicles: 12, ego_path: random, waypoints: true}}]"
)
RUN = ["setting=local", "train.steps=60", "train.prefill=10", "train.checkpoint_every=30"]
RUN += ["sim.lane_changes=2", CURRICULUM]


def test_a_stage_keeps_what_it_leaves_out_from_the_stage_before(tmp_path):
    file = tmp_path / "cur.yaml"
    file.write_text(
        "train:\n  curriculum:\n"
        "    - {step: 100, vehicles: 50, ego_path: fixed, waypoints: false}\n"
        "    - {step: 800, vehicles: 150}\n"
        "    - {step: 1700, ego_path: random}\n"
    )
    cfg = load_config("smoke", config_file=file, overrides=["sim.vehicles=30"])
    assert cfg.train.curriculum[1] == CurriculumStage(step=800, vehicles=150)
    assert stages(cfg) == [
        Stage(-1, 0, 30, "random", True),  # the config's own world before step 100
        Stage(0, 100, 50, "fixed", False),
        Stage(1, 800, 150, "fixed", False),
        Stage(2, 1700, 150, "random", False),
    ]


@pytest.mark.parametrize(
    "stages_text, words",
    [
        ("[{step: 5, vehicles: 1}, {step: 5, vehicles: 2}]", ["steps must increase", "5, 5"]),
        ("[{step: 9, vehicles: 1}, {step: 3, vehicles: 2}]", ["steps must increase"]),
        ("[{step: 0}]", ["train.curriculum[0]", "sets nothing"]),
        ("[{step: 0, cars: 3}]", ["train.curriculum[0].cars", "vehicles"]),
        ("[{step: 0, ego_path: left}]", ["train.curriculum[0].ego_path", "'fixed'"]),
        ("[{step: 0, waypoints: 2}]", ["train.curriculum[0].waypoints", "bool"]),
        ("[{step: 0, vehicles: 3000}]", ["train.curriculum.vehicles", "[0, 2000]"]),
        ("[3]", ["train.curriculum[0]", "mapping"]),
        ("5", ["train.curriculum", "list of mappings"]),
    ],
)
def test_a_bad_stage_list_is_one_line_naming_the_stage(stages_text, words):
    with pytest.raises(ConfigError) as info:
        load_config("smoke", overrides=[f"train.curriculum={stages_text}"])
    message = str(info.value)
    assert "\n" not in message and all(w in message for w in words), message


def test_the_cli_refuses_a_bad_stage_list_before_the_run_directory_exists(tmp_path):
    out = tmp_path / "run"
    bad = "train.curriculum=[{step: 10, vehicles: 5}, {step: 10, vehicles: 9}]"
    proc = subprocess.run(
        [sys.executable, "-m", "callwm.cli", "train", "--preset", "smoke", "--set", bad]
        + ["--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        stdin=subprocess.DEVNULL,
    )
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "train.curriculum" in proc.stderr
    assert not out.exists()


def test_the_paper_preset_runs_the_papers_warm_start_on_town04():
    cfg = load_config("paper")
    assert cfg.sim.map == "town04"
    assert [(s.step, s.vehicles, s.ego_path, s.waypoints) for s in stages(cfg)[1:]] == [
        (0, 50, "fixed", False),
        (80_000, 150, "fixed", True),
        (170_000, 250, "random", True),
    ]


def _watch(seen):
    """An ``on_step`` hook recording, after each env step, the world the agents drove in."""

    def hook(learner, rollout):
        world = rollout.env.world
        seen.append(
            {
                "step": learner.step,
                "vehicles": len(world.bg.ids),
                "lane_changes": [r.lane_changes for r in world.fleet.routes],
                "route_px": int(rollout.obs[:, CHANNEL_INDEX["ego_route"]].max()),
                "updates": learner.trainer.updates,
                "replay": len(learner.replay),
                "replay_id": id(learner.replay),
            }
        )
        return False

    return hook


@pytest.fixture(scope="module")
def staged_run(tmp_path_factory):
    seen = []
    cfg = load_config("smoke", overrides=RUN)
    run = train(cfg, out=tmp_path_factory.mktemp("curriculum") / "run", on_step=_watch(seen))
    return run, seen


def test_the_world_changes_at_the_stage_boundary_and_learning_carries_on(staged_run):
    run, seen = staged_run
    before = [s for s in seen if s["step"] <= BOUNDARY]  # env steps 1..20: stage 0
    after = [s for s in seen if s["step"] > BOUNDARY]
    assert len(before) == BOUNDARY and len(after) == 60 - BOUNDARY
    assert max(s["vehicles"] for s in before) <= 4
    assert min(s["vehicles"] for s in after) > 4  # the new episode has stage 1's traffic
    assert all(c == 0 for s in before for c in s["lane_changes"])  # fixed paths
    assert all(s["route_px"] == 0 for s in before)  # BEVs without waypoints
    assert all(s["route_px"] > 0 for s in after)
    # one replay and one learner throughout: the replay grows and the updates go on
    assert len({s["replay_id"] for s in seen}) == 1
    replay = [s["replay"] for s in seen]
    assert replay == sorted(replay) and replay[BOUNDARY] > replay[BOUNDARY - 1]
    assert 0 < before[-1]["updates"] < after[-1]["updates"]
    curves = [json.loads(line) for line in (run / "curves.jsonl").read_text().splitlines()]
    assert [(c["step"], c["curriculum/stage"]) for c in curves] == [(20, 0), (40, 1), (60, 1)]
    assert [c["curriculum/vehicles"] for c in curves] == [4, 12, 12]
    assert json.loads(RunDir(run).curriculum.read_text()) == {
        "index": 1,
        "step": BOUNDARY,
        "vehicles": 12,
        "ego_path": "random",
        "waypoints": True,
    }


def test_resume_continues_in_the_stage_of_its_checkpoint(staged_run, tmp_path):
    finished, _ = staged_run
    run = shutil.copytree(finished, tmp_path / "run")
    (run / "checkpoints" / "latest").write_text("step-000000030\n")  # in stage 1
    RunDir(run).curriculum.unlink()
    seen = []
    train(None, resume=run, on_step=_watch(seen))
    assert seen[0]["step"] == 31 and len(seen) == 30
    assert 4 < seen[0]["vehicles"] <= 12  # stage 1's traffic, not 4 nor the config's 20
    assert seen[0]["route_px"] > 0
    assert json.loads(RunDir(run).curriculum.read_text())["index"] == 1


def test_a_ray_worker_applies_the_stage_of_the_steps_it_collects():
    cfg = load_config("smoke", overrides=RUN)
    worker = RolloutWorker(cfg, seed=3)
    try:
        counts = []
        for start in (0, 10, BOUNDARY, 30):
            worker.collect(5, random_steps=5, start=start)
            counts.append(len(worker.rt.env.world.bg.ids))
            px = worker.rt.rollout.obs[:, CHANNEL_INDEX["ego_route"]].max()
            assert (px > 0) == (start >= BOUNDARY)
    finally:
        worker.rt.close()
    assert max(counts[:2]) <= 4 < min(counts[2:])
    assert np.all(np.array(counts) <= 12)
