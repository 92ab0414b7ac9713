"""The ``information`` summary: ``callwm bench information`` on every task filed, one row
per task, each setting's success with its 95 % interval and full's gain over local."""

from __future__ import annotations

import shlex

from scripts.renderers.format import table

PREFIX = "information-"
SETTINGS = ("local", "oracle", "full")


def _interval(x: dict | None, digits: int = 1, sign: str = "") -> str:
    if x is None:
        return "-"
    return (
        f"{x['mean']:{sign}.{digits}f} [{x['low']:{sign}.{digits}f}, {x['high']:{sign}.{digits}f}]"
    )


def information(files: list[dict]) -> str:
    """Rows: the task (the results file's name after ``information-``), the preset and
    overrides, the steps driven, success per setting, full minus local paired by seed,
    and collisions of local and full."""
    rows, dates = [], set()
    for data in files:
        dates.add(data["date"])
        task = data["name"].split(PREFIX, 1)[-1]
        for run in data["runs"]:
            res, words = run["result"], shlex.split(run["command"])
            sets = [words[i + 1] for i, w in enumerate(words[:-1]) if w == "--set"]
            got = res["settings"]
            success = [_interval(got.get(s, {}).get("success_rate")) for s in SETTINGS]
            gain = res["differences"].get("full-local", {}).get("success_rate")
            hits = " / ".join(
                f"{got[s]['collision_rate']['mean']:.2f}" if s in got else "-"
                for s in ("local", "full")
            )
            rows.append(
                [
                    f"`{task}`",
                    " ".join([f"`{res['preset']}`", *(f"`{s}`" for s in sets)]),
                    f"{res['steps']:,} x {len(res['seeds'])}",
                    *success,
                    f"**{_interval(gain, sign='+')}**" if gain else "-",
                    hits,
                ]
            )
    header = ["task", "preset and overrides", "steps x seeds"]
    header += [f"{s} success %" for s in SETTINGS]
    header += ["full - local (points)", "collision % local / full"]
    files_named = ", ".join(f"`results/{d['name']}.json`" for d in files)
    m = files[0]["machine"]
    return (
        table(header, rows)
        + f"\n{', '.join(sorted(dates))}, {m['cpu']} ({m['cores']} cores), SUMO {m['sumo']}. "
        f"`callwm bench information`: the scripted driver, "
        f"95 % intervals over seeds and episodes, full - local paired by seed. "
        f"Sources: {files_named}.\n"
    )
