"""Tables of ``callwm bench learn`` runs: the per-run ``learn`` table, and the ``budget``
summary of what a training budget's selected policies reach against the idle action."""

from __future__ import annotations

import math
import re
import shlex
from pathlib import Path

from scripts.renderers.format import fmt, source, table


def learn(data: dict) -> str:
    """One row per ``bench learn`` run: its overrides, the last point, the best success and
    (with ``train.validate_every``) the selected policy on the held-out seed."""
    rows = []
    for r in data["runs"]:
        res, words = r["result"], shlex.split(r["command"])
        sets = [words[i + 1] for i, w in enumerate(words[:-1]) if w == "--set"]
        last, idle = res["final"], res["idle_reference"]
        best = max(res["points"], key=lambda p: p["success_rate"])
        rows.append(
            [
                r.get("label") or "-",
                "<br>".join(f"`{s}`" for s in sets) or "-",
                last["step"],
                last["updates"],
                fmt(last["train_minutes"], 1),
                f"{fmt(last['success_rate'], 1)} (best {fmt(best['success_rate'], 1)})",
                fmt(last["collision_rate"], 2),
                fmt(last["avg_return"], 1),
                f"{fmt(idle['success_rate'], 1)} / {fmt(idle['avg_return'], 1)}",
                _selected(res.get("selected"), res.get("selected_idle")),
            ]
        )
    header = ["run", "overrides", "env steps", "updates", "train min", "success %"]
    header += ["collision %"]
    header += ["return", "idle success % / return", "selected: success % / collision %"]
    return table(header, rows) + source(data)


def _selected(point: dict | None, idle: dict | None) -> str:
    """The selected policy's success and collisions, its step and (in files written since
    ``bench learn`` took ``--selected-steps``) the steps it was driven and idle's success."""
    if point is None:
        return "-"
    rates = f"{fmt(point['success_rate'], 1)} / {fmt(point['collision_rate'], 2)}"
    if "steps" not in point:
        return f"{rates} (step {point['step']})"
    over = f"{point['steps']} steps, idle {fmt(idle['success_rate'], 1)}"
    return f"{rates} (step {point['step']}; {over})"


def wilson(rate: float, n: int, z: float = 1.96) -> tuple[float, float]:
    """The 95 % Wilson interval of a success share ``rate`` (0-100) over ``n`` trials, in %."""
    p = rate / 100
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return 100 * (centre - half), 100 * (centre + half)


def budget(files: list[dict]) -> str:
    """What a budget's selected policies reach, one row per policy: ``bench learn`` runs
    and ``callwm compare`` runs, each driven the longest any of ``files`` drove it (a
    ``scripts.measure.policy_misses`` run of it, else its own selected point), with a 95 %
    Wilson interval over its agent episodes, beside the idle action under the same seed over
    the same steps."""
    runs: dict[str, dict] = {}  # run path or name -> setting, label, seed, budget
    measured, idles, rows = [], {}, []
    for data in files:
        for r in data["runs"]:
            res = r["result"] if "result" in r else None
            if res is not None and "points" in res:  # bench learn
                words = shlex.split(r["command"])
                seed = next((int(w[5:]) for w in words if re.fullmatch(r"seed=\d+", w)), 0)
                last = res["final"]
                runs[res["run"]] = {
                    "label": r.get("label") or res["setting"],
                    "setting": res["setting"],
                    "seed": seed,
                    "budget": f"{fmt(last['train_minutes'], 0)} min, {last['step']:,} env steps",
                    "learn": res,
                }
            elif res is not None and "by_end" in res:  # scripts.measure.policy_misses
                measured.append(res)
            elif "meta" in r:  # callwm compare
                for c in r["runs"]:
                    runs[c["run"]] = {
                        "label": f"`callwm compare --preset {r['meta']['preset']}`",
                        "setting": c["setting"],
                        "seed": c["seed"],
                        "budget": f"{r['meta']['steps']:,} env steps",
                    }

    def info(path: str) -> dict:
        found = runs.get(path) or runs.get(Path(path).name)
        if found is None:
            raise ValueError(f"{path}: no bench learn or compare run of it in the table's files")
        return found

    for m in measured:
        if m["policy"] == "idle":
            idles[(info(m["run"])["seed"], m["steps"])] = m
    driven = {}
    for m in (m for m in measured if m["policy"] != "idle"):
        run = info(m["run"])
        driven[id(run)] = True
        idle = idles.get((run["seed"], m["steps"]))
        rows.append(_budget_row(run, m, m["updates"], idle and idle["success_rate"], m["steps"]))
    for run in runs.values():
        sel = run.get("learn", {}).get("selected")
        if sel is None or id(run) in driven:
            continue
        idle = run["learn"].get("selected_idle") or run["learn"]["idle_reference"]
        steps = sel.get("steps", run["learn"]["eval_steps"])
        rows.append(_budget_row(run, sel, sel["updates"], idle["success_rate"], steps))
    header = ["run", "setting", "seed", "trained", "selected policy's updates", "steps driven"]
    header += ["success % (95 % interval)", "episodes", "idle success %"]
    dates = sorted({d["date"] for d in files})
    when = dates[0] if len(dates) == 1 else f"{dates[0]} to {dates[-1]}"
    names = ", ".join(f"`results/{d['name']}.json`" for d in files)
    return table(header, rows) + f"\n{when}. Per-run notes, curves and collisions: {names}.\n"


def _budget_row(run: dict, point: dict, updates: int, idle: float | None, steps: int) -> list:
    lo, hi = wilson(point["success_rate"], point["episodes"])
    return [
        run["label"],
        run["setting"],
        run["seed"],
        run["budget"],
        f"{updates:,}",
        f"{steps:,}",
        f"**{fmt(point['success_rate'], 1)}** ({lo:.0f}-{hi:.0f})",
        point["episodes"],
        fmt(idle, 1),
    ]
