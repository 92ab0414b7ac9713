"""``callwm frontier``: the bandwidth–accuracy frontier of fixed ranges against ``call``.

Every point (``callwm.report.frontier.Point``) trains the same task under the same seeds:
``lsi`` under each fixed range (0 m is the ``local`` setting: no link, nothing sent),
``lsi`` under ``call`` at each c, ``full`` and ``oracle``. Each run is trained and
evaluated as in ``compare`` (``callwm.experiments.jobs``: one run directory per point and
seed, finished runs kept, so running the same command again goes on with the rest), in
``train.mode`` ``world_model`` (the default: the world model alone learns, on the
keep-lane drive; the prediction axes) or ``full``; then the report draws prediction
accuracy against bandwidth (``callwm.report.frontier``).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

from callwm.comm.error import C_SWEEP
from callwm.config import Config, with_overrides
from callwm.errors import UserError
from callwm.experiments.jobs import default_jobs, run_all
from callwm.layout import ExperimentDir, RunDir
from callwm.log import get_logger
from callwm.report.frontier import Point, write_frontier_report
from callwm.runs import create_run_dir
from callwm.sim import maps

log = get_logger(__name__)

RANGES = (0.0, 5.0, 10.0, 20.0, 40.0, 60.0)  # m: the fixed ranges drawn by default
SEEDS = 3  # seeds each point trains with at least, by default


def default_cs(cfg: Config) -> list[float]:
    """Three values of c across its unit: the lowest and highest of ``C_SWEEP`` that
    neither always nor never widen (its ends left out), and the config's own c between
    them (or the middle value, where the config's c is not between them)."""
    if cfg.comm.error not in C_SWEEP:
        raise UserError(f"comm.error '{cfg.comm.error}' has no default values of c; give --c")
    inner = sorted(C_SWEEP[cfg.comm.error])[1:-1]
    low, high = inner[0], inner[-1]
    middle = cfg.comm.c if low < cfg.comm.c < high else inner[len(inner) // 2]
    return sorted({low, middle, high})


def default_seeds(cfg: Config) -> tuple[int, ...]:
    """The config's seeds, made up to ``SEEDS`` with the next unused whole numbers."""
    seeds = list(cfg.seeds)
    n = 0
    while len(seeds) < SEEDS:
        if n not in seeds:
            seeds.append(n)
        n += 1
    return tuple(seeds)


def points(ranges: list[float], cs: list[float]) -> list[Point]:
    return [
        *(Point("fixed", r) for r in ranges),
        *(Point("call", c) for c in cs),
        Point("full"),
        Point("oracle"),
    ]


def _overrides(point: Point, mode: str) -> list[str]:
    """The config of ``point``'s runs."""
    if point.kind == "fixed" and point.value == 0:
        own = ["setting=local"]  # no link: the agent's own sensor, nothing sent
    elif point.kind == "fixed":
        own = ["setting=lsi", "comm.policy=fixed", f"comm.fixed_range={point.value}"]
    elif point.kind == "call":
        own = ["setting=lsi", "comm.policy=call", f"comm.c={point.value}"]
    else:
        own = [f"setting={point.kind}"]
    return [*own, f"train.mode={mode}"]


def frontier(
    cfg: Config,
    out: str | Path | None = None,
    ranges: list[float] | None = None,
    cs: list[float] | None = None,
    mode: str = "world_model",
    jobs: int | None = None,
) -> Path:
    """Train and evaluate every point under every seed of ``cfg.seeds``, then write the
    report; returns the experiment's directory. ``ranges`` default to ``RANGES``, ``cs``
    to ``default_cs``."""
    for name in (cfg.sim.map, *cfg.eval.maps):
        maps.check(name)  # before any directory is made
    ranges = list(RANGES) if ranges is None else ranges
    cs = default_cs(cfg) if cs is None else cs
    if len(set(ranges)) != len(ranges) or len(set(cs)) != len(cs):
        raise UserError("give each range and each c once")
    every = points(ranges, cs)
    trials = {p: with_overrides(cfg, _overrides(p, mode)) for p in every}  # validate first
    experiment = ExperimentDir(create_run_dir(cfg, "frontier", out, reuse=True))

    def run_dir(point: Point, seed: int) -> RunDir:
        return experiment.run(f"{point.name}-seed{seed}")

    todo = [
        (dataclasses.replace(trials[p], seed=s), run_dir(p, s).path)
        for p in every
        for s in cfg.seeds
    ]
    run_all(todo, default_jobs(cfg) if jobs is None else jobs, "frontier")
    runs = {p: [json.loads(run_dir(p, s).metrics.read_text()) for s in cfg.seeds] for p in every}
    write_frontier_report(experiment, runs, _meta(cfg, ranges, cs, mode))
    log.info("report: %s", experiment.report)
    return experiment.path


def _meta(cfg: Config, ranges: list[float], cs: list[float], mode: str) -> dict[str, Any]:
    e = cfg.eval
    return {
        "preset": cfg.preset,
        "seeds": list(cfg.seeds),
        "steps": cfg.train.steps,
        "eval_steps": e.steps,
        "prediction_steps": e.steps if e.prediction_steps is None else e.prediction_steps,
        "horizons": list(e.horizons),
        "error": cfg.comm.error,
        "ranges": ranges,
        "cs": cs,
        "mode": mode,
    }


def parse_numbers(text: str, option: str) -> list[float]:
    """The comma-separated numbers of ``option`` (``--ranges``, ``--c``)."""
    parts = [p.strip() for p in text.split(",") if p.strip()]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if not values:
        raise UserError(
            f"{option} takes comma-separated numbers, e.g. {option} 0,10,20; got '{text}'"
        )
    return values
