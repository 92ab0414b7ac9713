"""``train.learners`` N > 1: one run's updates data-parallel over N learner processes.

The processes are started by an existing engine: ``torchrun``'s elastic agent (its
``elastic_launch``, in this process) for in-process rollouts on one machine, or Ray
Train's ``TorchTrainer`` when the rollouts run on Ray workers (``train.workers`` > 0) or
on a cluster (``--ray-address``). A run started under ``torchrun`` itself (its
environment names the ranks) joins that group instead of launching one.

Rank 0 is the run as one learner makes it: the rollout (or the Ray worker pool), the
replay, validations, curves and checkpoints; it alone writes run files. The replay is
not sharded: rank 0 samples each batch of ``train.batch`` sequences as one learner
would and scatters ``train.batch / N`` of them to every rank, so the run learns from the
same batches whatever N is (resuming with another N changes only how a batch is split)
and its checkpoint is the one learner's. The other ranks only update (``follow``): each
update's gradients are averaged over all ranks (``callwm.dreamer.data_parallel``), so
every rank applies the same step and the weights stay equal.

Faults: a rank that dies takes the group down; the engine starts it again
(``train.learner_restarts`` times) and rank 0 resumes the run from its last checkpoint.
"""

from __future__ import annotations

import dataclasses
import datetime
import os
import shutil
import tempfile
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist

from callwm.config import Config
from callwm.dreamer.data_parallel import DataParallel
from callwm.dreamer.protocol import AgentProtocol
from callwm.errors import UserError
from callwm.io import atomic_write_text
from callwm.log import get_logger

log = get_logger(__name__)

# how long a rank waits for rank 0 (which may be validating or evaluating meanwhile)
TIMEOUT = datetime.timedelta(hours=4)


def backend(cfg: Config) -> str:
    """The collective backend of ``cfg``'s learners: NCCL on CUDA, gloo on the CPU; one
    line naming what to change where the devices do not allow ``train.learners``."""
    n, device = cfg.train.learners, cfg.model.device
    cuda = device.startswith("cuda") or (device == "auto" and torch.cuda.is_available())
    if not cuda:
        return "gloo"
    gpus = torch.cuda.device_count()
    if gpus == 0:
        raise UserError(f"model.device is '{device}' but torch sees no CUDA device; use auto")
    if n > gpus and "WORLD_SIZE" not in os.environ:
        raise UserError(
            f"train.learners ({n}) is more than the {gpus} CUDA device(s) here: one learner "
            f"per GPU; lower train.learners, or run on Ray (--ray-address) across machines"
        )
    return "nccl"


def remap(cfg: Config, n: int, run_dir: Path) -> Config:
    """``cfg`` of the run ``run_dir`` resumed with ``n`` learners, saved as its config: the
    batches stay as they are and split into ``n`` shares instead."""
    from callwm.config import validate
    from callwm.runs import save_run_config

    out = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, learners=n))
    validate(out)
    log.warning(
        "%s resumes with %d learner(s) instead of %d: each batch of %d sequences splits "
        "into %d share(s) of %d; the replay, weights and optimisers go on as saved",
        run_dir,
        n,
        cfg.train.learners,
        cfg.train.batch,
        n,
        cfg.train.batch // n,
    )
    save_run_config(run_dir, out)
    return out


def under_torchrun() -> bool:
    """Whether this process is a rank ``torchrun`` started (its environment says so)."""
    return "TORCHELASTIC_RUN_ID" in os.environ and "RANK" in os.environ


class Ranks:
    """Rank 0's side of the group: it hands each rank its share of every batch."""

    def __init__(self, marker: Path | None = None):
        self.dp = DataParallel()
        self.marker, self.synced = marker, False

    def opened(self, run_dir: Path) -> None:
        """The run's directory exists: a restarted group resumes it (``marker``)."""
        if self.marker is not None:
            atomic_write_text(self.marker, str(run_dir))

    def update(self, trainer: AgentProtocol, batch: dict[str, Any], behavior: bool):
        """One data-parallel update on a (B, T) ``batch``: rank r learns from rows
        r*B/N .. (r+1)*B/N; returns rank 0's metrics (its share's losses)."""
        if not self.synced:  # the other ranks start from rank 0's weights and optimisers
            trainer.join(self.dp)
            self._send([("sync", trainer.state_dict())] * self.dp.world)
            self.synced = True
        shares = [
            {k: np.asarray(v)[rows] for k, v in batch.items()}
            for rows in np.array_split(np.arange(len(batch["action"])), self.dp.world)
        ]
        self._send([("update", behavior, share) for share in shares])
        return trainer.update(shares[0], behavior=behavior)

    def stop(self) -> None:
        """The run is over: the other ranks return."""
        self._send([("stop",)] * self.dp.world)

    def _send(self, messages: list[tuple]) -> None:
        dist.scatter_object_list([None], messages, src=0)


