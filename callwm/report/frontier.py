"""The report of ``callwm frontier``: prediction accuracy against bandwidth.

Each point of the frontier is one way of sharing (``Point``): ``lsi`` under a fixed range
(0 m is ``local``: no link, nothing sent), ``lsi`` under ``call`` at one c, ``full`` and
``oracle``, each trained under the same seeds. The figure has one panel per prediction
metric (vehicle-occupancy AP and IoU at each horizon) and, where a policy was trained,
one for success; MB per 0.1 s on a log x axis. Every point is the mean over seeds with
its 95 % interval on both axes (``callwm.report.intervals``: over seeds and evaluation
episodes for success, over seeds for bandwidth and prediction). Points that send nothing
sit at the floor (``floor_of``) and are drawn open. The fixed-range points are joined as
a curve; the persistence baselines of the ``full`` runs (the full observation's last
frame held, and held with the ego's motion compensated) are the horizontal references of
each prediction panel.

The finding compares each ``call`` point with the fixed-range curve at its bandwidth:
per seed, the fixed points that send something are interpolated linearly in log
bandwidth at the call run's bandwidth, and the call run's metric minus that value is
paired by seed (``paired_difference``). A call run whose bandwidth lies outside those
fixed points' is left out of its difference (and counted).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from callwm.io import atomic_write_json, atomic_write_text
from callwm.layout import ExperimentDir
from callwm.report.intervals import Interval, cell, paired_difference, run_interval
from callwm.report.plots import save_figure
from callwm.settings import SETTINGS
from callwm.tables import markdown_table

Kind = Literal["fixed", "call", "full", "oracle"]
Runs = Mapping["Point", Sequence[dict[str, Any]]]  # each point's metrics.json, one per seed
SUCCESS = "success_rate"
BANDWIDTH = "bandwidth_mb"
METRICS = {"occupancy_ap": ("AP", "vehicle-occupancy AP"), "iou": ("IoU", "vehicle-occupancy IoU")}
# the persistence baselines of metrics.json, by prefix: their label and line style
PERSISTENCE = {
    "hold_": ("last frame held", ":"),
    "hold_ego_": ("held, ego motion compensated", "--"),
}
STYLE = {"fixed": ("o", "C0"), "call": ("s", "C3"), "full": ("*", "C2"), "oracle": ("D", "C4")}


@dataclass(frozen=True)
class Point:
    """One way of sharing on the frontier: its kind and, for ``fixed`` and ``call``, the
    range (m) or the threshold c."""

    kind: Kind
    value: float | None = None

    @property
    def name(self) -> str:
        """Its runs' directory names begin with it: ``fixed-20m``, ``call-c4``, ``full``."""
        if self.kind == "fixed":
            return f"fixed-{self.value:g}m"
        if self.kind == "call":
            return f"call-c{self.value:g}"
        return self.kind

    @property
    def label(self) -> str:
        if self.kind == "fixed":
            return "Local obs. (0 m)" if self.value == 0 else f"LSI, fixed {self.value:g} m"
        if self.kind == "call":
            return f"LSI, call c = {self.value:g}"
        return SETTINGS[self.kind].label

    @property
    def tag(self) -> str:
        """Its note beside its marker: ``20m``, ``c4``, ``full``."""
        return self.name.split("-", 1)[-1]


def prediction_keys(horizons: Sequence[int]) -> list[str]:
    """The metrics.json keys of the prediction panels: AP, then IoU, at each horizon."""
    return [f"{metric}@{h}" for metric in METRICS for h in horizons]


def floor_of(runs: Runs) -> float:
    """Where a point that sends nothing sits on the log axis: the power of ten at or
    below a tenth of the smallest bandwidth any run sent (1e-4 MB when none sent any)."""
    sent = [m[BANDWIDTH] for ms in runs.values() for m in ms if m[BANDWIDTH] > 0]
    return float(10.0 ** np.floor(np.log10(min(sent) / 10))) if sent else 1e-4


def _interval(ms: Sequence[dict[str, Any]], key: str) -> Interval | None:
    return run_interval([m for m in ms if m.get(key) is not None], key)


