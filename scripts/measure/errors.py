"""Distribution of each prediction error behind comm.c, per slot, across training.

Drives each model in its run's setting on policy with exploration (as training does) for
``--steps`` steps, from the ranges its run had at that step, and records every live
slot's error each acting step under every measure, on the inputs the rollout hands its
range policy: ``kl``, ``latent`` and ``bev`` (one step ahead), ``paper`` (the last
``--window`` steps, open loop; ``paper_w{W}`` for each weight of the intention term in
``--weights``, with its two terms ``paper_latent`` and ``paper_route``), and ``iou``, the
vehicle-occupancy IoU of the open-loop prediction ``--window`` steps ahead (the
prediction quality the error should follow). The range policy is fed what the run's own
``comm.error`` measures. Window means are over ``comm.eval_every`` steps of one slot:
what a range decision compares with c.

    python -m scripts.measure.errors [RUN_DIR ...] [--checkpoints] [--untrained SETTING]
        [--preset quick] [--steps 300] [--window 10] [--weights 1] > out.json

``ms_per_step`` is what each measure cost per acting step (``env_step``: the whole step,
measures included). ``--checkpoints`` measures every saved checkpoint of each run before
its ``model.pt``;
``--untrained lsi`` an untrained model in that setting (the default without runs). The
``separation`` of each measure: the spread across slots at one training step (the
standard deviation of the slots' window means, averaged over windows and trained
models) against the change across training (the standard deviation of a model's mean
over the trained models of one setting), their ratio, the rank correlation of the
model's mean with its training step, and the rank correlation of the slots' window means
with their window's IoU (negative: a high error where the prediction is poor).
"""

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from callwm.bev.frame import OCCUPANCY_CHANNELS
from callwm.comm.error import latent_sq, route_sq
from callwm.config import load_config, load_run_config
from callwm.layout import STEP_PREFIX, RunDir
from callwm.marl.checkpoints import load_ranges, load_trainer
from callwm.marl.runtime import build_runtime
from callwm.marl.slot_errors import ROUTE, PredictionWindow, SlotErrors, prediction_errors

ONE_STEP = ("kl", "latent", "bev")
QUANTILES = [5, 25, 50, 75, 95]


class Recorder:
    """Stands in for the rollout's ``SlotErrors``: hands the range policy what the run's
    own measure says, and records every measure on the same inputs."""

    def __init__(self, cfg, window: int, weights: list[float]):
        self.own = SlotErrors(cfg.comm, cfg.sim.agents)
        self.window = PredictionWindow(cfg.sim.agents, window, 1.0)
        self.weights = weights
        self.rows: dict[str, list[np.ndarray]] = {}
        self.seconds: dict[str, float] = {}

    def skip(self) -> None:
        self.own.skip()
        self.window.clear()

    def _add(self, name: str, live: np.ndarray, values: np.ndarray) -> None:
        row = np.full(len(live), np.nan)
        row[live] = values
        self.rows.setdefault(name, []).append(row)

    def _timed(self, name: str, fn):
        t = time.perf_counter()
        out = fn()
        self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - t
        return out

    def __call__(self, wm, state, obs, prev_action, is_first, live):
        errors = self.own(wm, state, obs, prev_action, is_first, live)
        rows = np.flatnonzero(live)
        if not len(rows):
            return errors
        st = state.index(rows)
        fed = (wm, rows, st, obs[rows], prev_action[rows], is_first[rows])
        seen = self._timed("paper", lambda: self._open_loop(*fed))
        predicted = live & ~is_first  # nothing was predicted for a first step
        for m in ONE_STEP:
            one = self._timed(m, lambda m=m: prediction_errors(wm, st, obs[rows], m))
            self._add(m, predicted, one[~is_first[rows]])
        lat, route, iou = (np.full(len(rows), np.nan) for _ in range(3))
        if seen is not None:
            lat[seen.full] = latent_sq(seen.z_prob, seen.z_true)
            route[seen.full] = route_sq(seen.image[:, :, ROUTE], seen.observed[:, :, ROUTE] / 255)
            occ = list(OCCUPANCY_CHANNELS)
            pred = (seen.image[:, -1, occ] > 0.5).any(axis=1)
            true = (seen.observed[:, -1, occ] > 0).any(axis=1)
            union = (pred | true).sum(axis=(1, 2))
            inter = (pred & true).sum(axis=(1, 2))
            iou[seen.full] = np.where(union > 0, inter / np.maximum(union, 1), np.nan)
        for w in self.weights:
            self._add(f"paper_w{w:g}", live, np.sqrt(lat + w * route))
        self._add("paper_latent", live, np.sqrt(lat))
        self._add("paper_route", live, np.sqrt(route))
        self._add("iou", live, iou)
        return errors

    def _open_loop(self, wm, rows, state, obs, prev_action, is_first):
        """Feed the window one step; the open loop of the slots with K steps, or None."""
        self.window.push(wm, rows, state, obs, prev_action, is_first)
        if (self.window.count[rows] > self.window.steps).any():
            return self.window.open_loop(wm, rows)
        return None


