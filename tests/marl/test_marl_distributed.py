"""Ray rollout workers (callwm.marl.distributed): one local Ray for the whole module."""

import json
import os
import shutil
import signal
import sys

import numpy as np
import pytest
import torch

from callwm.cli import main
from callwm.config import with_overrides
from callwm.dreamer.replay import Replay
from callwm.errors import UserError
from callwm.marl.distributed import RolloutWorker, train_on_ray
from callwm.marl.runtime import build_runtime
from callwm.marl.train import train

SMALL = ["train.chunk=8", "train.checkpoint_every=30"]


@pytest.fixture(scope="module")
def ray():
    import ray

    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def _same(a: dict, b: dict) -> bool:
    return all(torch.equal(a[k][n], b[k][n]) for k in a for n in a[k])


def _final_replay(run_dir) -> Replay:
    ckpt = run_dir / "checkpoints" / (run_dir / "checkpoints" / "latest").read_text().strip()
    return Replay.load(ckpt / "replay.npz")


@pytest.fixture(scope="module")
def two_workers(ray, tmp_path_factory):
    """A 2-worker smoke run; after the first chunk with updates, the workers' weights are
    read before and after one extra broadcast."""
    root = tmp_path_factory.mktemp("dist")
    from callwm.config import load_config

    cfg = load_config(
        "smoke",
        overrides=[
            "setting=local",
            f"run_root={root}",
            "train.workers=2",
            "train.broadcast_every=1000",  # only the first broadcast and the hook's
            *SMALL,
        ],
    )
    seen = {}

    def hook(learner, pool):
        if seen or learner.trainer.updates == 0:
            return
        seen["before"] = [ray.get(a.weights.remote()) for a in pool.actors]
        pool.broadcast(learner.trainer)
        seen["after"] = [ray.get(a.weights.remote()) for a in pool.actors]
        weights = learner.trainer.weights()  # on the CPU these are the live tensors
        seen["learner"] = {k: {n: t.clone() for n, t in m.items()} for k, m in weights.items()}

    run_dir = train_on_ray(cfg, out=root / "run", on_chunk=hook)
    return run_dir, seen


@pytest.mark.slow
def test_two_worker_smoke_training(two_workers):
    run_dir, _ = two_workers
    summary = json.loads((run_dir / "train_summary.json").read_text())
    assert summary["steps"] == 60 and summary["workers"] == 2 and summary["restarts"] == 0
    assert summary["updates"] > 0
    assert "workers: 2" in (run_dir / "config.yaml").read_text()
    curves = [json.loads(line) for line in (run_dir / "curves.jsonl").read_text().splitlines()]
    assert [c["step"] for c in curves] == [20, 40, 60]
    assert all(c["dist/restarts"] == 0 for c in curves)
    replay = _final_replay(run_dir)
    assert replay.streams == 4  # 2 workers x 2 agent slots
    per_worker = replay.count.reshape(2, 2).sum(1)
    assert (per_worker > 0).all()  # both worlds stream into the learner's replay
    # every env step adds at least one transition per live agent: 60 steps, >= 60 entries
    assert len(replay) >= 60
    for s in range(4):
        if replay.count[s]:
            assert replay.data["is_first"][s, 0]  # a stream starts with an agent joining


@pytest.mark.slow
def test_broadcast_weights_reach_the_workers(two_workers):
    _, seen = two_workers
    learner = seen["learner"]
    assert not any(_same(w, learner) for w in seen["before"])  # the learner had moved on
    assert all(_same(w, learner) for w in seen["after"])


@pytest.mark.slow
def test_killed_worker_is_restarted_and_replay_keeps_its_experience(ray, smoke_cfg, tmp_path):
    cfg = with_overrides(smoke_cfg, ["train.workers=2", "train.steps=120", *SMALL])
    kept = {}

    def kill_once(learner, pool):
        if kept or learner.step < 24:
            return
        kept["count"] = learner.replay.count.copy()
        kept["data"] = {k: v.copy() for k, v in learner.replay.data.items()}
        kept["step"] = learner.step
        os.kill(ray.get(pool.actors[0].pid.remote()), signal.SIGKILL)

    run_dir = train_on_ray(cfg, out=tmp_path / "run", on_chunk=kill_once)
    summary = json.loads((run_dir / "train_summary.json").read_text())
    assert kept["step"] < 120
    assert summary["steps"] == 120 and summary["restarts"] == 1
    curves = [json.loads(line) for line in (run_dir / "curves.jsonl").read_text().splitlines()]
    assert curves[-1]["dist/restarts"] == 1
    replay = _final_replay(run_dir)
    assert (replay.count >= kept["count"]).all()
    for s in range(replay.streams):  # all that was in replay at the kill is still there
        n = kept["count"][s]
        for k, v in kept["data"].items():
            assert np.array_equal(replay.data[k][s, :n], v[s, :n]), (k, s)
    assert (replay.count[:2] > kept["count"][:2]).any()  # worker 0's streams fill on