def _fixed_curve_at(
    m: dict[str, Any], fixed: Sequence[dict[str, Any]], key: str
) -> float | str | None:
    """The fixed-range curve of ``m``'s seed at ``m``'s bandwidth, on ``key``: linear in
    log bandwidth through the fixed runs (of any seed, ``fixed``) that share ``m``'s seed
    and send something; "outside" beyond their bandwidths, None without two of them."""
    same = sorted(
        (f[BANDWIDTH], f[key])
        for f in fixed
        if f["eval_seed"] == m["eval_seed"] and f[BANDWIDTH] > 0 and f.get(key) is not None
    )
    if len(same) < 2 or m.get(key) is None:
        return None
    x = np.log10([b for b, _ in same])
    if not m[BANDWIDTH] > 0 or not x[0] <= np.log10(m[BANDWIDTH]) <= x[-1]:
        return "outside"
    return float(np.interp(np.log10(m[BANDWIDTH]), x, [v for _, v in same]))


def above_fixed(call: Sequence[dict[str, Any]], fixed: Sequence[dict[str, Any]], key: str):
    """``call``'s runs minus the fixed-range curve of their seed at their bandwidth, on
    ``key``, paired by seed: {interval, seeds, outside}, ``outside`` the call runs beyond
    the fixed points' bandwidths, left out (interval None when every run is)."""
    kept, curve, outside = [], [], 0
    for m in call:
        at = _fixed_curve_at(m, fixed, key)
        if at == "outside":
            outside += 1
        elif at is not None:
            kept.append(m)
            curve.append({"eval_seed": m["eval_seed"], key: at})
    found = paired_difference(kept, curve, key)
    if found is None:
        return {"interval": None, "seeds": [], "outside": outside}
    return {"interval": found[0].as_dict(), "seeds": found[1], "outside": outside}


def write_frontier_report(experiment: ExperimentDir, runs: Runs, meta: dict[str, Any]) -> None:
    """The figure, ``frontier.json`` and the report of ``runs``. ``meta``: the horizons,
    seeds, mode and budgets (``callwm.experiments.frontier``)."""
    horizons = list(meta["horizons"])
    success = meta["mode"] == "full"  # world_model: no policy was learned
    prediction = prediction_keys(horizons)
    keys = [BANDWIDTH, *prediction, *([SUCCESS] if success else [])]
    rows = [
        {"point": p.name, "kind": p.kind, "value": p.value, "label": p.label,
         "seeds": [m["eval_seed"] for m in ms],
         **{k: None if (iv := _interval(ms, k)) is None else iv.as_dict() for k in keys}}
        for p, ms in runs.items()
    ]  # fmt: skip
    fixed = [m for p, ms in runs.items() if p.kind == "fixed" for m in ms]
    findings = [
        {"c": p.value, "differences": {k: above_fixed(ms, fixed, k) for k in prediction}}
        for p, ms in runs.items()
        if p.kind == "call"
    ]
    floor = floor_of(runs)
    _figure(experiment, runs, horizons, floor, success)
    main = _main_horizon(horizons)
    finding = " ".join(_finding(findings, f"{m}@{main}") for m in METRICS)
    finding += "\n\n" + _persistence(runs, prediction)
    atomic_write_json(
        experiment.frontier_table,
        {"meta": meta, "floor": floor, "points": rows, "call_above_fixed": findings,
         "finding": finding},
    )  # fmt: skip
    atomic_write_text(
        experiment.report, _markdown(experiment, runs, rows, findings, meta, keys, finding)
    )


# ---------------------------------------------------------------- the figure


def _panel(ax, runs: Runs, key: str, label: str, floor: float) -> None:
    """Every point's mean and interval on both axes, the fixed points joined; the
    persistence baselines of the full runs as horizontal lines."""
    curve = []
    for point, ms in runs.items():
        x, y = _interval(ms, BANDWIDTH), _interval(ms, key)
        if x is None or y is None:
            continue
        marker, color = STYLE[point.kind]
        at = max(x.mean, floor)
        ax.errorbar(
            at, y.mean, xerr=[[at - max(x.low, floor)], [max(x.high, floor) - at]],
            yerr=[[y.mean - y.low], [y.high - y.mean]], fmt=marker, color=color, capsize=2,
            mfc=color if x.mean > 0 else "none", ms=9 if marker == "*" else 5,
        )  # fmt: skip
        tag = point.tag if x.mean > 0 else f"{point.tag}, 0 MB"
        ax.annotate(tag, (at, y.mean), xytext=(3, 3), textcoords="offset points", fontsize=6)
        if point.kind == "fixed":
            curve.append((at, y.mean))
    if len(curve) > 1:
        ax.plot(*zip(*sorted(curve), strict=True), "-", color=STYLE["fixed"][1], lw=1, zorder=0)
    full = [ms for p, ms in runs.items() if p.kind == "full"]
    for prefix, (_, style) in PERSISTENCE.items():
        iv = _interval(full[0], prefix + key) if full else None
        if iv is not None:
            ax.axhline(iv.mean, color="0.4", ls=style, lw=1)
    ax.set_xscale("log")
    ax.set_xlabel("MB per 0.1 s")
    ax.set_ylabel(label)
    ax.grid(alpha=0.3)