def window_means(a: np.ndarray, w: int) -> np.ndarray:
    """(T, A) per-step values -> (A, T // w) each slot's means over windows of w steps."""
    n = (len(a) // w) * w
    if not n:
        return np.full((a.shape[1], 0), np.nan)
    return np.nanmean(a[:n].reshape(-1, w, a.shape[1]), axis=1).T


def rank_corr(x: np.ndarray, y: np.ndarray) -> float | None:
    """Spearman's rank correlation over the pairs where both are finite."""
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3 or np.ptp(x[ok]) == 0 or np.ptp(y[ok]) == 0:
        return None
    rx, ry = (np.argsort(np.argsort(v[ok])).astype(float) for v in (x, y))
    return round(float(np.corrcoef(rx, ry)[0, 1]), 3)


def measure(cfg, weights_file: Path | None, ranges, args) -> dict:
    rt = build_runtime(cfg, seed=cfg.seed + 20_000)
    if weights_file is not None:
        load_trainer(rt.trainer, weights_file)
    if ranges is not None:
        rt.rollout.ranges.load_state_dict(ranges)
    rec = Recorder(cfg, args.window, args.weights)
    rt.rollout.groups[0].errors = rec  # one group: the runs measured have one model
    t = time.perf_counter()
    try:
        for _ in range(args.steps):
            rt.rollout.step(explore=True)
    finally:
        rt.close()
    rec.seconds["env_step"] = time.perf_counter() - t
    out = {"setting": cfg.setting, "updates": rt.trainer.updates, "measures": {}}
    out["eval_every"] = cfg.comm.eval_every
    steps = len(rec.rows.get("kl", []))
    out["ms_per_step"] = {k: round(1e3 * v / max(steps, 1), 2) for k, v in rec.seconds.items()}
    for name, rows in rec.rows.items():
        a = np.array(rows)  # (T, A)
        win = window_means(a, cfg.comm.eval_every)
        finite = a[np.isfinite(a)]
        spread = np.nanstd(win, axis=0) if win.size else np.array([np.nan])
        out["measures"][name] = {
            "step_quantiles": dict(
                zip(
                    map(str, QUANTILES),
                    np.percentile(finite, QUANTILES).round(3).tolist(),
                    strict=True,
                )
            )
            if finite.size
            else None,
            "step_mean": round(float(finite.mean()), 3) if finite.size else None,
            "slot_windows": np.round(win, 3).tolist(),  # (A, windows), NaN as null below
            "slot_spread": round(float(np.nanmean(spread)), 3)
            if np.isfinite(spread).any()
            else None,
        }
    return out


def models(args) -> list[tuple[str, int, object, Path | None, dict | None]]:
    """(label, training step, config, weights file, ranges) of every model to measure."""
    found = []
    for setting in args.untrained or ([] if args.runs else ["lsi"]):
        cfg = load_config(args.preset, overrides=[f"setting={setting}"])
        found.append(("untrained", 0, cfg, None, None))
    for run in args.runs:
        cfg = load_run_config(run)
        rd = RunDir(run)
        if args.checkpoints:
            for ck in rd.saved_checkpoints():
                state = json.loads(ck.progress.read_text()).get("ranges")
                step = int(ck.path.name[len(STEP_PREFIX) :])
                if step == cfg.train.steps:
                    continue  # the model training ended with, measured below
                found.append((f"{run.name}@{step}", step, cfg, ck.trainer, state))
        found.append(
            (f"{run.name}@{cfg.train.steps}", cfg.train.steps, cfg, rd.model, load_ranges(run))
        )
    return found


def num(x: float | None) -> float:
    return np.nan if x is None else x


def separation(results: list[dict]) -> dict:
    """Per measure: the slots' spread at one step against the change across training."""
    out = {}
    names = [n for n in results[0]["measures"] if n != "iou"]
    for name in names:
        spread, ratios, clocks, iou_corr = [], [], {}, []
        for setting in sorted({r["setting"] for r in results}):
            trained = [r for r in results if r["setting"] == setting and r["step"] > 0]
            if len(trained) < 2:
                continue
            means = np.array([num(r["measures"][name]["step_mean"]) for r in trained])
            s = [num(r["measures"][name]["slot_spread"]) for r in trained]
            spread.append(np.nanmean(s))
            change = np.nanstd(means)
            ratios.append(np.nanmean(s) / change if change > 0 else np.nan)
            clocks[setting] = rank_corr(np.array([r["step"] for r in trained], float), means)
            for r in trained:
                e = np.array(r["measures"][name]["slot_windows"], float).ravel()
                q = np.array(r["measures"]["iou"]["slot_windows"], float).ravel()
                c = rank_corr(e, q)
                if c is not None:
                    iou_corr.append(c)
        out[name] = {
            "slot_spread": round(float(np.nanmean(spread)), 3) if spread else None,
            "spread_over_change": round(float(np.nanmean(ratios)), 3) if ratios else None,
            "mean_vs_step": clocks,
            "vs_iou": round(float(np.mean(iou_corr)), 3) if iou_corr else None,
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="*", help="trained runs")
    parser.add_argument("--checkpoints", action="store_true", help="also every saved checkpoint")
    parser.add_argument("--untrained", action="append", metavar="SETTING", help="repeatable")
    parser.add_argument("--preset", default="quick", help="the untrained models' preset")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--window", type=int, default=10, help="K of the paper error")
    parser.add_argument("--weights", type=lambda s: [float(x) for x in s.split(",")], default=[1.0])
    args = parser.parse_args()
    warnings.simplefilter("ignore", RuntimeWarning)  # means of windows without an error
    results = []
    for label, step, cfg, file, ranges in models(args):
        print(f"errors: {label}", file=sys.stderr)
        results.append({"model": label, "step": step, **measure(cfg, file, ranges, args)})
    out = {
        "steps": args.steps,
        "window": args.window,
        "weights": args.weights,
        "models": results,
        "separation": separation(results),
    }
    text = json.dumps(out, indent=1).replace("NaN", "null")
    sys.stdout.write(text + "\n")


if __name__ == "__main__":
    main()
