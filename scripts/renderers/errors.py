"""Tables of ``scripts.measure.errors``: each prediction error's distribution per model
and per slot (``range_errors``), and how well each separates slots at one training step
from the change across training (``error_separation``)."""

from __future__ import annotations

from scripts.renderers.format import fmt, source, table

MEASURES = ("kl", "latent", "bev", "paper_w1")
NAMES = {
    "paper_w1": "paper",
    "paper_latent": "paper, latents only",
    "paper_route": "paper, route only",
}


def _name(measure: str) -> str:
    return NAMES.get(measure, measure.replace("paper_w", "paper, weight "))


def range_errors(data: dict) -> str:
    """Per model of the first run: each measure's mean over slots and steps, with the
    spread across slots (the standard deviation of the slots' window means) in brackets."""
    res = data["runs"][0]["result"]
    names = [_name(m) for m in MEASURES]
    names[-1] += f" (K = {res['window']})"
    rows = []
    for m in res["models"]:
        cells = [
            f"{fmt(m['measures'][n]['step_mean'], 2)} ({fmt(m['measures'][n]['slot_spread'], 2)})"
            for n in MEASURES
        ]
        step = "untrained" if m["step"] == 0 else f"step {m['step']}"
        rows.append([f"{m['setting']}, {step}", m["updates"], *cells])
    return table(["model", "updates", *names], rows) + source(data)


def error_separation(data: dict) -> str:
    """Per measure (of the first run; the paper's at every run's window K): the spread
    across slots at one training step, its ratio to the change across training, the rank
    correlation of a model's mean with its training step per setting, and that of the
    slots' window means with their window's IoU."""
    rows = []
    for i, r in enumerate(data["runs"]):
        res = r["result"]
        for name, s in res["separation"].items():
            if i and name != "paper_w1":
                continue  # the one-step measures do not depend on K
            clocks = ", ".join(f"{k} {fmt(c, 2)}" for k, c in s["mean_vs_step"].items())
            k = res["window"] if name.startswith("paper") else "-"
            cells = [s["slot_spread"], s["spread_over_change"]]
            rows.append([_name(name), k, *(fmt(c, 2) for c in cells), clocks or "-"])
            rows[-1].append(fmt(s["vs_iou"], 2))
    header = ["measure", "K", "slot spread", "spread / change over training"]
    header += ["rank corr. with step", "rank corr. with IoU"]
    return table(header, rows) + source(data)
