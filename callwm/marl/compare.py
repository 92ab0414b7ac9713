"""``callwm compare`` and ``callwm sweep``: many training runs under one budget.

``compare`` trains and evaluates every information setting under the same seeds and
budget and writes the report; ``sweep`` varies one config value (e.g. ``comm.c``) and
plots return and bandwidth against it. Each run lives in its own directory below the
output directory, so an interrupted experiment keeps its finished runs.

Runs are independent (own seed, own SUMO world, own model), so ``jobs`` of them train at
once in separate processes (libsumo holds one simulation per process); results do not
depend on ``jobs``. The worker processes end with the experiment: on an error, Ctrl-C or
SIGTERM the pool is terminated, and a worker whose parent died (SIGKILL) exits by itself.
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import os
import shutil
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from callwm.comm.error import C_SWEEP
from callwm.config import SETTINGS, Config, with_overrides
from callwm.errors import UserError
from callwm.io import atomic_write_json, atomic_write_text
from callwm.log import get_logger, setup_logging
from callwm.marl.checkpoints import load_ranges
from callwm.marl.evaluate import evaluate
from callwm.marl.train import train
from callwm.progress import progress_bar
from callwm.report.experiment import write_report
from callwm.report.plots import save_figure
from callwm.report.tables import markdown_table
from callwm.runs import create_run_dir

log = get_logger(__name__)


def _run_once(cfg: Config, run_dir: Path) -> Path:
    """Train and evaluate one configuration (skipped when already finished)."""
    if (run_dir / "metrics.json").is_file():
        log.info("%s already done, kept", run_dir)
        return run_dir
    if (run_dir / "checkpoints" / "latest").is_file() and not (run_dir / "model.pt").is_file():
        train(cfg, resume=run_dir)
    elif not (run_dir / "model.pt").is_file():
        shutil.rmtree(run_dir, ignore_errors=True)  # stopped before its first checkpoint
        train(cfg, out=run_dir)
    evaluate(run_dir)
    return run_dir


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


def _run_all(jobs: list[tuple[Config, Path]], workers: int, what: str) -> None:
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


def _meta(cfg: Config) -> dict[str, Any]:
    return {
        "preset": cfg.preset,
        "seeds": list(cfg.seeds),
        "steps": cfg.train.steps,
        "eval_steps": cfg.eval.steps,
        "map": cfg.sim.map,
        "vehicles": cfg.sim.vehicles,
        "agents": cfg.sim.agents,
        "horizons": list(cfg.eval.horizons),
    }


def compare(
    cfg: Config, out: str | Path | None = None, settings=SETTINGS, jobs: int | None = None
) -> Path:
    """Every setting under every seed; ``jobs`` runs at once (default ``default_jobs``)."""
    out_dir = create_run_dir(cfg, "compare", out, reuse=True)
    runs: dict[str, list[Path]] = {}
    todo = []
    for setting in settings:
        for seed in cfg.seeds:
            path = out_dir / "runs" / f"{setting}-seed{seed}"
            todo.append((dataclasses.replace(cfg, setting=setting, seed=seed), path))
            runs.setdefault(setting, []).append(path)
    _run_all(todo, default_jobs(cfg) if jobs is None else jobs, "compare")
    report = write_report(out_dir, runs, _meta(cfg))
    log.info("report: %s", report)
    return out_dir


def sweep(
    cfg: Config,
    param: str,
    values: list[str] | None = None,
    out: str | Path | None = None,
    jobs: int | None = None,
) -> Path:
    """Train and evaluate ``cfg`` once per value of ``param`` (and per seed). Without
    ``values``, ``comm.c`` takes ``C_SWEEP`` of its error measure: from always widening to
    never widening."""
    if values is None:
        if param != "comm.c":
            raise UserError(f"--values is needed to sweep {param} (only comm.c has defaults)")
        values = [f"{c:g}" for c in C_SWEEP[cfg.comm.error]]
    trials = [(v, with_overrides(cfg, [f"{param}={v}"])) for v in values]  # validate first
    out_dir = create_run_dir(cfg, f"sweep-{param}", out, reuse=True)

    def run_dir(value: str, seed: int) -> Path:
        return out_dir / "runs" / f"{param}={value}-seed{seed}"

    todo = [(dataclasses.replace(v, seed=s), run_dir(k, s)) for k, v in trials for s in cfg.seeds]
    _run_all(todo, default_jobs(cfg) if jobs is None else jobs, f"sweep {param}")
    iou = f"iou@{min(cfg.eval.horizons)}"
    rows = []
    for value, _ in trials:
        row: dict[str, Any] = {"value": value}
        for seed in cfg.seeds:
            m = json.loads((run_dir(value, seed) / "metrics.json").read_text())
            ranges = load_ranges(run_dir(value, seed))
            end = float(np.mean(ranges["ranges"])) if ranges is not None else float("nan")
            for key, v in (
                ("returns", m["avg_return"]),
                ("bandwidth_mb", m["bandwidth_mb"]),
                (iou, m.get(iou, float("nan"))),
                ("final_range", end),
            ):
                row.setdefault(key, []).append(v)
        rows.append(row)
    _sweep_report(out_dir, param, rows, cfg, iou)
    return out_dir


SWEEP_PANELS = (  # sweep.json key, axis label
    ("returns", "average return"),
    ("bandwidth_mb", "MB per 0.1 s"),
)


def _sweep_report(out_dir: Path, param: str, rows: list[dict], cfg: Config, iou: str) -> None:
    import matplotlib.pyplot as plt

    try:
        x = [float(r["value"]) for r in rows]
    except ValueError:  # non-numeric values: evenly spaced, labelled
        x = list(range(len(rows)))
    panels = (*SWEEP_PANELS, (iou, f"prediction IoU at {iou[4:]} steps"))
    fig, axes = plt.subplots(1, len(panels), figsize=(13, 3.4))
    for ax, (key, label) in zip(axes, panels, strict=True):
        mean = np.array([np.mean(r[key]) for r in rows])
        std = np.array([np.std(r[key]) for r in rows])
        ax.errorbar(x, mean, yerr=std, marker="o", capsize=3)
        ax.set_xlabel(param)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    fig.suptitle(f"Return, bandwidth and prediction accuracy against {param} ({cfg.setting})")
    save_figure(fig, out_dir / "sweep.png")
    keys = ("returns", "bandwidth_mb", iou, "final_range")
    table = markdown_table(
        [param, "avg return", "bandwidth (MB / 0.1 s)", f"IoU @{iou[4:]}", "final range (m)"],
        [[r["value"], *(float(np.mean(r[k])) for k in keys)] for r in rows],
        digits=4,
    )
    atomic_write_json(out_dir / "sweep.json", rows)
    atomic_write_text(
        out_dir / "report.md",
        f"# Sweep of {param}\n\nseeds {list(cfg.seeds)}, setting `{cfg.setting}`, "
        f"{cfg.train.steps} training steps; final range: the mean over the agent slots "
        f"of the ranges training ended with\n\n{table}\n![sweep](sweep.png)\n",
    )


def parse_values(text: str) -> list[str]:
    values = [v.strip() for v in text.split(",") if v.strip()]
    if not values:
        raise UserError("--values needs at least one value, e.g. --values 0,10,30")
    return values
