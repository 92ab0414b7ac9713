"""Each model group's learner in its own Ray actor (``train.group_actors``,
callwm.marl.group_actors): the same batches and, on one thread, the same updates as the
groups learning in the run's process."""

import json
import os
import shutil

import pytest
from callwm_process import cli
from test_groups import _equal, _weights

from callwm.config import load_config
from callwm.errors import ConfigError
from callwm.layout import RunDir, of_group
from callwm.marl.loop import run
from callwm.marl.ray_session import ray_session
from callwm.marl.train import InProcess, train

pytestmark = pytest.mark.slow

TWO = "model.groups=[{agents: 1}, {agents: 1, seed: 5, wm_lr: 3e-4}]"
RUN = ["setting=hetero", TWO, "model.threads=1", "train.checkpoint_every=30"]
RUN += ["train.validate_every=30"]


@pytest.fixture(scope="module")
def ray():
    with ray_session(None, 2) as ray:  # the Ray a run starts itself, kept for every run
        yield ray


@pytest.fixture(scope="module")
def runs(ray, tmp_path_factory):
    """The same smoke run of two groups, learning here and in one actor per group (the
    actors' processes kept)."""
    root = tmp_path_factory.mktemp("group-actors")
    out, pids = {}, []

    def hook(learner, rollout) -> bool:
        if learner.actors is not None and learner.actors.pids and not pids:
            pids.extend(learner.actors.pids)
        return False

    for name, actors in (("here", "false"), ("actors", "true")):
        cfg = load_config("smoke", overrides=[*RUN, f"train.group_actors={actors}"])
        with InProcess(cfg, hook) as source:
            out[name] = RunDir(run(cfg, source, out=root / name))
    return out, pids


def test_each_group_learns_in_a_process_of_its_own(runs):
    _, pids = runs
    assert len(pids) == 2 and len(set(pids)) == 2 and os.getpid() not in pids


def test_group_actors_make_the_run_the_groups_make_here(runs):
    out, _ = runs
    here, actors = out["here"], out["actors"]
    assert actors.curves.read_text() == here.curves.read_text()
    for i in (0, 1):  # the selected models, and the checkpoint's whole agents
        assert _equal(_weights(of_group(actors.model, i)), _weights(of_group(here.model, i)))
        saved = [r.checkpoint(60).trainer for r in (here, actors)]
        assert _equal(_weights(of_group(saved[1], i)), _weights(of_group(saved[0], i)))


def test_a_group_actor_run_resumes_as_the_run_here_resumes(runs, tmp_path):
    out, _ = runs
    resumed = {}
    for name in ("here", "actors"):
        copy = tmp_path / name
        shutil.copytree(out[name].path, copy)
        run_dir = RunDir(copy)
        shutil.rmtree(run_dir.checkpoint(60).path)  # back to the step-30 checkpoint
        run_dir.latest.write_text(run_dir.checkpoint(30).path.name)
        resumed[name] = RunDir(train(None, resume=copy))
    assert resumed["actors"].curves.read_text() == resumed["here"].curves.read_text()


def test_group_actors_refuse_ray_workers_and_learners():
    for extra in ("train.workers=1", "train.learners=2"):
        with pytest.raises(ConfigError, match="train.group_actors learns in one actor per group"):
            load_config("smoke", overrides=["train.group_actors=true", extra])


def test_bench_train_times_the_groups_here_and_in_actors():
    proc = cli(
        "-q", "bench", "train", "--group-actors", "--preset", "smoke", "--steps", "40", "--json"
    )
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    result = json.loads(out)
    runs = result["runs"]
    assert [r["group_actors"] for r in runs] == [False, True]
    assert runs[0]["updates"] == runs[1]["updates"] > 0  # the same run, timed twice
    assert result["speedup"] == pytest.approx(runs[0]["seconds"] / runs[1]["seconds"], rel=0.01)


def test_bench_train_takes_learners_or_group_actors():
    proc = cli("bench", "train", "--group-actors", "--learners", "1,2", "--json")
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2 and "give one" in err and "Traceback" not in err


def test_bench_train_of_group_actors_refuses_a_run_without_updates():
    proc = cli("bench", "train", "--group-actors", "--steps", "240", "--json")  # quick: 500
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2 and "within the prefill of 500 steps" in err
