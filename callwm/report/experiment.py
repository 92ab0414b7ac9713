"""The experiment report of ``callwm compare``: Markdown with PNG figures.

Inputs are run directories (one per setting and seed), each holding ``curves.jsonl``
from training and ``metrics.json`` (+ ``prediction_example.npz``) from evaluation.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from callwm.bev.rgb import to_rgb  # noqa: E402
from callwm.io import atomic_write_text  # noqa: E402
from callwm.marl.runtime import OCCUPANCY_CHANNELS  # noqa: E402
from callwm.report.plots import curves_with_spread, save_figure  # noqa: E402
from callwm.report.tables import markdown_table  # noqa: E402

LABELS = {
    "local": "Local obs.",
    "lss": "LSS",
    "lsi": "LSI (CALL)",
    "full": "Full obs.",
    "oracle": "Oracle sharing",
}


def read_curves(run: Path) -> list[dict[str, float]]:
    path = run / "curves.jsonl"
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _series(
    runs: dict[str, list[Path]], key: str
) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
    out: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for setting, dirs in runs.items():
        seeds = []
        for d in dirs:
            rec = [r for r in read_curves(d) if key in r]
            if rec:
                seeds.append((np.array([r["step"] for r in rec]), np.array([r[key] for r in rec])))
        if seeds:
            out[LABELS.get(setting, setting)] = seeds
    return out


def _mean_std(values: list[float]) -> str:
    if not values:
        return "-"
    v = np.asarray(values, dtype=np.float64)
    return f"{v.mean():.3f} ± {v.std():.3f}" if len(v) > 1 else f"{v[0]:.3f}"


def _prediction_strip(example: dict[str, np.ndarray], path: Path, title: str) -> Path:
    """Rows: context frames, then predicted frames over the true occupancy error."""
    context, predicted, truth = example["context"], example["predicted"], example["truth"]
    k = predicted.shape[0]
    show = sorted({0, k // 4, k // 2, (3 * k) // 4, k - 1})
    cols = max(len(context), len(show))
    fig, axes = plt.subplots(3, cols, figsize=(1.6 * cols, 5.2), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for i, frame in enumerate(context):
        axes[0, i].imshow(to_rgb(frame[None])[0])
        axes[0, i].set_title(f"context {i - len(context) + 1}", fontsize=7)
    for j, t in enumerate(show):
        pred = (predicted[t] >= 0.5).astype(np.uint8) * 255
        axes[1, j].imshow(to_rgb(pred[None])[0])
        axes[1, j].set_title(f"predicted +{t + 1}", fontsize=7)
        occ = predicted[t][list(OCCUPANCY_CHANNELS)].max(axis=0)
        axes[2, j].imshow(np.abs(occ - truth[t] / 255.0), cmap="magma", vmin=0, vmax=1)
        axes[2, j].set_title(f"|error| +{t + 1}", fontsize=7)
    fig.suptitle(title, fontsize=9)
    return save_figure(fig, path)


def write_report(out_dir: Path, runs: dict[str, list[Path]], meta: dict[str, Any]) -> Path:
    """Write ``report.md`` and its figures into ``out_dir``; returns the report's path."""
    fig_dir = out_dir / "figures"
    metrics: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for setting, dirs in runs.items():
        for d in dirs:
            f = d / "metrics.json"
            if f.is_file():
                metrics[setting].append(json.loads(f.read_text()))
    horizons = meta["horizons"]
    lines = [
        "# callwm compare report",
        "",
        f"Preset `{meta['preset']}`, seeds {meta['seeds']}, {meta['steps']} training steps, "
        f"{meta['eval_steps']} evaluation steps, map `{meta['map']}`, "
        f"{meta['vehicles']} background vehicles, {meta['agents']} agents.",
        "",
    ]
    lines += ["## Finding", "", finding(metrics, horizons), ""]

    # the paper's learning curve is the episode return; a run too short for any agent
    # episode to end (smoke) shows the mean reward per step instead
    has_return = bool(_series(runs, "train/return"))
    figures = {
        "learning_curves.png": (
            ("train/return", "episode return", "Learning curves")
            if has_return
            else ("train/step_reward", "mean reward per step", "Learning curves")
        ),
        "bandwidth_over_time.png": ("comm/bandwidth_mb", "MB per 0.1 s", "Bandwidth"),
        "range_over_time.png": ("comm/range", "communication range (m)", "Communication range"),
        "prediction_error_training.png": (
            "comm/pred_error",
            "prediction error",
            "Prediction error during training",
        ),
    }
    for name, (key, ylabel, title) in figures.items():
        series = _series(runs, key)
        if series:
            curves_with_spread(
                series, fig_dir / name, xlabel="env step", ylabel=ylabel, title=title
            )
            lines += [f"## {title}", "", f"![{title}](figures/{name})", ""]

    header = ["setting", "success rate (%)", "avg TTC (s)", "collision rate (%)", "avg return"]
    rows = [
        [LABELS.get(s, s)]
        + [_mean_std([m[k] for m in ms]) for k in ("success_rate", "avg_ttc", "collision_rate")]
        + [_mean_std([m["avg_return"] for m in ms])]
        for s, ms in metrics.items()
    ]
    lines += ["## Testing results", "", markdown_table(header, rows)]
    header = ["setting", "bandwidth (MB / 0.1 s)"] + [f"IoU @{h}" for h in horizons]
    rows = [
        [LABELS.get(s, s), _mean_std([m["bandwidth_mb"] for m in ms])]
        + [_mean_std([m[f"iou@{h}"] for m in ms if f"iou@{h}" in m]) for h in horizons]
        for s, ms in metrics.items()
    ]
    lines += ["## Bandwidth and prediction accuracy", "", markdown_table(header, rows)]

    fig, ax = plt.subplots(figsize=(6, 3.6))
    for s, ms in metrics.items():
        curves = [m["pixel_error_curve"] for m in ms if "pixel_error_curve" in m]
        if curves:
            c = np.asarray(curves)
            x = np.arange(1, c.shape[1] + 1)
            ax.plot(x, c.mean(axis=0), label=LABELS.get(s, s))
            if len(c) > 1:
                ax.fill_between(x, c.mean(0) - c.std(0), c.mean(0) + c.std(0), alpha=0.2)
    ax.set_xlabel("prediction step")
    ax.set_ylabel("pixel error (0-255)")
    ax.set_title("Prediction error against horizon")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    save_figure(fig, fig_dir / "prediction_error.png")
    lines += ["## Prediction error against horizon", "", "![](figures/prediction_error.png)", ""]

    for s in ("local", "lsi"):
        for d in runs.get(s, [])[:1]:
            ex = d / "prediction_example.npz"
            if ex.is_file():
                with np.load(ex) as f:
                    example = {k: f[k] for k in f.files}
                name = f"prediction_strip_{s}.png"
                _prediction_strip(example, fig_dir / name, f"{LABELS[s]}: multi-step prediction")
                lines += [f"## BEV prediction, {LABELS[s]}", "", f"![](figures/{name})", ""]
    path = out_dir / "report.md"
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path


