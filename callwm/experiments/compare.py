"""``callwm compare``: every information setting under the same seeds and budget, then
the report (``callwm.report.experiment``)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from callwm.config import Config, with_overrides
from callwm.experiments.jobs import default_jobs, run_all
from callwm.layout import ExperimentDir
from callwm.log import get_logger
from callwm.report.experiment import write_report
from callwm.runs import create_run_dir
from callwm.settings import compared_settings, setting_named
from callwm.sim import maps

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


def _setting_config(cfg: Config, setting: str, seed: int) -> Config:
    """``cfg`` for one run of ``setting``; a setting whose receivers decode every sender
    with one shared model (``lsi``, ``lss``) runs without ``model.groups``: the
    homogeneous case that ``hetero``'s groups are compared with."""
    cfg = dataclasses.replace(cfg, setting=setting, seed=seed)
    if len(cfg.model.groups) > 1 and setting_named(setting).one_model:
        cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, groups=()))
    return cfg


def compare(
    cfg: Config,
    out: str | Path | None = None,
    settings=None,
    jobs: int | None = None,
    vehicles: list[int] | None = None,
) -> Path:
    """Every setting (default ``compared_settings``) under every seed, and with
    ``vehicles`` at each of those background-vehicle counts (the scale experiment; the
    first count is the report's main one); ``jobs`` runs at once (default
    ``default_jobs``)."""
    for name in (cfg.sim.map, *cfg.eval.maps):
        maps.check(name)  # before any directory is made
    counts = [cfg.sim.vehicles] if not vehicles else list(vehicles)
    worlds = {n: with_overrides(cfg, [f"sim.vehicles={n}"]) for n in counts}  # in range
    experiment = ExperimentDir(create_run_dir(cfg, "compare", out, reuse=True))
    scale: dict[int, dict[str, list[Path]]] = {}
    todo = []
    for n, world in worlds.items():
        for setting in compared_settings() if settings is None else settings:
            for seed in cfg.seeds:
                name = f"{setting}-seed{seed}" if not vehicles else f"{setting}-{n}v-seed{seed}"
                path = experiment.run(name).path
                todo.append((_setting_config(world, setting, seed), path))
                scale.setdefault(n, {}).setdefault(setting, []).append(path)
    run_all(todo, default_jobs(cfg) if jobs is None else jobs, "compare")
    meta = {**_meta(cfg), "vehicles": counts[0], "eval_maps": list(cfg.eval.maps)}
    report = write_report(experiment.path, scale[counts[0]], meta, scale if vehicles else None)
    log.info("report: %s", report)
    return experiment.path
