"""The docs' figures drawn from results/: ``FIGURES`` maps a file under docs/ to the
function that draws it and the results files it reads."""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path

from scripts.filing import ROOT, read


def keyframes_under_loss(history: dict, resync: dict) -> object:
    """Decodable links against MB per 0.1 s at 30 m under 30 % loss: int8 keyframes with a
    delta history of K = 1-4 without resync requests, and K = 1, 3 with them, beside the
    bytes of h in every message at the same precision."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    def points(data: dict, resync: bool | None) -> list[tuple[int, float, float, float]]:
        out = []
        for r in data["runs"]:
            res, k = r["result"], r["result"]["keyframes"]
            lossy = res["range_m"] == 30 and res["drop"] == 0.3
            if lossy and (resync is None or k["resync"] == resync):
                mb = res["lsi"]["mb_per_step"]
                out.append((k["delta_history"], mb, k["decodable_share"], k["full_mb_per_step"]))
        return sorted(out)

    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=120)
    lines = (("no resync", points(history, None), "o-"), ("resync", points(resync, True), "s-"))
    for label, pts, style in lines:
        ax.plot([p[1] for p in pts], [p[2] for p in pts], style, label=label)
        for k, mb, share, _ in pts:
            ax.annotate(f"K={k}", (mb, share), textcoords="offset points", xytext=(5, -10))
    full = lines[0][1][0][3]
    ax.axvline(full, color="grey", ls="--")
    ax.text(full, 0.3, "h in every \nmessage (int8) ", color="grey", va="center", ha="right")
    ax.set_xscale("log")
    ax.set_xticks([0.008, 0.01, 0.02, 0.03, 0.06])
    ax.xaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%.3g"))
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.set_xlabel("MB per 0.1 s (230 vehicles, 30 m range)")
    ax.set_ylabel("share of links decodable")
    ax.set_ylim(0, 1.05)
    ax.set_title("int8 keyframes under 30 % loss", fontsize=10)
    ax.legend(loc="lower right")
    fig.tight_layout()
    return fig


def learn_per_update(title: str, *data: dict) -> object:
    """Success of each ``bench learn`` run of the ``data`` files against its updates
    (left) and its training minutes (right), one line per run label, each point an
    evaluation; ``title`` above."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(8.4, 3.4), dpi=120, sharey=True)
    for r in [r for d in data for r in d["runs"]]:
        pts = r["result"]["points"]
        for ax, key in zip(axes, ("updates", "train_minutes"), strict=True):
            ax.plot([p[key] for p in pts], [p["success_rate"] for p in pts], "o-", label=r["label"])
    axes[0].set_xlabel("updates")
    axes[1].set_xlabel("training minutes (the machine's load: the results note)")
    axes[0].set_ylabel("success % (held-out traffic)")
    axes[0].legend(loc="lower right", fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


FIGURES: dict[str, tuple[Callable[..., object], tuple[str, ...]]] = {
    "docs/learn-update-paths.png": (
        functools.partial(
            learn_per_update, "drive, local, empty road: the same run in each update path"
        ),
        ("2026-12-21-learn-update-paths", "2026-12-21-learn-fast-paths"),
    ),
    "docs/learn-learners.png": (
        functools.partial(learn_per_update, "drive, local, empty road: one learner and two"),
        ("2026-12-21-learn-learners",),
    ),
    "docs/keyframes-under-loss.png": (
        keyframes_under_loss,
        ("2026-12-17-keyframe-history", "2026-12-17-keyframe-resync"),
    ),
}


def draw(name: str, out: Path | None = None) -> Path:
    """Draw ``FIGURES[name]`` from its results files into ``out`` (default: ``name``)."""
    import matplotlib.pyplot as plt

    draw_figure, files = FIGURES[name]
    fig = draw_figure(*(read(f) for f in files))
    path = out or ROOT / name
    fig.savefig(path, metadata={"Software": None})
    plt.close(fig)
    return path
