"""callwm bench learn: one training run evaluated at fixed intervals, as a learning curve.

The run trains as ``callwm train`` would (its directory holds the config, curves and
model) and stops at ``train.steps`` or after ``--minutes`` of training, whichever comes
first. After the first env step (no update yet), every ``--eval-every`` env steps and at
the end, the current policy is evaluated as ``callwm evaluate`` does (its mode, on the
held-out traffic seed, listening at the ranges training has reached): success rate,
collision rate, return, TTC and, unless ``--no-prediction``, prediction IoU. The clock
counts training only, not the evaluations (a validation that ``train.validate_every``
asks for is part of training and counts). Every agent keeping its lane and speed (the
idle action) on the same seed gives the reference level a policy has to beat. With
``train.validate_every`` the run ends with its best validated policy
(``callwm.marl.selection``); that policy is evaluated once more at the end, as
``selected``: what ``callwm evaluate`` of the run reports, over ``--selected-steps`` env
steps (3,200 by default: a 400-step point holds 20-odd agent episodes, so one episode
moves its success by several points), beside the idle action over the same steps
(``selected_idle``).

``learn.json`` (the printed JSON) and ``learn.png`` (the curves against training minutes)
are written into the run directory.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from callwm.errors import UserError
from callwm.io import atomic_write_json
from callwm.options import config_arguments

if TYPE_CHECKING:
    from callwm.config import Config
    from callwm.marl.learner import Learner
    from callwm.marl.rollout import Rollout

CURVE_KEYS = ("success_rate", "collision_rate", "avg_return")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    config_arguments(parser)
    parser.add_argument("--setting", help="information setting (default: the preset's)")
    parser.add_argument(
        "--minutes", type=float, default=20.0, help="training wall-time budget (default 20)"
    )
    parser.add_argument(
        "--eval-every", type=int, default=500, metavar="STEPS", help="env steps between evaluations"
    )
    parser.add_argument(
        "--no-prediction", action="store_true", help="skip prediction accuracy (faster)"
    )
    parser.add_argument(
        "--selected-steps",
        type=int,
        default=3200,
        metavar="STEPS",
        help="env steps the selected policy is evaluated over at the end (default 3200)",
    )
    parser.add_argument("--out", metavar="DIR", help="run directory (default: a new one in runs/)")


def run(args: argparse.Namespace) -> dict[str, Any]:
    from callwm.config import load_config
    from callwm.layout import RunDir
    from callwm.marl.checkpoints import load_ranges
    from callwm.marl.evaluate import idle_metrics, measure, trained_agents
    from callwm.marl.train import train
    from callwm.progress import progress_bar

    if args.minutes <= 0:
        raise UserError(f"--minutes takes a positive number, got {args.minutes}")
    if args.eval_every < 1:
        raise UserError(f"--eval-every takes env steps >= 1, got {args.eval_every}")
    if args.selected_steps < 1:
        raise UserError(f"--selected-steps takes env steps >= 1, got {args.selected_steps}")
    overrides = list(args.overrides)
    if args.setting:
        overrides.append(f"setting={args.setting}")
    cfg = load_config(args.preset, args.config, overrides)
    if cfg.train.workers > 0:
        raise UserError("bench learn trains with in-process rollouts: set train.workers=0")

    curve = Curve(cfg, args.minutes, args.eval_every, not args.no_prediction)
    curve.result["command"] = shlex.join(["callwm", *sys.argv[1:]])
    prediction = curve.prediction
    run_dir = train(cfg, out=args.out, on_step=curve)
    run = RunDir(run_dir)
    # the curve as the rank that trained wrote it (another process with train.learners)
    result = json.loads(run.learn_result.read_text())
    result["run"] = str(run_dir)
    summary = json.loads(run.summary.read_text())
    add_validations(result, run_dir)
    if "selected_step" in summary:
        long = dataclasses.replace(
            cfg, eval=dataclasses.replace(cfg.eval, steps=args.selected_steps)
        )
        with progress_bar(transient=True) as bar:
            trainers = trained_agents(run_dir, cfg)
            metrics, _ = measure(long, trainers, bar, prediction, load_ranges(run_dir))
            result["selected_idle"] = idle_metrics(long, trainers, bar)
        step, updates = summary["selected_step"], summary["selected_updates"]
        result["selected"] = {
            "step": step,
            "updates": updates,
            "steps": args.selected_steps,
            **_scalars(metrics),
        }
    atomic_write_json(run.learn_result, result)
    result["png"] = str(plot_learning(result, run.learn_figure))
    return result


class Curve:
    """The per-step hook of ``callwm.marl.train.train`` that evaluates the policy every
    ``eval_every`` env steps and ends training after ``minutes`` of it; every point goes
    into ``learn.json`` at once. A plain object, so that it travels to the process that
    trains (rank 0 of ``train.learners``)."""

    def __init__(self, cfg: Config, minutes: float, eval_every: int, prediction: bool):
        self.cfg, self.minutes, self.eval_every = cfg, minutes, eval_every
        self.prediction = prediction
        self.points: list[dict[str, Any]] = []
        self.clock = {"train": 0.0, "since": None, "evals": 0.0}
        self.reference: dict[str, Any] = {}
        self.result: dict[str, Any] = {
            "preset": cfg.preset,
            "setting": cfg.setting,
            "map": cfg.sim.map,
            "vehicles": cfg.sim.vehicles,
            "agents": cfg.sim.agents,
            "learners": cfg.train.learners,
            "minutes": minutes,
            "eval_every": eval_every,
            "eval_steps": cfg.eval.steps,
            "idle_reference": self.reference,
            "points": self.points,
        }

    def __call__(self, learner: Learner, rollout: Rollout) -> bool:
        clock = self.clock
        if clock["since"] is None:  # the first env step: the clock starts in the process
            clock["since"] = time.perf_counter()  # that trains
        spent = clock["train"] + time.perf_counter() - clock["since"]
        stop = spent >= self.minutes * 60.0 or learner.step >= self.cfg.train.steps
        if not self.points or stop or learner.step % self.eval_every == 0:
            self.evaluate_now(learner, rollout)
        return stop

    def evaluate_now(self, learner: Learner, rollout: Rollout) -> None:
        """Evaluate the current policy; ``learn.json`` holds every point so far."""
        from callwm.marl.evaluate import idle_metrics, measure
        from callwm.progress import progress_bar

        cfg, clock, points = self.cfg, self.clock, self.points
        clock["train"] += time.perf_counter() - clock["since"]
        start = time.perf_counter()
        with progress_bar(transient=True) as bar:
            if not self.reference:
                self.reference.update(idle_metrics(cfg, learner.trainers, bar))
            ranges = rollout.ranges.state_dict()  # evaluation listens as training does now
            metrics, _ = measure(cfg, learner.trainers, bar, self.prediction, ranges)
        points.append(
            {
                "step": learner.step,
                "updates": learner.updates,
                "train_minutes": round(clock["train"] / 60.0, 3),
                **_scalars(metrics),
            }
        )
        clock["evals"] += time.perf_counter() - start
        self.result.update(
            train_minutes=points[-1]["train_minutes"],
            eval_minutes=round(clock["evals"] / 60.0, 3),
            final=points[-1],
        )
        atomic_write_json(learner.run.learn_result, self.result)
        clock["since"] = time.perf_counter()


def add_validations(result: dict[str, Any], run_dir: Path) -> None:
    """The validations of model selection (``selection.json``), if the run made any, as
    ``result["validations"]``."""
    from callwm.layout import RunDir

    path = RunDir(run_dir).selection
    if path.is_file():
        result["validations"] = json.loads(path.read_text())


def _scalars(metrics: dict[str, Any]) -> dict[str, Any]:
    """A curve point's share of ``measure``'s metrics: the numbers, not the curves or what
    every point shares (setting, map, seed, steps)."""
    from callwm.marl.evaluate import PREDICTION_CURVES

    skip = {*PREDICTION_CURVES, "setting", "map", "eval_seed", "steps"}
    return {k: v for k, v in metrics.items() if k not in skip}


def plot_learning(result: dict[str, Any], path: Path) -> Path:
    """Success, collision rate and return against training minutes, with the idle level."""
    import matplotlib.pyplot as plt
    import numpy as np

    from callwm.report.plots import save_figure

    points = result["points"]
    x = [p["train_minutes"] for p in points]
    titles = {
        "success_rate": "success rate (%)",
        "collision_rate": "collision rate (% agent-steps)",
        "avg_return": "average return",
    }
    fig, axes = plt.subplots(1, len(CURVE_KEYS), figsize=(12, 3.4))
    for ax, key in zip(axes, CURVE_KEYS, strict=True):
        ax.plot(x, [p[key] for p in points], marker="o", label="evaluation seed")
        if key in result["idle_reference"]:
            ax.axhline(result["idle_reference"][key], color="gray", ls="--", label="idle")
        if "validations" in result:  # at the minutes of their steps, between the points'
            val = result["validations"]["points"]
            vx = np.interp([v["step"] for v in val], [p["step"] for p in points], x)
            ax.plot(vx, [v[key] for v in val], marker=".", ls=":", label="validation seed")
        if "selected" in result:
            sel = result["selected"]
            ax.plot(x[-1:], [sel[key]], "r*", ms=12, label=f"selected, {sel['steps']} steps")
        ax.set_title(titles[key])
        ax.set_xlabel("training minutes")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize="small")
    fig.suptitle(
        f"{result['setting']} on {result['map']}, {result['vehicles']} vehicles "
        f"({result['preset']}): {points[-1]['step'] if points else 0} env steps, "
        f"{points[-1]['updates'] if points else 0} updates"
    )
    return save_figure(fig, path)
