"""train.learners: data-parallel updates over learner processes (callwm.marl.learners)."""

import json
import signal
import subprocess
import time

import numpy as np
import psutil
import pytest
import torch
import torch.distributed as dist
from callwm_process import cli

from callwm.config import load_config
from callwm.dreamer.data_parallel import DataParallel
from callwm.dreamer.nets import onehot_lookup
from callwm.errors import UserError
from callwm.marl.learners import Ranks, backend, follow, join_group, on_torchrun
from callwm.marl.runtime import make_trainer

SMOKE = ["--preset", "smoke", "--set", "setting=local"]
B, T = 4, 8


def _config(learners: int = 2):
    return load_config("smoke", overrides=["model.precision=fp32", f"train.learners={learners}"])


def _batch(cfg) -> dict:
    rng = np.random.default_rng(3)
    shape = (B, T, 8, cfg.model.image, cfg.model.image)
    return {
        "image": (rng.random(shape) < 0.2).astype(np.uint8) * 255,
        "action": rng.integers(0, 15, (B, T)),
        "reward": rng.normal(size=(B, T)).astype(np.float32),
        "is_first": np.zeros((B, T), bool),
        "is_terminal": rng.random((B, T)) < 0.05,
    }


def _share(batch: dict, rank: int, world: int) -> dict:
    rows = slice(rank * B // world, (rank + 1) * B // world)
    return {k: v[rows] for k, v in batch.items()}


def _wm_update_rank(job: dict):
    """One world-model update on this rank's share, noise seeded by rank."""
    cfg = join_group(job["cfg"])
    trainer = make_trainer(cfg, 0)
    trainer.join(DataParallel())
    rank = dist.get_rank()
    trainer.generator.manual_seed(100 + rank)
    trainer.update(_share(job["batch"], rank, dist.get_world_size()), behavior=False)
    params = dict(trainer.wm.named_parameters())
    return {n: p.grad.clone() for n, p in params.items()}, {
        n: p.detach() for n, p in params.items()
    }


def test_one_update_over_two_ranks_is_one_update_over_the_combined_batch():
    cfg = _config()
    batch = _batch(cfg)
    out = on_torchrun(2, _wm_update_rank, {"cfg": cfg, "batch": batch})
    # one process: the mean loss over both shares (each with its rank's noise), one step
    ref = make_trainer(_config(1), 0)
    ref.wm_opt.zero_grad()
    for rank in range(2):
        data = ref.to_tensors(_share(batch, rank, 2))
        with onehot_lookup():
            loss, _, _ = ref.wm.loss(data, torch.Generator().manual_seed(100 + rank))
        (loss / 2).backward()
    torch.nn.utils.clip_grad_norm_(ref.wm.parameters(), cfg.model.wm_clip, foreach=True)
    ref.wm_opt.step()
    for name, p in ref.wm.named_parameters():
        for rank in range(2):
            grads, params = out[rank]
            torch.testing.assert_close(grads[name], p.grad, rtol=1e-4, atol=1e-7)
            torch.testing.assert_close(params[name], p.detach(), rtol=1e-5, atol=1e-6)
        assert torch.equal(out[0][1][name], out[1][1][name])  # the ranks stay equal


def _full_updates_rank(job: dict):
    """Rank 0 shares out two full updates as a run does; the others follow."""
    cfg = join_group(job["cfg"])
    trainer = make_trainer(cfg, 0)
    if dist.get_rank() > 0:
        follow(trainer)
    else:
        ranks = Ranks()
        for _ in range(2):
            ranks.update(trainer, job["batch"], True)
        ranks.stop()
    state = {**trainer.wm.state_dict(), **trainer.behavior.state_dict()}
    return trainer.updates, {k: v.clone() for k, v in state.items()}


def test_full_updates_keep_every_rank_equal():
    cfg = _config()
    out = on_torchrun(2, _full_updates_rank, {"cfg": cfg, "batch": _batch(cfg)})
    (n0, s0), (n1, s1) = out[0], out[1]
    assert n0 == n1 == 2
    fresh = make_trainer(cfg, 0).behavior.state_dict()
    assert not torch.equal(s0["retnorm.high"], fresh["retnorm.high"])  # it learned
    for k in s0:
        assert torch.equal(s0[k], s1[k]), k  # weights, slow critic, return percentiles


def _files(run) -> set[str]:
    return {str(p.relative_to(run)) for p in run.rglob("*") if "tb" not in p.parts}


@pytest.mark.slow
def test_two_learners_train_write_one_run_and_resume_with_one(tmp_path):
    run = tmp_path / "run"
    steps = ["--set", "train.steps=60", "--set", "train.checkpoint_every=30"]
    proc = cli("train", *SMOKE, *steps, "--learners", "2", "--out", str(run))
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    summary = json.loads((run / "train_summary.json").read_text())
    assert summary["steps"] == 60 and summary["updates"] > 0
    ckpt = run / "checkpoints"
    assert sorted(p.name for p in ckpt.iterdir()) == ["latest", "step-000000030", "step-000000060"]
    single = tmp_path / "single"
    proc = cli("train", *SMOKE, *steps, "--out", str(single))
    assert proc.wait(timeout=600) == 0
    assert _files(run) == _files(single)  # rank 0 alone writes, the files of one learner

    # back to step 30, then on with one learner
    (ckpt / "latest").write_text("step-000000030\n")
    proc = cli("train", "--resume", str(run), "--learners", "1")
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    assert "resumes with 1 learner(s) instead of 2" in err
    assert "learners: 1" in (run / "config.yaml").read_text()
    assert json.loads((run / "train_summary.json").read_text())["steps"] == 60


def _rank_one(proc: subprocess.Popen) -> psutil.Process | None:
    """The learner of local rank 1: the second process the elastic agent spawned (the
    ranks learn their ranks after they start, so their environment does not say)."""
    ranks = []
    for child in psutil.Process(proc.pid).children(recursive=True):
        try:
            if "spawn_main" in " ".join(child.cmdline()):
                ranks.append(child)
        except psutil.Error:
            continue
    ranks.sort(key=lambda p: (p.create_time(), p.pid))
    return ranks[1] if len(ranks) == 2 else None


@pytest.mark.slow
def test_a_killed_learner_restarts_the_group_from_the_last_checkpoint(tmp_path):
    run = tmp_path / "run"
    args = ["--set", "train.steps=150", "--set", "train.checkpoint_every=30"]
    proc = cli("train", *SMOKE, *args, "--learners", "2", "--out", str(run))
    latest = run / "checkpoints" / "latest"
    deadline = time.monotonic() + 600
    while not latest.is_file() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    victim = _rank_one(proc)
    assert proc.poll() is None and victim is not None, "training ended before the kill"
    victim.send_signal(signal.SIGKILL)
    _, err = proc.communicate(timeout=900)
    assert proc.returncode == 0, err
    assert "a learner died: resuming" in err
    summary = json.loads((run / "train_summary.json").read_text())
    assert summary["steps"] == 150
    steps = [json.loads(line)["step"] for line in (run / "curves.jsonl").read_text().splitlines()]
    assert steps == sorted(set(steps)) and steps[-1] == 150  # no step logged twice


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["train.batch=5"], "train.batch (5) must split evenly over train.learners (2)"),
        (["model.device=cuda"], "torch sees no CUDA device"),
    ],
)
def test_config_errors_are_one_line(tmp_path, overrides, message):
    sets = [x for o in overrides for x in ("--set", o)]
    out = tmp_path / "run"
    proc = cli("train", *SMOKE, *sets, "--learners", "2", "--out", str(out))
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2
    assert message in err and "Traceback" not in err
    assert not out.exists()


