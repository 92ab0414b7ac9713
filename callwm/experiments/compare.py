"""``callwm compare``: every information setting under the same seeds and budget, then
the report (``callwm.report.experiment``)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from callwm.config import Config
from callwm.experiments.jobs import default_jobs, run_all
from callwm.log import get_logger
from callwm.report.experiment import write_report
from callwm.runs import create_run_dir
from callwm.settings import compared_settings

log = get_logger(__name__)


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
    cfg: Config, out: str | Path | None = None, settings=None, jobs: int | None = None
) -> Path:
    """Every setting (default ``compared_settings``) under every seed; ``jobs`` runs at
    once (default ``default_jobs``)."""
    out_dir = create_run_dir(cfg, "compare", out, reuse=True)
    runs: dict[str, list[Path]] = {}
    todo = []
    for setting in compared_settings() if settings is None else settings:
        for seed in cfg.seeds:
            path = out_dir / "runs" / f"{setting}-seed{seed}"
            todo.append((dataclasses.replace(cfg, setting=setting, seed=seed), path))
            runs.setdefault(setting, []).append(path)
    run_all(todo, default_jobs(cfg) if jobs is None else jobs, "compare")
    report = write_report(out_dir, runs, _meta(cfg))
    log.info("report: %s", report)
    return out_dir
