"""The experiment report of ``callwm compare``: Markdown with PNG figures.

Inputs are run directories (one per setting and seed, ``callwm.layout.RunDir``), each
holding the curves of training and the metrics (and a prediction example) of evaluation.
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
import yaml  # noqa: E402

from callwm.bev.frame import OCCUPANCY_CHANNELS  # noqa: E402
from callwm.bev.rgb import to_rgb  # noqa: E402
from callwm.io import atomic_write_text  # noqa: E402
from callwm.layout import ExperimentDir, RunDir  # noqa: E402
from callwm.report.intervals import (  # noqa: E402
    Interval,
    cell,
    paired_difference,
    run_interval,
    seed_interval,
)
from callwm.report.paper import (  # noqa: E402
    ACCURACY_DIFFERENCE,
    TESTING_DIFFERENCE,
    budget_difference,
    paper_cell,
)
from callwm.report.plots import curves_with_spread, plot_spread, save_figure  # noqa: E402
from callwm.settings import SETTINGS  # noqa: E402
from callwm.tables import markdown_table  # noqa: E402


def label(setting: str) -> str:
    """What tables and figures call ``setting`` (its registered label)."""
    return SETTINGS[setting].label if setting in SETTINGS else setting


def read_curves(run: Path) -> list[dict[str, float]]:
    path = RunDir(run).curves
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
            out[label(setting)] = seeds
    return out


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


INTERVAL_NOTE = (
    "Every cell: the mean over seeds and its 95 % interval [low, high], drawn over seeds"
    " and, for success, collisions and return, over each seed's agent episodes; a value"
    " alone is one seed of a metric without episode records."
)
TTC_NOTE = (
    "Avg TTC, every step: the mean over all agent-steps, a step with nobody closing in"
    " counting at the TTC cap (`sim.reward.ttc_max`). Avg TTC, closing in: the mean over"
    " the agent-steps in which some vehicle in the agent's path closes in on it."
)
ACCURACY_NOTE = (
    "Latent accuracy @k: the percentage of the 32 latents whose k-step open-loop"
    " prediction (the prior's mode) equals the posterior's mode filtered over the real"
    " frames up to that step."
)
OCCUPANCY_NOTE = (
    "Predicted vehicle occupancy against the full observation's: IoU binarised at 0.5,"
    " AP (average precision) over the predicted probabilities, both pooled over every"
    " prediction window."
)
BEV_ERROR_NOTE = (
    "Mean absolute pixel error (0-255) over every channel of the agent's own BEV:"
    " single-step predicts each frame from the real frames before it, accumulated from"
    " the context alone (open loop)."
)


def _cell(ms: list[dict[str, Any]], key: str, digits: int = 3) -> str:
    """A table cell: the runs' mean of ``key`` and its 95 % interval over seeds and
    episodes (``callwm.report.intervals``); runs where it is undefined are left out."""
    return cell(run_interval([m for m in ms if m.get(key) is not None], key), digits)


def _horizon_curves(
    metrics: dict[str, list[dict[str, Any]]], panels: dict[str, str], path: Path, title: str = ""
) -> Path:
    """One panel per metrics.json curve in ``panels`` (key: panel title): per setting, the
    mean over seeds against the prediction step, +-1 std shaded."""
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 3.6), squeeze=False)
    for ax, (key, panel) in zip(axes[0], panels.items(), strict=True):
        for s, ms in metrics.items():
            curves = [m[key] for m in ms if key in m]
            if curves:
                c = np.asarray(curves)
                x = np.arange(1, c.shape[1] + 1)
                ax.plot(x, c.mean(axis=0), label=label(s))
                if len(c) > 1:
                    ax.fill_between(x, c.mean(0) - c.std(0), c.mean(0) + c.std(0), alpha=0.2)
        ax.set_xlabel("prediction step")
        ax.set_ylabel("pixel error (0-255)")
        ax.set_title(panel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)


def read_metrics(runs: dict[str, list[Path]], road: str | None = None) -> dict[str, list[dict]]:
    """Per setting, the metrics of each run evaluated (on ``road``: on the training road
    when None)."""
    metrics: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for setting, dirs in runs.items():
        for d in dirs:
            run = RunDir(d)
            f = (run if road is None else run.map_eval(road)).metrics
            if f.is_file():
                metrics[setting].append(json.loads(f.read_text()))
    return metrics


def write_report(
    out_dir: Path,
    runs: dict[str, list[Path]],
    meta: dict[str, Any],
    scale: dict[int, dict[str, list[Path]]] | None = None,
) -> Path:
    """Write the report and its figures into ``out_dir``; returns the report's path.

    ``runs``: per setting, its run directories; ``scale``: the same per background-vehicle
    count, for the scale table (``compare --vehicles``)."""
    experiment = ExperimentDir(out_dir)
    fig_dir = experiment.figures
    metrics = read_metrics(runs)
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
            lines += _section(title, fig_dir / name, title)

    lines += _slot_ranges(runs, fig_dir)

    header = [
        "setting",
        "success rate (%)",
        "avg TTC, every step (s)",
        "avg TTC, closing in (s)",
        "collision rate (%)",
        "avg return",
    ]
    header.append("paper: success / TTC / collision")
    keys = ("success_rate", "avg_ttc", "avg_ttc_closing", "collision_rate", "avg_return")
    rows = [
        [label(s)]
        + [_cell(ms, k) for k in keys]
        + [paper_cell(s, ("success_rate", "avg_ttc", "collision_rate"))]
        for s, ms in metrics.items()
    ]
    lines += ["## Testing results", "", markdown_table(header, rows), INTERVAL_NOTE, TTC_NOTE]
    collapsed = collapsed_runs(metrics)
    if collapsed:
        lines.append("Evaluates as one action: " + "; ".join(collapsed) + ".")
    lines.append("")
    lines += [TESTING_DIFFERENCE + " " + budget_difference(meta), ""]
    accuracy = tuple(f"latent_accuracy@{h}" for h in horizons)
    header = ["setting", "bandwidth (MB / 0.1 s)"]
    header += [f"latent accuracy @{h} (%)" for h in horizons]
    header.append("paper: bandwidth / " + " / ".join(f"@{h}" for h in horizons))
    rows = [
        [label(s), _cell(ms, "bandwidth_mb")]
        + [_cell(ms, k) for k in accuracy]
        + [paper_cell(s, ("bandwidth_mb", *accuracy))]
        for s, ms in metrics.items()
    ]
    lines += ["## Bandwidth and prediction accuracy", "", markdown_table(header, rows)]
    lines += [ACCURACY_NOTE, "", ACCURACY_DIFFERENCE + " " + budget_difference(meta), ""]
    lines += _ablations(runs, metrics, horizons, fig_dir)
    if "hetero" in metrics:
        lines += _hetero(metrics, horizons, fig_dir)
    if meta.get("eval_maps"):
        lines += _generalisation(runs, meta, horizons)
    if scale:
        lines += _scale(scale, horizons)
    header = ["setting"] + [f"IoU @{h}" for h in horizons] + [f"AP @{h}" for h in horizons]
    rows = [
        [label(s)] + [_cell(ms, f"{key}@{h}") for key in ("iou", "occupancy_ap") for h in horizons]
        for s, ms in metrics.items()
    ]
    lines += ["## Vehicle-occupancy prediction", "", markdown_table(header, rows)]
    lines += [OCCUPANCY_NOTE, ""]
    lines += _against_persistence(metrics, horizons)

    figure = _horizon_curves(
        metrics,
        {"pixel_error_curve": "Vehicle-occupancy pixel error against horizon"},
        fig_dir / "prediction_error.png",
    )
    lines += _section("Prediction error against horizon", figure)
    figure = _horizon_curves(
        metrics,
        {
            "pixel_error_single_step": "single-step",
            "pixel_error_accumulated": "accumulated (open loop)",
        },
        fig_dir / "bev_pixel_error.png",
        "Pixel error of the whole BEV",
    )
    lines += _section("Pixel error of the whole BEV", figure)
    lines += [BEV_ERROR_NOTE, ""]

    for s in ("local", "lsi"):
        for d in runs.get(s, [])[:1]:
            ex = RunDir(d).prediction_example
            if ex.is_file():
                with np.load(ex) as f:
                    example = {k: f[k] for k in f.files}
                name = f"prediction_strip_{s}.png"
                title = f"{label(s)}: multi-step prediction"
                figure = _prediction_strip(example, fig_dir / name, title)
                lines += _section(f"BEV prediction, {label(s)}", figure)
    atomic_write_text(experiment.report, "\n".join(lines) + "\n")
    return experiment.report


def _slot_ranges(runs: dict[str, list[Path]], fig_dir: Path) -> list[str]:
    """Per setting whose ranges adapt, its first run's range decisions: each slot's
    range and the window error it was decided on, against training steps, with c."""
    lines = []
    for s, dirs in runs.items():
        run = RunDir(dirs[0]) if dirs else None
        if run is None or not run.range_decisions.is_file():
            continue
        records = [json.loads(line) for line in run.range_decisions.read_text().splitlines()]
        if not records:
            continue
        comm = yaml.safe_load(run.config.read_text())["comm"]
        step = np.array([r["step"] for r in records])
        first = records[0]["first_slot"]
        errors = np.array([[np.nan if e is None else e for e in r["errors"]] for r in records])
        after = np.array([r["after"] for r in records])
        fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
        for k in range(after.shape[1]):
            name = f"slot {first + k}" if after.shape[1] > 1 else "population"
            top.step(step, after[:, k], where="post", label=name)
            bottom.plot(step, errors[:, k], ".-", markersize=3, label=name)
        bottom.axhline(comm["c"], color="k", linestyle="--", linewidth=1, label=f"c = {comm['c']}")
        top.set_ylabel("range (m)")
        bottom.set_ylabel(f"window error ({comm['error']})")
        bottom.set_xlabel("env step")
        bottom.legend(fontsize="x-small", ncol=4)
        title = f"{label(s)}: range and prediction error per slot"
        fig.suptitle(title)
        name = f"slot_ranges_{s}.png"
        save_figure(fig, fig_dir / name)
        lines += _section(title, fig_dir / name, title)
        lines += [
            f"Each dot is one decision window of `comm.eval_every` steps ({run.path.name}):"
            " a slot whose mean error lies above c widens by `comm.range_step`.",
            "",
        ]
    return lines


FLOORS = {"hold_": "held", "hold_ego_": "held, ego-compensated"}  # callwm.marl.persistence
PERSISTENCE_NOTE = (
    "Persistence baselines, scored from the same starts against the same truth: the last"
    " observed frame held (`held`), and held with the ego's own motion compensated"
    " (`held, ego-compensated`). `model - floor`: the world model's IoU minus the better"
    " of the two, per run, mean and 95 % interval over seeds."
)


def persistence_margin(ms: list[dict[str, Any]], key: str, h: int) -> Interval | None:
    """The world model's ``key@h`` minus the better persistence baseline's, per run,
    with its interval over seeds; None where no run has both."""
    margins = []
    for m in ms:
        floors = [m.get(f"{p}{key}@{h}") for p in FLOORS]
        if m.get(f"{key}@{h}") is not None and all(f is not None for f in floors):
            margins.append(m[f"{key}@{h}"] - max(floors))
    return seed_interval(margins)


def _against_persistence(metrics: dict[str, list[dict[str, Any]]], horizons) -> list[str]:
    """Each setting's occupancy IoU beside the persistence baselines' (``FLOORS``)."""
    if not any(f"hold_iou@{h}" in m for ms in metrics.values() for m in ms for h in horizons):
        return []
    header = ["setting"]
    for h in horizons:
        header += [f"IoU @{h}: {name}" for name in FLOORS.values()] + [f"model - floor @{h}"]
    rows = []
    for s, ms in metrics.items():
        row = [label(s)]
        for h in horizons:
            row += [_cell(ms, f"{p}iou@{h}") for p in FLOORS]
            row.append(cell(persistence_margin(ms, "iou", h)))
        rows.append(row)
    return ["## Prediction against persistence", "", markdown_table(header, rows)] + [
        PERSISTENCE_NOTE,
        "",
    ]


def _beats_persistence(metrics: dict[str, list[dict[str, Any]]], horizons) -> str:
    """A sentence: at which horizons each setting's IoU beats the persistence baseline
    (its margin's interval above 0)."""
    said = []
    for s, ms in metrics.items():
        margins = {h: persistence_margin(ms, "iou", h) for h in horizons}
        known = [iv for iv in margins.values() if iv is not None]
        if not known:
            continue
        if all(iv.low == iv.high for iv in known):
            said.append(f"{label(s)} not resolved (one seed: no interval)")
            continue
        ahead = [str(h) for h, iv in margins.items() if iv is not None and iv.low > 0]
        said.append(f"{label(s)} at {', '.join(ahead) if ahead else 'no horizon'}")
    if not said:
        return ""
    return (
        " Vehicle-occupancy IoU above the persistence baseline (the better of the last"
        " frame held and held with the ego's motion; interval over seeds above 0), in steps: "
        + "; ".join(said)
        + "."
    )


def _section(title: str, figure: Path, alt: str = "") -> list[str]:
    """A report section of one figure, linked relative to the report."""
    return [f"## {title}", "", f"![{alt}]({figure.parent.name}/{figure.name})", ""]


ABLATIONS = {  # the paper's ablation figures: (setting, its ablation), title
    ("lsi", "lss"): "Sharing intentions: LSI against LSS",
    ("local", "local_wp"): "Waypoints alone: local against local + WP",
}
TABLE_KEYS = ("success_rate", "collision_rate", "avg_return")


def _ablations(runs, metrics, horizons, fig_dir: Path) -> list[str]:
    """The paper's ablation figures, for each pair of settings that was run: learning
    curves and latent accuracy against the horizon."""
    lines = []
    for pair, title in ABLATIONS.items():
        if not all(s in metrics for s in pair):
            continue
        fig, (left, right) = plt.subplots(1, 2, figsize=(11, 3.6))
        sub = {s: runs[s] for s in pair}
        key, ylabel = "train/return", "episode return"
        if not _series(sub, key):
            key, ylabel = "train/step_reward", "mean reward per step"
        plot_spread(left, _series(sub, key), xlabel="env step", ylabel=ylabel, title="learning")
        for s in pair:
            acc = np.array([[m.get(f"latent_accuracy@{h}", np.nan) for h in horizons]
                            for m in metrics[s]])  # fmt: skip
            right.errorbar(horizons, np.nanmean(acc, 0), yerr=np.nanstd(acc, 0), marker="o",
                           capsize=3, label=label(s))  # fmt: skip
        right.set_xlabel("prediction step")
        right.set_ylabel("latent accuracy (%)")
        right.set_title("prediction")
        right.grid(alpha=0.3)
        right.legend(fontsize="small")
        fig.suptitle(title)
        name = f"ablation_{pair[0]}_{pair[1]}.png"
        save_figure(fig, fig_dir / name)
        lines += _section(f"Ablation: {title}", fig_dir / name, title)
    return lines


def _by_kind(m: dict[str, Any]) -> dict[str, Any]:
    """``m`` with its bandwidth by message kind as keys ``bandwidth_mb_<kind>``: a run of
    one kind (``lsi``: latents) sends it all as that kind, a silent one nothing."""
    kinds = m.get("bandwidth_by_kind") or {}
    if not kinds:
        one = "latent" if SETTINGS[m["setting"]].latents else "bev"
        kinds = {one: m["bandwidth_mb"]}
    return {**m, **{f"bandwidth_mb_{k}": kinds.get(k, 0.0) for k in ("latent", "bev")}}


HETERO_NOTE = (
    "Hetero: two model groups, each with its own world model and actor-critic; a receiver"
    " decodes the latents of its own group's senders and fuses the local semantic BEVs"
    " of the other group's into its BEV before its encoder (the paper's Appendix F)."
    " LSI: one model shared by every agent. Local: the same groups as hetero, nothing"
    " shared. Bandwidth by kind: latent and BEV messages, MB per 0.1 s."
)


def _hetero_runs(metrics: dict[str, list[dict[str, Any]]]) -> dict[str, list[dict[str, Any]]]:
    """The settings the hetero section sets side by side, in order, each run's metrics
    with its bandwidth by kind (``_by_kind``)."""
    names = [s for s in ("hetero", "lsi", "local", "full") if s in metrics]
    return {s: [_by_kind({"setting": s, **m}) for m in metrics[s]] for s in names}


def hetero_summary(
    metrics: dict[str, list[dict[str, Any]]], horizons
) -> tuple[list[str], list[list[str]], str]:
    """Heterogeneous agents: hetero against lsi (one shared model) and local on driving,
    prediction and bandwidth by message kind. (table header, rows, the paired
    differences as a sentence); ``metrics``: per setting, its runs' metrics.json dicts."""
    ms = _hetero_runs(metrics)
    names = list(ms)
    keys = ("success_rate", "collision_rate", "avg_return")
    keys += tuple(f"iou@{h}" for h in horizons)
    keys += ("bandwidth_mb", "bandwidth_mb_latent", "bandwidth_mb_bev")
    header = ["setting", "success rate (%)", "collision rate (%)", "avg return"]
    header += [f"IoU @{h}" for h in horizons]
    header += ["bandwidth (MB / 0.1 s)", "latent messages", "BEV messages"]
    rows = [
        [label(s)] + [_cell(ms[s], k, 5 if "bandwidth" in k else 3) for k in keys] for s in names
    ]
    claims = [("success_rate", "success", 1), ("avg_return", "return", 1)]
    claims += [(f"iou@{h}", f"IoU at {h} steps", 3) for h in horizons]
    parts = []
    for other in ("lsi", "local"):
        if other in ms and "hetero" in ms:
            said = [_claim(ms["hetero"], ms[other], *c, who="hetero") for c in claims]
            said = [c for c in said if c is not None]
            if said:
                parts.append(f"Hetero against {label(other)}: " + "; ".join(said) + ".")
    text = " ".join(parts) or "Hetero was run alone; no comparison."
    return header, rows, "Differences paired by evaluation seed (mean [95 % interval]). " + text


def _hetero(metrics, horizons, fig_dir: Path) -> list[str]:
    """The report's section of ``hetero_summary``, with its figure: success and IoU with
    their intervals, bandwidth by message kind."""
    header, rows, text = hetero_summary(metrics, horizons)
    ms = _hetero_runs(metrics)
    names = list(ms)
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    mid = horizons[len(horizons) // 2]
    panels = (("success_rate", "success rate (%)"), (f"iou@{mid}", f"IoU @{mid}"))
    for ax, (key, ylabel) in zip(axes[:2], panels, strict=True):
        ivs = [run_interval([m for m in ms[s] if m.get(key) is not None], key) for s in names]
        mean = [iv.mean if iv else np.nan for iv in ivs]
        err = [
            [iv.mean - iv.low if iv else 0 for iv in ivs],
            [iv.high - iv.mean if iv else 0 for iv in ivs],
        ]
        ax.bar(range(len(names)), mean, yerr=err, capsize=4, color="tab:blue", alpha=0.8)
        ax.set_xticks(range(len(names)), names)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3, axis="y")
    bottom = np.zeros(len(names))
    for kind, color in (("latent", "tab:orange"), ("bev", "tab:green")):
        kb = np.array([np.mean([m[f"bandwidth_mb_{kind}"] for m in ms[s]]) for s in names])
        axes[2].bar(range(len(names)), kb, bottom=bottom, color=color, label=f"{kind} messages")
        bottom += kb
    axes[2].set_xticks(range(len(names)), names)
    axes[2].set_ylabel("MB per 0.1 s")
    axes[2].legend(fontsize="small")
    axes[2].grid(alpha=0.3, axis="y")
    fig.suptitle("Heterogeneous agents: mean and 95 % interval over seeds and episodes")
    fig.tight_layout()
    name = "hetero.png"
    save_figure(fig, fig_dir / name)
    return [
        "## Heterogeneous agents",
        "",
        markdown_table(header, rows),
        HETERO_NOTE,
        "",
        text,
        "",
        f"![Heterogeneous agents]({fig_dir.name}/{name})",
        "",
    ]


def _generalisation(runs, meta, horizons) -> list[str]:
    """Every run evaluated on the training road and on each road of ``eval.maps``."""
    header = ["setting", "road", "success rate (%)", "collision rate (%)", "avg return"]
    header += [f"latent accuracy @{h} (%)" for h in horizons]
    keys = TABLE_KEYS + tuple(f"latent_accuracy@{h}" for h in horizons)
    rows = []
    for s in runs:
        for road in (meta["map"], *meta["eval_maps"]):
            trained = road == meta["map"]
            ms = read_metrics({s: runs[s]}, None if trained else road).get(s, [])
            rows.append([label(s), f"`{road}`" + (" (trained)" if trained else "")]
                        + [_cell(ms, k) for k in keys])  # fmt: skip
    return [
        "## Generalisation to other roads",
        "",
        markdown_table(header, rows),
        "Each run trained on the first road, evaluated on every road listed (`eval.maps`).",
        "",
    ]


def _scale(scale: dict[int, dict[str, list[Path]]], horizons) -> list[str]:
    """Every setting at each background-vehicle count (``compare --vehicles``)."""
    header = ["setting", "vehicles", "success rate (%)", "collision rate (%)", "avg return"]
    header += ["avg TTC, closing in (s)", "bandwidth (MB / 0.1 s)"]
    header += [f"latent accuracy @{h} (%)" for h in horizons]
    keys = TABLE_KEYS + ("avg_ttc_closing", "bandwidth_mb")
    keys += tuple(f"latent_accuracy@{h}" for h in horizons)
    rows = []
    for n, runs in scale.items():
        for s, ms in read_metrics(runs).items():
            rows.append([label(s), str(n)] + [_cell(ms, k) for k in keys])
    rows.sort(key=lambda r: r[0])  # a setting's counts side by side, in the order given
    return ["## Scale", "", markdown_table(header, rows), ""]


def _claim(
    a: list[dict], b: list[dict], key: str, name: str, digits: int, who: str = "LSI"
) -> str | None:
    """One pairwise claim: a (``who``) minus b on ``key``, paired by seed, with its
    interval."""
    res = paired_difference(a, b, key)
    if res is None:
        return None
    iv, _ = res
    if iv.low == iv.high:
        verdict = "one seed and no episode records: no interval"
    elif iv.excludes(0.0):
        verdict = f"{who} ahead" if iv.mean > 0 else f"{who} behind"
    else:
        verdict = "not resolved: the interval holds 0"
    d = digits
    return f"{name} {iv.mean:+.{d}f} [{iv.low:+.{d}f}, {iv.high:+.{d}f}] ({verdict})"


def collapsed_runs(metrics: dict[str, list[dict[str, Any]]]) -> list[str]:
    """Each run that evaluates as one action (``collapsed`` in its metrics.json)."""
    return [
        f"{label(s)} (evaluation seed {m['eval_seed']}: one action in "
        f"{m['action_share']:.1f} % of the agent-steps, entropy {m['action_entropy']:.2f} nats)"
        for s, ms in metrics.items()
        for m in ms
        if m.get("collapsed")
    ]


def finding(metrics: dict[str, list[dict[str, Any]]], horizons) -> str:
    """One paragraph: LSI against local and against full on success, return and
    prediction IoU, each a difference paired by evaluation seed with its 95 % interval
    (``callwm.report.intervals``), at what bandwidth, and which policies collapsed."""
    if "lsi" not in metrics or "local" not in metrics:
        return "LSI and local were not both run; no comparison."
    claims = [("success_rate", "success", 1), ("avg_return", "return", 1)]
    claims += [(f"iou@{h}", f"vehicle-occupancy IoU at {h} steps", 3) for h in horizons]
    parts = []
    for other in ("local", "full"):
        if other not in metrics:
            continue
        said = [_claim(metrics["lsi"], metrics[other], *c) for c in claims]
        said = [c for c in said if c is not None]
        if said:
            parts.append(f"LSI against {label(other)}: " + "; ".join(said))
    seeds = sorted({m["eval_seed"] for m in metrics["lsi"]})
    text = (
        "Differences paired by evaluation seed (mean [95 % interval] over seeds and "
        f"episodes, evaluation seeds {seeds}). " + ". ".join(parts) + "."
    )
    bw = np.mean([m["bandwidth_mb"] for m in metrics["lsi"]])
    full_bw = [m["bandwidth_mb"] for m in metrics.get("full", [])]
    text += f" LSI sends {bw:.4f} MB per 0.1 s"
    if full_bw and np.mean(full_bw) > 0:
        text += f", {100 * bw / np.mean(full_bw):.0f} % of full sharing's {np.mean(full_bw):.4f} MB"
    text += "."
    best = max(
        (m.get(f"iou@{h}") or 0.0 for ms in metrics.values() for m in ms for h in horizons),
        default=0.0,
    )
    if best == 0.0:
        text += (
            " Neither world model predicts any vehicle pixel at this training budget, so"
            " this run cannot tell the settings apart on prediction; train longer"
            " (train.steps) or with a larger model."
        )
    text += _beats_persistence(metrics, horizons)
    collapsed = collapsed_runs(metrics)
    if collapsed:
        text += " Evaluates as one action, whatever it sees: " + "; ".join(collapsed) + "."
    return text