def test_more_learners_than_gpus_is_refused(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    monkeypatch.delenv("WORLD_SIZE", raising=False)
    cfg = load_config("smoke", overrides=["train.learners=2"])
    with pytest.raises(UserError, match=r"train.learners \(2\) is more than the 1 CUDA"):
        backend(cfg)
    assert backend(load_config("smoke")) == "nccl"


def test_gloo_without_cuda(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert backend(_config()) == "gloo"


@pytest.mark.slow
def test_learners_on_ray_train_with_rollout_workers(tmp_path):
    run = tmp_path / "run"
    sets = ["--set", "train.steps=60", "--set", "train.checkpoint_every=30"]
    proc = cli("train", *SMOKE, *sets, "--learners", "2", "--workers", "1", "--out", str(run))
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    summary = json.loads((run / "train_summary.json").read_text())
    assert summary["steps"] == 60 and summary["updates"] > 0 and summary["workers"] == 1


def test_dataparallel_needs_a_group():
    if dist.is_initialized():
        pytest.skip("a process group is running")
    with pytest.raises(RuntimeError, match="not initialised"):
        DataParallel()


def test_bench_train_times_updates_by_learner_count():
    proc = cli(
        "bench", "train", "--learners", "1,2", "--preset", "smoke", "--updates", "2",
        "--rounds", "1", "--fill", "30", "--set", "train.length=8", "--json",
    )  # fmt: skip
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    result = json.loads(out)
    assert [r["learners"] for r in result["runs"]] == [1, 2]
    assert all(r["updates_per_s"] > 0 for r in result["runs"])
    assert result["runs"][0]["transitions_per_s"] == pytest.approx(
        result["runs"][0]["updates_per_s"] * 4 * 8, rel=0.01
    )
    assert set(result["scaling"]) == {"2"}


def test_bench_train_refuses_a_bad_learner_count():
    proc = cli("bench", "train", "--learners", "0,2", "--json")
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2 and "--learners takes counts >= 1" in err