def _paired(lsi: dict, local: dict, key: str) -> tuple[np.ndarray, np.ndarray] | None:
    """LSI's and local's values of ``key`` on the evaluation seeds both have, (n,) each."""
    pairs = [
        (lsi[s][key], local[s][key])
        for s in sorted(lsi)
        if key in lsi[s] and key in local.get(s, {})
    ]
    return tuple(np.array(pairs, np.float64).T) if pairs else None


def _versus(name: str, a: np.ndarray, b: np.ndarray) -> str:
    diffs = a - b
    gain = diffs.mean()
    if abs(gain) < 0.0005:  # prints as +0.000: no verdict at the precision shown
        verdict = "LSI level with local"
    else:
        verdict = "LSI better" if gain > 0 else "LSI not better"
    per_seed = ", ".join(f"{d:+.3f}" for d in diffs)
    return (
        f"{name} LSI {a.mean():.3f} vs local {b.mean():.3f} ({verdict}, {gain:+.3f}; "
        f"LSI ahead in {int((diffs > 0).sum())} of {len(diffs)} seeds: {per_seed})"
    )


def finding(metrics: dict[str, list[dict[str, Any]]], horizons) -> str:
    """One paragraph: does LSI beat local on prediction accuracy (and return), by how much
    (per seed, runs paired by their evaluation traffic seed), at what bandwidth."""
    if "lsi" not in metrics or "local" not in metrics:
        return "LSI and local were not both run; no comparison."
    lsi = {m["eval_seed"]: m for m in metrics["lsi"]}
    local = {m["eval_seed"]: m for m in metrics["local"]}
    parts, best = [], 0.0
    for h in horizons:
        pair = _paired(lsi, local, f"iou@{h}")
        if pair is not None:
            best = max(best, float(pair[0].max()), float(pair[1].max()))
            parts.append(_versus(f"at {h} steps", *pair))
    bw = np.mean([m["bandwidth_mb"] for m in metrics["lsi"]])
    full_bw = [m["bandwidth_mb"] for m in metrics.get("full", [])]
    cost = f"LSI sends {bw:.4f} MB per 0.1 s"
    if full_bw:
        cost += f" against {np.mean(full_bw):.4f} MB with full sharing"
    if not parts:
        return cost + "; no prediction-accuracy numbers were available."
    seeds = sorted(set(lsi) & set(local))
    text = (
        "Vehicle-occupancy prediction IoU, mean over seeds: "
        + "; ".join(parts)
        + f". {cost} (evaluation traffic seeds {seeds})."
    )
    returns = _paired(lsi, local, "avg_return")
    if returns is not None:
        text += " Average return: " + _versus("", *returns).lstrip() + "."
    if best == 0.0:
        text += (
            " Neither world model predicts any vehicle pixel at this training budget, so"
            " this run cannot tell the settings apart on prediction; train longer"
            " (train.steps) or with a larger model."
        )
    return text