def _figure(experiment: ExperimentDir, runs: Runs, horizons, floor: float, success: bool):
    import matplotlib.lines as mlines
    import matplotlib.pyplot as plt

    cols = len(horizons) + success
    fig, axes = plt.subplots(2, cols, figsize=(3.6 * cols, 6.4), squeeze=False)
    for row, (metric, (_, name)) in enumerate(METRICS.items()):
        for col, h in enumerate(horizons):
            _panel(axes[row, col], runs, f"{metric}@{h}", f"{name} at {h} steps", floor)
    if success:
        _panel(axes[0, -1], runs, SUCCESS, "success rate (% waypoints)", floor)
        axes[1, -1].axis("off")
    labels = {"fixed": "LSI, fixed range (0 m: local)", "call": "LSI, call (c)"}
    handles = [
        mlines.Line2D([], [], marker=marker, color=color, ls="-" if kind == "fixed" else "",
                      ms=9 if marker == "*" else 5,
                      label=labels.get(kind) or SETTINGS[kind].label)
        for kind, (marker, color) in STYLE.items()
    ] + [
        mlines.Line2D([], [], color="0.4", ls=style, label=f"persistence: {text} (full obs.)")
        for text, style in PERSISTENCE.values()
    ]  # fmt: skip
    fig.legend(handles=handles, loc="lower center", ncol=3, fontsize="small", frameon=False)
    mode = "world model only" if not success else "full training"
    fig.suptitle(
        f"Prediction accuracy against bandwidth ({mode}; open markers: 0 MB, drawn at {floor:g})"
    )
    fig.tight_layout(rect=(0, 0.08, 1, 0.96))
    save_figure(fig, experiment.frontier_figure)


# ---------------------------------------------------------------- the report


def _column(key: str) -> str:
    if key == BANDWIDTH:
        return "bandwidth (MB / 0.1 s)"
    if key == SUCCESS:
        return "success (%)"
    metric, h = key.split("@")
    return f"{METRICS[metric][0]} @{h}"


def _verdict(iv: Interval) -> str:
    if iv.low > 0:
        return "above"
    if iv.high < 0:
        return "below"
    return "not apart"


def _finding(findings: list[dict[str, Any]], key: str) -> str:
    """The sentence on ``key``: where each call point lies against the fixed curve."""
    metric, h = key.split("@")
    parts, verdicts = [], set()
    for f in findings:
        d, c = f["differences"][key], f"c = {f['c']:g}"
        if d["interval"] is None:
            parts.append(f"{c}: no run within the fixed points' bandwidths")
            verdicts.add("outside")
            continue
        iv, seeds = Interval(**d["interval"]), len(d["seeds"])
        verdict = _verdict(iv)
        verdicts.add(verdict)
        how = "one seed, no interval" if seeds == 1 else f"paired by seed, {seeds} seeds"
        left = f", {d['outside']} run(s) beyond the fixed points left out" if d["outside"] else ""
        where = (
            "is not apart from the curve:"
            if verdict == "not apart"
            else f"lies {verdict} the curve by"
        )
        parts.append(f"{c} {where} {iv.cell(3)} ({how}{left})")
    every = "every" if verdicts == {"above"} else "not every"
    return (
        f"In {METRICS[metric][1]} at {h} steps, {every} `call` point lies above the "
        f"fixed-range curve at equal bandwidth: " + "; ".join(parts) + "."
    )


def _persistence(runs: Runs, keys: Sequence[str]) -> str:
    """The sentence on the floor: at each metric, the points above the better of the
    persistence baselines of the full runs, paired by seed."""
    full = [m for p, ms in runs.items() if p.kind == "full" for m in ms]
    parts = []
    for key in keys:
        held = [
            {"eval_seed": m["eval_seed"], key: max(vs)}
            for m in full
            if (vs := [m[p + key] for p in PERSISTENCE if m.get(p + key) is not None])
        ]
        above = [
            p.tag
            for p, ms in runs.items()
            if (d := paired_difference(ms, held, key)) is not None and d[0].low > 0
        ]
        parts.append(f"{_column(key)}: {', '.join(above) or 'none'}")
    return (
        "Above the better persistence baseline of the same seed (paired by seed, its "
        "interval above 0): " + "; ".join(parts) + "."
    )