def follow(trainer: AgentProtocol) -> None:
    """A rank other than 0: apply the updates rank 0 sends until it says stop."""
    trainer.join(DataParallel())
    while True:
        box: list[Any] = [None]
        dist.scatter_object_list(box, None, src=0)
        message = box[0]
        if message[0] == "stop":
            return
        if message[0] == "sync":
            trainer.load_state_dict(message[1])
            trainer.reseed()
        else:
            trainer.update(message[2], behavior=message[1])


def join_group(cfg: Config) -> Config:
    """Join the group of this process's rank (torchrun's environment names it; Ray Train
    has joined it already); returns the rank's config: one GPU per rank, or a share of
    the CPU's threads."""
    if not dist.is_initialized():  # torchrun's rank; Ray Train picks the GPU itself
        # the elastic agent keeps one store across restarts: the keys of each attempt
        # apart, or a restarted rank reads the address of a rank that died
        store, rank, world = next(dist.rendezvous("env://", timeout=TIMEOUT))
        attempt = os.environ.get("TORCHELASTIC_RESTART_COUNT", "0")
        store = dist.PrefixStore(f"callwm/attempt-{attempt}", store)
        dist.init_process_group(
            backend(cfg), store=store, rank=rank, world_size=world, timeout=TIMEOUT
        )
        if dist.get_backend() == "nccl":
            torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
    model = cfg.model
    if model.threads == 0 and dist.get_backend() == "gloo":
        model = dataclasses.replace(
            model, threads=max(1, (os.cpu_count() or 1) // cfg.train.learners)
        )
    return dataclasses.replace(cfg, model=model)


def rank_main(job: dict[str, Any]) -> Path | None:
    """One rank: rank 0 trains the run (resuming it after a restart) and returns its
    directory, the others follow and return None."""
    from callwm.marl.runtime import make_trainers

    train = job["train"]
    cfg = join_group(job["cfg"])
    if dist.get_rank() > 0:
        follow(make_trainers(cfg, cfg.seed)[0])  # one group: several refuse learners
        return None
    out, resume = job["out"], job["resume"]
    marker = None if job["marker"] is None else Path(job["marker"])
    if marker is None:  # under a torchrun of the user's: the run is --out
        if (
            int(os.environ.get("TORCHELASTIC_RESTART_COUNT", "0")) > 0
            and out is not None
            and out.exists()
        ):
            out, resume = _restart(out)
    elif marker.is_file():  # the engine restarted the group
        out, resume = _restart(Path(marker.read_text()))
    ranks = Ranks(marker)
    run_dir = None
    try:
        run_dir = train(
            None if resume else cfg,
            out=out,
            resume=resume,
            ray_address=job["ray"],
            on_step=job["on_step"],
            ranks=ranks,
        )
    except UserError as exc:  # refused: said once, not restarted
        ranks.stop()
        if marker is None:
            raise
        marker.with_suffix(".error").write_text(str(exc))
        return None
    ranks.stop()
    return run_dir


def _restart(run_dir: Path) -> tuple[Path | None, Path | None]:
    """(out, resume) of a restarted run: its last checkpoint, or a fresh start in its
    directory when it died before the first."""
    from callwm.marl.checkpoints import latest_checkpoint

    try:
        latest_checkpoint(run_dir)
    except UserError:
        log.warning("a learner died before the first checkpoint: %s starts again", run_dir)
        shutil.rmtree(run_dir)
        return run_dir, None
    log.warning("a learner died: resuming %s from its last checkpoint", run_dir)
    return None, run_dir


def launch(
    cfg: Config,
    out: str | Path | None,
    resume: str | Path | None,
    ray_address: str | None,
    train: Callable[..., Path | None],
    on_step: Callable | None = None,
) -> Path | None:
    """Train ``cfg`` with ``train.learners`` processes, rank 0 with ``train``
    (``callwm.marl.train.train``, given its ``ranks`` and ``on_step``, which must
    pickle: it travels to rank 0's process); returns the run directory (None
    on a rank other than 0 of the user's own torchrun)."""
    from callwm.marl.runtime import make_trainer

    backend(cfg)  # one-line refusals before anything starts
    if cfg.model.agent != "dreamerv3":  # a registered agent: does it update data-parallel?
        on_cpu = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, device="cpu"))
        if not hasattr(make_trainer(on_cpu, cfg.seed), "join"):
            raise UserError(
                f"the agent {cfg.model.agent!r} has no data-parallel update (a join method, "
                f"as callwm.dreamer.trainer.Trainer has): set train.learners=1"
            )
    # paths every rank reads the same, wherever its working directory is
    cfg = dataclasses.replace(cfg, run_root=str(Path(cfg.run_root).resolve()))
    out = None if out is None else Path(out).resolve()
    resume = None if resume is None else Path(resume).resolve()
    job = {"cfg": cfg, "out": out, "resume": resume, "ray": ray_address, "marker": None}
    job.update(train=train, on_step=on_step)
    if under_torchrun():
        if out is None and resume is None:
            raise UserError("under torchrun, give --out: a restarted rank 0 resumes the run there")
        return rank_main(job)
    root = Path(cfg.run_root)
    root.mkdir(parents=True, exist_ok=True)
    # in the run root (on a cluster: storage every node sees) for a restarted rank 0
    with tempfile.TemporaryDirectory(prefix=".learners-", dir=root) as tmp:
        marker = job["marker"] = Path(tmp) / "run_dir"
        if cfg.train.workers > 0 or ray_address is not None:
            _on_ray_train(job)
        else:
            _on_torchrun(job)
        error = marker.with_suffix(".error")
        if error.is_file():
            raise UserError(error.read_text())
        return Path(marker.read_text())