@pytest.mark.slow
def test_distributed_run_resumes_with_its_workers(two_workers, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(two_workers[0], run_dir)
    (run_dir / "checkpoints" / "latest").write_text("step-000000030\n")
    (run_dir / "train_summary.json").unlink()
    train(None, resume=run_dir)
    summary = json.loads((run_dir / "train_summary.json").read_text())
    assert summary["steps"] == 60 and summary["workers"] == 2
    steps = [
        json.loads(line)["step"] for line in (run_dir / "curves.jsonl").read_text().splitlines()
    ]
    assert steps == [20, 40, 60]
    assert _final_replay(run_dir).streams == 4


@pytest.mark.slow
def test_the_driver_validates_and_ends_with_the_selected_policy(ray, smoke_cfg, tmp_path):
    """Model selection with Ray workers: the learner validates in the driver, listening at
    worker 0's ranges (lsi), and the run's model is the best validated one."""
    cfg = with_overrides(
        smoke_cfg, ["setting=lsi", "train.workers=2", "train.validate_every=20", *SMALL]
    )
    run_dir = train_on_ray(cfg, out=tmp_path / "run")
    record = json.loads((run_dir / "selection.json").read_text())
    assert [p["step"] for p in record["points"]] == [40, 60]  # step 20 ends the prefill
    summary = json.loads((run_dir / "train_summary.json").read_text())
    assert summary["selected_step"] == record["best"]["step"]
    assert (run_dir / "model.pt").read_bytes() == (run_dir / "best.pt").read_bytes()
    # each worker's range decisions name the run's slots its own slots are
    lines = (run_dir / "range_decisions.jsonl").read_text().splitlines()
    assert {json.loads(line)["first_slot"] for line in lines} == {0, cfg.sim.agents}


def test_resume_with_another_worker_count_is_a_clear_error(two_workers, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(two_workers[0], run_dir)
    config = run_dir / "config.yaml"
    config.write_text(config.read_text().replace("workers: 2", "workers: 0"))
    with pytest.raises(UserError, match="4 replay streams"):
        train(None, resume=run_dir)


def test_bad_map_in_a_worker_is_a_user_error(ray, smoke_cfg, tmp_path):
    cfg = with_overrides(smoke_cfg, ["train.workers=1", "sim.map=no_such_map"])
    with pytest.raises(UserError, match="no_such_map"):
        train_on_ray(cfg, out=tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_worker_chunk_replays_like_an_in_process_rollout(smoke_cfg):
    """A worker's chunk, added step by step, fills a replay exactly as the in-process
    Rollout writing straight into it does (same seed, random actions)."""
    cfg = smoke_cfg
    worker = RolloutWorker(cfg, seed=5)
    rt = build_runtime(cfg, seed=5)  # a second world in this process: traci, same traffic
    try:
        direct = Replay(cfg.sim.agents, 1000, rt.rollout.obs.shape[1:])
        rt.rollout.on_step(lambda batch: batch.add_to(direct))
        for _ in range(30):
            rt.rollout.step(random=True)
        chunked = Replay(cfg.sim.agents, 1000, rt.rollout.obs.shape[1:])
        for i in range(3):
            for batches, _log in worker.collect(10, random_steps=10, start=10 * i).steps():
                for batch in batches:
                    batch.add_to(chunked)
    finally:
        rt.close()
        worker.rt.close()
    assert len(direct) > 60
    assert np.array_equal(direct.count, chunked.count)
    for k, v in direct.data.items():
        assert np.array_equal(v, chunked.data[k]), k


def test_workers_without_ray_say_how_to_install_it(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    out = tmp_path / "run"
    assert main(["train", "--preset", "smoke", "--workers", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install -e '.[ray]'" in err[0]
    assert not out.exists()


@pytest.mark.slow
def test_bench_train_reports_each_worker_count(ray, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = ["bench", "train", "--workers", "1,2", "--steps", "24", "--json"]
    assert main([*args, "--set", "setting=local", "--set", "train.chunk=8"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert [r["workers"] for r in result["runs"]] == [1, 2]
    assert all(r["env_steps_per_s"] > 0 for r in result["runs"])
    ratio = result["runs"][1]["env_steps_per_s"] / result["runs"][0]["env_steps_per_s"]
    assert result["scaling"]["2"]["env_steps_per_s"] == pytest.approx(ratio, rel=0.01)


def test_a_restarted_or_resumed_workers_link_clock_goes_on(smoke_cfg):
    """The chunk carries the worker's V2V link clock; a worker started from it (a restart
    or a resumed run's, through WorkerPool.links) numbers on past it, never back."""
    cfg = with_overrides(smoke_cfg, ["setting=lsi"])
    first = RolloutWorker(cfg, seed=5)
    try:
        chunk = first.collect(6, random_steps=6, start=0)
    finally:
        first.rt.close()
    assert chunk.link is not None and chunk.link["clock_ms"] > 0
    second = RolloutWorker(cfg, seed=6, link=chunk.link)
    try:
        later = second.collect(2, random_steps=2, start=6)
    finally:
        second.rt.close()
    assert later.link["clock_ms"] > chunk.link["clock_ms"]
    seq = dict(zip(chunk.link["senders"], chunk.link["seq"], strict=True))
    after = dict(zip(later.link["senders"], later.link["seq"], strict=True))
    assert all(after[s] >= n for s, n in seq.items() if s in after)
