"""The tables of ``scripts.measure.errors`` (``range_errors``): each prediction error's
distribution per model and per slot, and how well each separates slots at one training
step from the change across training."""

from __future__ import annotations

from scripts.renderers.format import fmt, source, table

MEASURES = ("kl", "latent", "bev", "paper_w1")
SEPARATED = (*MEASURES, "paper_latent", "paper_route")  # the paper's at weight 1, its terms
NAMES = {
    "paper_w1": "paper",
    "paper_latent": "paper, latents only",
    "paper_route": "paper, route only",
}


def _name(measure: str) -> str:
    return NAMES.get(measure, measure)


def range_errors(data: dict) -> str:
    """The distributions, then the separation, above one source line."""
    return _distributions(data) + "\n" + _separation(data) + source(data)


def _distributions(data: dict) -> str:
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
    return table(["model", "updates", *names], rows)


def _separation(data: dict) -> str:
    """Per measure (of the first run; the paper's at every run's window K): the spread
    across slots at one training step, its ratio to the change across training, the rank
    correlation of a model's mean with its training step per setting, and that of the
    slots' window means with their window's IoU."""
    rows = []
    for i, r in enumerate(data["runs"]):
        res = r["result"]
        for name in SEPARATED if i == 0 else ("paper_w1",):  # one-step ones need no K
            s = res["separation"][name]
            clocks = ", ".join(f"{k} {fmt(c, 2)}" for k, c in s["mean_vs_step"].items())
            k = res["window"] if name.startswith("paper") else "-"
            cells = [s["slot_spread"], s["spread_over_change"]]
            rows.append([_name(name), k, *(fmt(c, 2) for c in cells), clocks or "-"])
            rows[-1].append(fmt(s["vs_iou"], 2))
    header = ["measure", "K", "slot spread", "spread / change over training"]
    header += ["rank corr. with step", "rank corr. with IoU"]
    return table(header, rows)
