"""``callwm sweep``: one config value (e.g. ``comm.c``) varied over training runs, with
return, bandwidth and prediction accuracy plotted against it."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from callwm.comm.error import C_SWEEP
from callwm.config import Config, with_overrides
from callwm.errors import UserError
from callwm.experiments.jobs import default_jobs, run_all
from callwm.io import atomic_write_json, atomic_write_text
from callwm.layout import ExperimentDir, RunDir
from callwm.marl.checkpoints import load_ranges
from callwm.report.intervals import Interval, cell, run_interval
from callwm.report.plots import save_figure
from callwm.runs import create_run_dir
from callwm.tables import markdown_table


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
    experiment = ExperimentDir(create_run_dir(cfg, f"sweep-{param}", out, reuse=True))

    def run_dir(value: str, seed: int) -> RunDir:
        return experiment.run(f"{param}={value}-seed{seed}")

    todo = [
        (dataclasses.replace(v, seed=s), run_dir(k, s).path) for k, v in trials for s in cfg.seeds
    ]
    run_all(todo, default_jobs(cfg) if jobs is None else jobs, f"sweep {param}")
    iou = f"iou@{min(cfg.eval.horizons)}"
    rows = []
    for value, _ in trials:
        row: dict[str, Any] = {"value": value}
        runs = []
        for seed in cfg.seeds:
            run = run_dir(value, seed)
            m = json.loads(run.metrics.read_text())
            ranges = load_ranges(run.path)
            m["final_range"] = float(np.mean(ranges["ranges"])) if ranges is not None else None
            runs.append(m)
        for key, metric in SWEEP_KEYS.items():
            row[key] = [m.get(metric or iou) for m in runs]
            iv = run_interval([m for m in runs if m.get(metric or iou) is not None], metric or iou)
            row[f"{key}_interval"] = None if iv is None else iv.as_dict()
        rows.append(row)
    _sweep_report(experiment, param, rows, cfg, iou)
    return experiment.path


# sweep.json key -> metrics.json key (None: the prediction IoU at the shortest horizon)
SWEEP_KEYS = {
    "success_rate": "success_rate",
    "returns": "avg_return",
    "bandwidth_mb": "bandwidth_mb",
    "iou": None,
    "final_range": "final_range",
}
SWEEP_PANELS = (  # sweep.json key, axis label
    ("returns", "average return"),
    ("bandwidth_mb", "MB per 0.1 s"),
)


def _sweep_report(
    experiment: ExperimentDir, param: str, rows: list[dict], cfg: Config, iou: str
) -> None:
    import matplotlib.pyplot as plt

    try:
        x = [float(r["value"]) for r in rows]
    except ValueError:  # non-numeric values: evenly spaced, labelled
        x = list(range(len(rows)))
    panels = (*SWEEP_PANELS, ("iou", f"prediction IoU at {iou[4:]} steps"))
    fig, axes = plt.subplots(1, len(panels), figsize=(13, 3.4))
    for ax, (key, label) in zip(axes, panels, strict=True):
        ivs = [
            r[f"{key}_interval"] or {"mean": np.nan, "low": np.nan, "high": np.nan} for r in rows
        ]
        mean = np.array([iv["mean"] for iv in ivs])
        err = np.array([[iv["mean"] - iv["low"], iv["high"] - iv["mean"]] for iv in ivs]).T
        ax.errorbar(x, mean, yerr=err, marker="o", capsize=3)
        ax.set_xlabel(param)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    fig.suptitle(f"Return, bandwidth and prediction accuracy against {param} ({cfg.setting})")
    save_figure(fig, experiment.sweep_figure)
    header = [param, "success rate (%)", "avg return", "bandwidth (MB / 0.1 s)"]
    header += [f"IoU @{iou[4:]}", "final range (m)"]
    table = markdown_table(
        header, [[r["value"], *(_cell(r[f"{k}_interval"]) for k in SWEEP_KEYS)] for r in rows]
    )
    atomic_write_json(experiment.sweep_table, rows)
    atomic_write_text(
        experiment.report,
        f"# Sweep of {param}\n\nseeds {list(cfg.seeds)}, setting `{cfg.setting}`, "
        f"{cfg.train.steps} training steps; final range: the mean over the agent slots "
        f"of the ranges training ended with. Every cell: the mean over seeds and its 95 % "
        f"interval [low, high], over seeds and each seed's agent episodes for success and "
        f"return (`callwm.report.intervals`)\n\n{table}\n"
        f"![sweep]({experiment.sweep_figure.name})\n",
    )


def _cell(iv: dict[str, float] | None) -> str:
    return cell(None if iv is None else Interval(**iv), digits=4)


def parse_values(text: str) -> list[str]:
    values = [v.strip() for v in text.split(",") if v.strip()]
    if not values:
        raise UserError("--values needs at least one value, e.g. --values 0,10,30")
    return values
