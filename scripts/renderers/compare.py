"""Tables of a ``callwm compare`` filed by ``scripts/results.py compare``: the settings on
the training road beside the paper, each run's rise, and the roads of ``eval.maps``."""

from __future__ import annotations

from scripts.renderers.format import fmt, source, table

COMPARE_KEYS = ("success_rate", "collision_rate", "avg_return", "avg_ttc_closing", "bandwidth_mb")


def _per_setting(data: dict) -> tuple[dict, dict[str, list[dict]]]:
    """The compare's meta and, per setting in run order, its runs."""
    from callwm.settings import SETTINGS

    res = data["runs"][0]
    settings: dict[str, list[dict]] = {}
    order = list(SETTINGS)
    for r in sorted(res["runs"], key=lambda r: (order.index(r["setting"]), r["seed"])):
        settings.setdefault(r["setting"], []).append(r)
    return res["meta"], settings


def compare(data: dict) -> str:
    """Per setting on the training road: success, collisions and return as mean and 95 %
    interval over seeds and episodes where the file keeps the runs' episodes (mean ± std
    over seeds otherwise, and for the other columns), and the paper's numbers."""
    from callwm.report.intervals import EPISODE_RATIOS, run_interval
    from callwm.report.paper import paper_cell
    from callwm.tables import mean_std

    def cell(ms: list[dict], key: str, digits: int) -> str:
        if key in EPISODE_RATIOS and all("per_episode" in m for m in ms):
            return run_interval(ms, key).cell(digits)
        return mean_std([m.get(key) for m in ms], digits)

    meta, settings = _per_setting(data)
    acc = [f"latent_accuracy@{h}" for h in meta["horizons"]]
    iou = [f"iou@{h}" for h in (meta["horizons"][0], meta["horizons"][-1])]
    header = ["setting", "success %", "collision %", "return", "TTC closing in (s)"]
    header += ["MB / 0.1 s", *[f"latent acc. @{h} %" for h in meta["horizons"]]]
    header += [f"IoU @{k.split('@')[1]}" for k in iou]
    # the persistence baseline (the last frame held with the ego's motion), where filed
    floor = [f"hold_ego_{k}" for k in iou if any(f"hold_ego_{k}" in m for m in _all(settings))]
    header += [f"held frame IoU @{k.split('@')[1]}" for k in floor]
    header += ["paper: success / MB / " + " / ".join(f"@{h}" for h in meta["horizons"])]
    digits = {"bandwidth_mb": 4, "collision_rate": 2, "avg_ttc_closing": 2}
    rows = []
    for s, runs in settings.items():
        ms = [r["roads"][meta["map"]] for r in runs]
        rows.append(
            [s]
            + [cell(ms, k, digits.get(k, 1)) for k in (*COMPARE_KEYS, *acc)]
            + [mean_std([m.get(k) for m in ms], 3) for k in (*iou, *floor)]
            + [paper_cell(s, ("success_rate", "bandwidth_mb", *acc))]
        )
    return table(header, rows) + source(data)


def hetero(data: dict) -> str:
    """A compare of ``hetero`` beside ``lsi`` and ``local`` on the training road: the
    report's heterogeneous-agents table and its paired differences."""
    from callwm.report.experiment import hetero_summary

    meta, settings = _per_setting(data)
    metrics = {s: [r["roads"][meta["map"]] for r in runs] for s, runs in settings.items()}
    header, rows, text = hetero_summary(metrics, meta["horizons"])
    return table(header, rows) + "\n" + text + "\n\n" + source(data)


def _all(settings: dict[str, list[dict]]) -> list[dict]:
    """Every run's metrics on every road."""
    return [m for runs in settings.values() for r in runs for m in r["roads"].values()]


def rise(data: dict) -> str:
    """Per run of a compare, its training episodes in the first and the last fifth of its
    steps (success rate, return) and the step of the policy it selected."""
    meta, settings = _per_setting(data)
    header = ["setting", "seed", "training success %, first / last fifth"]
    header += ["training return, first / last fifth", "selected step", "success % (evaluation)"]
    rows = []
    for s, runs in settings.items():
        for r in runs:
            t = r["training"]
            rows.append(
                [s, r["seed"]]
                + [
                    f"{fmt(t['first'][k], 1)} / {fmt(t['last'][k], 1)}"
                    for k in ("success_rate", "return")
                ]
                + [r["selected_step"] if r["selected_step"] is not None else "-"]
                + [fmt(r["roads"][meta["map"]]["success_rate"], 1)]
            )
    return table(header, rows) + source(data)


def roads(data: dict) -> str:
    """Per setting and road (training road first), success and latent accuracy."""
    from callwm.tables import mean_std

    meta, settings = _per_setting(data)
    far = f"latent_accuracy@{max(meta['horizons'])}"
    header = [
        "setting",
        "road",
        "success %",
        "collision %",
        f"latent acc. @{max(meta['horizons'])} %",
    ]
    rows = []
    for s, runs in settings.items():
        for road in (meta["map"], *meta["eval_maps"]):
            ms = [r["roads"][road] for r in runs if road in r["roads"]]
            trained = " (trained)" if road == meta["map"] else ""
            rows.append([s, f"`{road}`{trained}"] + [
                mean_std([m.get(k) for m in ms], d)
                for k, d in (("success_rate", 1), ("collision_rate", 2), (far, 1))
            ])  # fmt: skip
    return table(header, rows) + source(data)
