"""Training runs of an experiment, several at once.

Each run lives in its own directory below the experiment's output directory, so an
interrupted experiment keeps its finished runs. Runs are independent (own seed, own SUMO
world, own model), so ``jobs`` of them train at once in separate processes (libsumo
holds one simulation per process); results do not depend on ``jobs``. The worker
processes end with the experiment: on an error, Ctrl-C or SIGTERM the pool is
terminated, and a worker whose parent died (SIGKILL) exits by itself.
"""

from __future__ import annotations

import multiprocessing
import os
import shutil
import threading
import time
from pathlib import Path

from callwm.config import Config
from callwm.layout import RunDir
from callwm.log import get_logger, setup_logging
from callwm.marl.evaluate import evaluate
from callwm.marl.train import train
from callwm.progress import progress_bar

log = get_logger(__name__)


def _run_once(cfg: Config, run_dir: Path) -> Path:
    """Train and evaluate one configuration, then evaluate it on ``eval.maps`` (each part
    skipped when already finished)."""
    run = RunDir(run_dir)
    if not run.metrics.is_file():
        _train_and_evaluate(cfg, run)
    else:
        log.info("%s already done, kept", run_dir)
    for name in cfg.eval.maps:
        if not run.map_eval(name).metrics.is_file():
            evaluate(run_dir, name)
    return run_dir


def _train_and_evaluate(cfg: Config, run: RunDir) -> None:
    if run.latest.is_file() and not run.model.is_file():
        train(cfg, resume=run.path)
    elif not run.model.is_file():
        shutil.rmtree(run.path, ignore_errors=True)  # stopped before its first checkpoint
        train(cfg, out=run.path)
    evaluate(run.path)


def default_jobs(cfg: Config) -> int:
    """Runs at once: one per ``model.threads`` cores when the threads are pinned, else 1
    (torch's default already uses every core)."""
    if cfg.model.threads <= 0:
        return 1
    return max(1, (os.cpu_count() or 1) // cfg.model.threads)


PARENT_POLL_S = 1.0  # how often a worker checks that the experiment is still running


def _worker_init() -> None:
    """A worker process: no progress bars of its own, and no life after its parent."""
    setup_logging(-1)
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(1)  # orphaned: the experiment is gone, nobody reads this run

    threading.Thread(target=watch, daemon=True).start()


def _run_job(job: tuple[Config, Path]) -> Path:
    return _run_once(*job)


def run_all(jobs: list[tuple[Config, Path]], workers: int, what: str) -> None:
    """Train and evaluate every (config, run directory), ``workers`` at a time."""
    if workers <= 1:
        for cfg, run_dir in jobs:
            log.info("%s: %s", what, run_dir.name)
            _run_once(cfg, run_dir)
        return
    log.info("%s: %d runs, %d at a time", what, len(jobs), workers)
    ctx = multiprocessing.get_context("spawn")  # fresh interpreters: one libsumo each
    # Pool, not ProcessPoolExecutor: leaving the block (a failed run, Ctrl-C, SIGTERM as
    # raised by the CLI) terminates the workers instead of waiting for their runs
    with ctx.Pool(workers, initializer=_worker_init) as pool, progress_bar() as bar:
        task = bar.add_task(what, total=len(jobs), status="")
        # a failed run stops the experiment with its own error
        for run_dir in pool.imap_unordered(_run_job, jobs):
            bar.advance(task)
            bar.update(task, status=f"done {run_dir.name}")