def _main_horizon(horizons: Sequence[int]) -> int:
    """The horizon the finding leads with: 30 steps where the preset has it, else the
    middle one."""
    return 30 if 30 in horizons else sorted(horizons)[len(horizons) // 2]


def _digits(rows: list[dict[str, Any]]) -> int:
    """Decimals that give the smallest positive mean bandwidth three significant digits."""
    sent = [r[BANDWIDTH]["mean"] for r in rows if r[BANDWIDTH] and r[BANDWIDTH]["mean"] > 0]
    return max(4, 2 - int(np.floor(np.log10(min(sent))))) if sent else 4


def _markdown(experiment, runs: Runs, rows, findings, meta, keys, finding: str) -> str:
    digits = {k: _digits(rows) if k == BANDWIDTH else 4 for k in keys}

    def cells(ivs: Mapping[str, Interval | dict | None]) -> list[str]:
        """Each key's cell; "-" for none."""
        found = {k: Interval(**iv) if isinstance(iv, dict) else iv for k, iv in ivs.items()}
        return [cell(found.get(k), digits[k]) for k in keys]

    table_rows = [[r["label"], len(r["seeds"]), *cells(r)] for r in rows]
    full = [ms for p, ms in runs.items() if p.kind == "full"]
    for prefix, (text, _) in PERSISTENCE.items():
        if full:
            ivs = {k: _interval(full[0], prefix + k) for k in keys if "@" in k}
            table_rows.append([f"persistence: {text} (full obs.)", len(full[0]), *cells(ivs)])
    table = markdown_table(["point", "seeds", *map(_column, keys)], table_rows)
    diff_rows = [
        [f"c = {f['c']:g}", _column(k), (iv := Interval(**d["interval"])).cell(4), _verdict(iv),
         len(d["seeds"]), d["outside"]]
        for f in findings
        for k, d in f["differences"].items()
        if d["interval"] is not None
    ]  # fmt: skip
    header = ["call", "metric", "call minus fixed curve", "lies", "seeds", "left out"]
    differences = (
        markdown_table(header, diff_rows)
        if diff_rows
        else "No `call` run's bandwidth lies within the fixed points'.\n"
    )
    return (
        f"# Bandwidth–accuracy frontier\n\n{_setup(meta)}\n\n"
        f"Every cell: the mean over seeds and its 95 % interval [low, high] (over seeds and "
        f"evaluation episodes for success, over seeds for bandwidth and prediction; one "
        f"seed gives the value alone). AP and IoU score the predicted vehicle occupancy "
        f"against the full observation's; the persistence rows hold the full "
        f"observation's last frame.\n\n"
        f"![frontier]({experiment.frontier_figure.name})\n\n{table}\n"
        f"## Finding\n\n{finding}\n\n"
        f"Each difference: a call run minus the fixed-range curve of its seed at its "
        f"bandwidth, the curve linear in log bandwidth between the fixed points that send "
        f"something; call runs beyond those points' bandwidths are left out.\n\n{differences}"
    )


def _setup(meta: dict[str, Any]) -> str:
    """What was run, and in which mode."""
    ranges = ", ".join(f"{r:g}" for r in meta["ranges"])
    cs = ", ".join(f"{c:g}" for c in meta["cs"])
    text = (
        f"Preset `{meta['preset']}`, seeds {meta['seeds']}, {meta['steps']} training steps; "
        f"evaluation: {meta['eval_steps']} testing steps, {meta['prediction_steps']} "
        f"keep-lane prediction steps, horizons {list(meta['horizons'])}. Points: `lsi` at "
        f"fixed ranges {ranges} m (0 m: the `local` setting, nothing sent), `lsi` under "
        f"`call` at c = {cs} (`comm.error: {meta['error']}`), `full` and `oracle`.\n\n"
    )
    if meta["mode"] == "world_model":
        return text + (
            "**Mode: world model only** (`train.mode: world_model`): after the random "
            "prefill every agent keeps its lane and speed and only the world model learns, "
            "with the ranges adapting as in training. No policy is learned, so the figure "
            "has no success panel; the bandwidth is the evaluation's testing drive's (the "
            "untrained actor's), from the ranges training ended with."
        )
    return text + (
        "**Mode: full training** (`train.mode: full`): the world model and the "
        "actor-critic learn; success is the learned policy's."
    )