def on_torchrun(n: int, entry: Callable[[Any], Any], job: Any, restarts: int = 0) -> dict:
    """``entry(job)`` in ``n`` local processes started by torchrun's elastic agent (as
    ``torchrun --standalone --nproc-per-node n``), restarted ``restarts`` times when one
    fails; returns each rank's return value by rank."""
    from torch.distributed.launcher.api import LaunchConfig, elastic_launch

    config = LaunchConfig(
        min_nodes=1,
        max_nodes=1,
        nproc_per_node=n,
        run_id=uuid.uuid4().hex,
        rdzv_backend="c10d",
        rdzv_endpoint="localhost:0",  # --standalone: a free port on this machine
        max_restarts=restarts,
        monitor_interval=0.5,
        start_method="spawn",
    )
    return elastic_launch(config, entry)(job)


def _on_torchrun(job: dict[str, Any]) -> None:
    from torch.distributed.elastic.multiprocessing.errors import ChildFailedError

    t = job["cfg"].train
    try:
        on_torchrun(t.learners, rank_main, job, t.learner_restarts)
    except ChildFailedError as exc:
        raise UserError(
            f"a learner process failed {t.learner_restarts + 1} time(s) "
            f"(train.learner_restarts={t.learner_restarts}): {exc.get_first_failure()[1]}"
        ) from None


def _on_ray_train(job: dict[str, Any]) -> None:
    from callwm.marl.ray_session import import_ray, ray_session

    cfg = job["cfg"]
    import_ray()
    try:
        from ray.train import FailureConfig, RunConfig, ScalingConfig
        from ray.train.torch import TorchConfig, TorchTrainer
    except ImportError:
        raise UserError(
            "train.learners with Ray needs Ray Train: pip install 'callwm[ray]'"
        ) from None
    cuda = backend(cfg) == "nccl"
    with ray_session(job["ray"], cfg.train.workers + cfg.train.learners):
        trainer = TorchTrainer(
            _ray_rank,
            train_loop_config={"job": job},
            torch_config=TorchConfig(
                backend="nccl" if cuda else "gloo", timeout_s=int(TIMEOUT.total_seconds())
            ),
            scaling_config=ScalingConfig(
                num_workers=cfg.train.learners, use_gpu=cuda, resources_per_worker={"CPU": 1}
            ),
            run_config=RunConfig(
                name=f"callwm-{uuid.uuid4().hex[:8]}",
                storage_path=str(Path(job["marker"]).parent / "ray-train"),
                failure_config=FailureConfig(max_failures=cfg.train.learner_restarts),
            ),
        )
        try:
            trainer.fit()
        except Exception as exc:  # Ray Train wraps the rank's error
            raise UserError(f"the learners failed on Ray Train: {exc}") from None


def _ray_rank(config: dict[str, Any]) -> None:
    rank_main(config["job"])
