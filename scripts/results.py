"""Benchmark figures as data: record ``callwm bench ... --json`` runs, render the docs' tables.

    python scripts/results.py record NAME --note TEXT -- callwm bench sim ... --json [-- ...]
    python scripts/results.py add NAME --note TEXT [LABEL=]RUN_DIR/learn.json [...]
    python scripts/results.py compare NAME --note TEXT [--minutes M] COMPARE_DIR
    python scripts/results.py render           # rewrite the tables in docs/ from results/
    python scripts/results.py render --check   # exit 1 if a table differs from its JSON

``add`` files what ``callwm bench learn`` wrote into its run directories (long runs are
started by hand, not by ``record``) in the same form, ``compare`` the metrics of a
``callwm compare`` directory's runs. ``record`` runs each command (``--``
separates them) under ``nice``, and writes
``results/NAME.json``: the date, the machine (CPU model, cores, load, Python, torch, SUMO
and callwm versions), the note, and every command with the JSON object it printed. In
``README.md`` and ``docs/*.md`` a table lives between ``<!-- results NAME TABLE -->`` and
``<!-- /results -->``; ``render`` replaces what is between them with ``TABLES[TABLE]``
applied to ``results/NAME.json``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import re
import shlex
import statistics
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS, DOCS = ROOT / "results", ROOT / "docs"
BLOCK = re.compile(r"(<!-- results (\S+) (\S+) -->\n)(.*?)(<!-- /results -->)", re.S)


def machine() -> dict:
    from importlib.metadata import version

    import torch

    import callwm

    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "gpu": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
        "os": platform.platform(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "sumo": version("eclipse-sumo"),
        "callwm": callwm.__version__,
    }


def record(name: str, note: str, commands: list[list[str]]) -> Path:
    runs = []
    load_before = os.getloadavg()
    for cmd in commands:
        print("$", shlex.join(cmd), file=sys.stderr)
        out = subprocess.run(["nice", "-n", "10", *cmd], capture_output=True, text=True)
        if out.returncode != 0:
            sys.exit(f"results: {shlex.join(cmd)} failed: {out.stderr.strip()[-500:]}")
        runs.append({"command": shlex.join(cmd), "result": json.loads(out.stdout)})
    return _write(name, note, runs, [load_before[0], os.getloadavg()[0]])


def add(name: str, note: str, files: list[str]) -> Path:
    """``results/NAME.json`` from ``learn.json`` files, each with the command that made it
    and, given as ``LABEL=PATH``, a label (what the code of that run differed in)."""
    runs = []
    for spec in files:
        label, _, file = spec.rpartition("=")
        result = json.loads(Path(file).read_text())
        runs.append({"command": result.pop("command"), "label": label, "result": result})
    load = os.getloadavg()[0]
    return _write(name, note, runs, [load, load])


def _write(name: str, note: str, runs: list[dict], load: list[float]) -> Path:
    data = {
        "name": name,
        "date": dt.datetime.now(dt.UTC).date().isoformat(),
        "machine": {**machine(), "load_avg_1min": load},
        "note": note,
        "runs": runs,
    }
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps(data, indent=2) + "\n")
    return path


def _table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _source(data: dict) -> str:
    m = data["machine"]
    load = "-".join(f"{x:.1f}" for x in m["load_avg_1min"])
    return (
        f"\n{data['date']}, {m['cpu']} ({m['cores']} cores, load average {load}), "
        f"torch {m['torch']}, SUMO {m['sumo']}. {data['note']} "
        f"Source: `results/{data['name']}.json`.\n"
    )


def _sim(data: dict) -> str:
    keys = ["env_steps_per_s", "agent_steps_per_s", "sumo_only_steps_per_s"]
    keys += ["sumo_read_poses_steps_per_s", "env_over_sumo_only", "collisions", "teleports"]
    header = ["command", *[f"`{k}`" for k in keys]]
    rows = [[f"`{r['command']}`", *[_fmt(r["result"].get(k)) for k in keys]] for r in data["runs"]]
    return _table(header, rows) + _source(data)


def _bev(data: dict) -> str:
    rows = []
    for r in data["runs"]:
        res = r["result"]
        rows.append([f"`{r['command']}`", _fmt(res["bev_per_s"]), _fmt(res["env_steps_per_s"])])
    return _table(["command", "`bev_per_s`", "`env_steps_per_s`"], rows) + _source(data)


def _comm(data: dict) -> str:
    rows = []
    for r in data["runs"]:
        res, cmd = r["result"], shlex.split(r["command"])
        rng = cmd[cmd.index("--range") + 1] if "--range" in cmd else "30"
        rows.append(
            [
                "all" if rng == "inf" else f"{rng} m",
                _fmt(res["lsi"]["messages_per_step"]),
                _fmt(res["lsi"]["message_bytes"]),
                _fmt(res["lsi"]["mb_per_step"], 3),
                _fmt(res["lss"]["mb_per_step"], 3),
                f"{_fmt(res['full']['mb_per_step'])} / {_fmt(res['full_packed']['mb_per_step'])}",
                _fmt(res["lsi"]["received_mb_per_agent_step"], 3),
                _fmt(res["send_ms_per_step"]),
                _fmt(res["fuse_ms_per_step"]),
            ]
        )
    header = ["range", "lsi messages / step", "lsi mean message B", "lsi MB / step"]
    header += ["lss MB / step", "full MB / step (raw / 1-bit)", "lsi MB received / agent"]
    header += ["send ms / step", "fuse ms / step"]
    return _table(header, rows) + _source(data)


def _receiver(data: dict) -> str:
    rows = []
    for r in data["runs"]:
        res = r["result"]
        q = res.get("lsi_perfect_decoding", {})
        rows.append(
            [
                f"`{r['command']}`",
                _fmt(res["lsi"]["links_fused_per_step"]),
                _fmt(q.get("shared_recall"), 2),
                _fmt(q.get("shared_precision"), 2),
                _fmt(res.get("decode_ms_per_message")),
                _fmt(res.get("receiver_ms_per_agent_step")),
            ]
        )
    header = ["command", "lsi links fused / step", "shared recall", "shared precision"]
    header += ["decode ms / message", "receiver ms / agent step"]
    return _table(header, rows) + _source(data)


def _model(data: dict) -> str:
    rows = []
    for r in data["runs"]:
        res = r["result"]
        rows.append(
            [
                f"`{r['command']}`",
                res.get("precision", "?"),
                _fmt(res["s_per_update"]),
                _fmt(res["transitions_per_s"]),
                _fmt(res["policy_step_ms"]),
            ]
        )
    header = ["command", "precision", "s per update", "transitions/s", "policy step ms"]
    return _table(header, rows) + _source(data)


def _params(data: dict) -> str:
    parts = ["world_model", "actor", "critic", "total"]
    rows = []
    for r in data["runs"]:
        res = r["result"]
        rows.append(
            [res["size"], res["image"], *[f"{res[f'params_{p}'] / 1e6:.1f}M" for p in parts]]
        )
    return _table(["size", "image", *parts], rows) + _source(data)


def _train(data: dict) -> str:
    keys = ["env_steps_per_s", "agent_transitions_per_s", "updates_per_s", "worker_step_ms"]
    keys += ["update_ms", "learner_busy"]
    rows = []
    for r in data["runs"]:
        for w in r["result"]["runs"]:
            rows.append([w["workers"], *[_fmt(w[k]) for k in keys]])
    return _table(["workers", *[f"`{k}`" for k in keys]], rows) + _source(data)


def _learn(data: dict) -> str:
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
                _fmt(last["train_minutes"], 1),
                f"{_fmt(last['success_rate'], 1)} (best {_fmt(best['success_rate'], 1)})",
                _fmt(last["collision_rate"], 2),
                _fmt(last["avg_return"], 1),
                f"{_fmt(idle['success_rate'], 1)} / {_fmt(idle['avg_return'], 1)}",
                _selected(res.get("selected"), res.get("selected_idle")),
            ]
        )
    header = ["run", "overrides", "env steps", "updates", "train min", "success %"]
    header += ["collision %"]
    header += ["return", "idle success % / return", "selected: success % / collision %"]
    return _table(header, rows) + _source(data)


def _selected(point: dict | None, idle: dict | None) -> str:
    """The selected policy's success and collisions, its step and (in files written since
    ``bench learn`` took ``--selected-steps``) the steps it was driven and idle's success."""
    if point is None:
        return "-"
    rates = f"{_fmt(point['success_rate'], 1)} / {_fmt(point['collision_rate'], 2)}"
    if "steps" not in point:
        return f"{rates} (step {point['step']})"
    over = f"{point['steps']} steps, idle {_fmt(idle['success_rate'], 1)}"
    return f"{rates} (step {point['step']}; {over})"


def _policy_misses(data: dict) -> str:
    """Per ``results/measure_policy_misses.py`` run: success overall, by the lane changes on
    the route and by how the episode ended (episodes in brackets), and each collision."""
    ends = {"offroad": "off-road", "None": "time limit or still driving"}

    def cells(groups: dict, names: dict) -> str:
        return "<br>".join(
            f"{names.get(k, k)}: {_fmt(g['success_rate'], 1)} ({g['episodes']})"
            for k, g in groups.items()
        )

    rows = []
    for r in data["runs"]:
        res = r["result"]
        rows.append(
            [
                f"`{r['command']}`",
                "- (idle action)" if res.get("policy") == "idle" else res["updates"],
                f"{_fmt(res['success_rate'], 1)} ({res['episodes']})",
                cells(res["by_lane_changes"], {}),
                cells(res["by_end"], ends),
                "<br>".join(map(_collision, res.get("collisions", []))) or "-",
            ]
        )
    header = ["run", "updates", "success % (episodes)", "by lane changes on the route"]
    header += ["by how the episode ended", "each collision: what was hit, where, speeds"]
    return _table(header, rows) + _source(data)


def _collision(c: dict) -> str:
    """One agent's collision: what it hit, that vehicle's place in the agent's frame the
    step before (m ahead, m to the left), whether the agent's sensor saw it then (where
    the file says) and both speeds."""
    seen = {True: ", in view", False: ", out of view"}.get(c.get("seen"), "")
    return (
        f"{c['with']} at {c['ahead_m']:+g} / {c['left_m']:+g} m{seen}, "
        f"{c['speed']:g} and {c['other_speed']:g} m/s"
    )


def _keyframe_table(data: dict, header: list[str], cells: Callable, key=None) -> str:
    """One row per ``bench comm --h-wire keyframe`` run (sorted by ``key`` of its result,
    if given): its range and loss, then ``cells(result, result["keyframes"])``."""
    results = [r["result"] for r in data["runs"]]
    rows = [
        [f"{res['range_m']:g} m", f"{res['drop']:g}", *cells(res, res["keyframes"])]
        for res in (sorted(results, key=key) if key else results)
    ]
    return _table(["range", "loss", *header], rows) + _source(data)


def _keyframes(data: dict) -> str:
    """Per ``bench comm --h-wire keyframe`` run: bytes, decoding and drift."""
    header = ["h", "messages / step", "keyframes / step", "MB / step"]
    header += ["MB / step, h every step", "decodable links", "decoded px differ %"]
    header += ["max abs h error"]
    return _keyframe_table(
        data,
        header,
        lambda res, k: [
            res["h_dtype"],
            _fmt(res["lsi"]["messages_per_step"]),
            _fmt(k["keyframes_per_step"]),
            _fmt(res["lsi"]["mb_per_step"], 4),
            _fmt(k["full_mb_per_step"], 4),
            _fmt(k["decodable_share"], 2),
            f"{100 * k.get('decoded_px_differ_share', float('nan')):.2f}",
            f"{k['h_max_abs_error_vs_sender']:.1e}",
        ],
    )


def _route_reward(data: dict) -> str:
    """Per ``results/measure_route_reward.py`` run and route-distance bin: the reward the
    world model predicts against the true one, and how well it decodes its route."""
    rows = []
    for r in data["runs"]:
        res = r["result"]
        for b in res["by_route_distance"]:
            lo, hi = b["metres"]
            rows.append(
                [
                    f"`model.route_weight={res['route_weight']:g}`, {res['updates']} updates",
                    f"{lo:g}-{hi:g} m" if hi is not None else f"> {lo:g} m",
                    b["steps"],
                    _fmt(b["predicted_reward"], 2),
                    _fmt(b["reward"], 2),
                    _fmt(b["route_iou"], 2),
                ]
            )
    header = ["run", "from the route", "agent steps", "predicted reward", "reward"]
    header += ["route IoU"]
    return _table(header, rows) + _source(data)


def _keyframe_history(data: dict) -> str:
    """Per ``bench comm --h-wire keyframe --delta-history K`` run, by range, loss and K:
    bytes per delta, per keyframe and per step, and the share of links that decode."""
    header = ["delta history K", "bytes / delta", "bytes / keyframe"]
    header += ["MB / step", "decodable links", "RSSM steps / agent step"]
    return _keyframe_table(
        data,
        header,
        lambda res, k: [
            k["delta_history"],
            _fmt(k["delta_bytes"], 1),
            _fmt(1e6 * k["keyframe_mb_per_step"] / k["keyframes_per_step"], 1),
            _fmt(res["lsi"]["mb_per_step"], 4),
            _fmt(k["decodable_share"], 2),
            _fmt(k["rssm_steps_per_agent_step"], 1),
        ],
        key=lambda res: (res["range_m"], res["drop"]),
    )


def _keyframe_resync(data: dict) -> str:
    """Per ``bench comm --h-wire keyframe --[no-]resync`` run, by range, loss, K and
    resync: keyframes and requests per step, their bytes, and the links that decode."""
    header = ["delta history K", "resync", "keyframes / step"]
    header += ["requests / step", "request bytes / step", "MB / step", "decodable links"]
    return _keyframe_table(
        data,
        header,
        lambda res, k: [
            k["delta_history"],
            "yes" if k["resync"] else "no",
            _fmt(k["keyframes_per_step"]),
            _fmt(k["requests_per_step"]),
            _fmt(k["request_bytes_per_step"], 0),
            _fmt(res["lsi"]["mb_per_step"], 4),
            _fmt(k["decodable_share"], 2),
        ],
        key=lambda res: (
            res["range_m"],
            res["drop"],
            res["keyframes"]["delta_history"],
            res["keyframes"]["resync"],
        ),  # fmt: skip
    )


COMPARE_KEYS = ("success_rate", "collision_rate", "avg_return", "avg_ttc_closing", "bandwidth_mb")


def compare(name: str, note: str, out_dir: str, minutes: float | None, command: str | None) -> Path:
    """``results/NAME.json`` from a ``callwm compare`` directory: per run its setting,
    seed and scalar metrics, on the training road and on each road of ``eval.maps``;
    ``command`` is the compare's command line (default: ``callwm compare --preset P``)."""
    import yaml

    runs = []
    for run in sorted(Path(out_dir, "runs").iterdir()):
        metrics = run / "metrics.json"
        if not metrics.is_file():
            continue
        cfg = yaml.safe_load((run / "config.yaml").read_text())
        entry = {"run": run.name, "setting": cfg["setting"], "seed": cfg["seed"]}
        entry["vehicles"] = cfg["sim"]["vehicles"]
        entry["training"] = _fifths(run, cfg["train"]["steps"])
        summary = json.loads((run / "train_summary.json").read_text())
        entry["selected_step"] = summary.get("selected_step")
        for folder in [run, *sorted(run.glob("eval-*"))]:
            m = json.loads((folder / "metrics.json").read_text())
            scalars = {k: v for k, v in m.items() if isinstance(v, int | float) or v is None}
            entry.setdefault("roads", {})[m["map"]] = scalars
        runs.append(entry)
    if not runs:
        sys.exit(f"results: no evaluated runs under {out_dir}/runs")
    first = yaml.safe_load((Path(out_dir) / "config.yaml").read_text())
    meta = {"preset": first["preset"], "seeds": first["seeds"], "steps": first["train"]["steps"]}
    meta |= {"map": first["sim"]["map"], "eval_maps": first["eval"]["maps"]}
    meta |= {"horizons": first["eval"]["horizons"], "wall_minutes": minutes}
    load = os.getloadavg()[0]
    command = command or f"callwm compare --preset {meta['preset']}"
    return _write(name, note, [{"command": command, "meta": meta, "runs": runs}], [load, load])


def _fifths(run: Path, steps: int) -> dict[str, dict[str, float | None]]:
    """The training episodes' success rate and return, averaged over the curve points of
    the first and of the last fifth of ``steps``: whether a run's learning curve rose."""
    from callwm.report.experiment import read_curves

    points = read_curves(run)
    out = {}
    for part, keep in (("first", lambda t: t <= steps / 5), ("last", lambda t: t > steps * 0.8)):
        chosen = [p for p in points if keep(p["step"])]
        out[part] = {
            key: (statistics.fmean(v) if (v := [p[k] for p in chosen if k in p]) else None)
            for key, k in (("success_rate", "train/success_rate"), ("return", "train/return"))
        }
    return out


def _per_setting(data: dict) -> tuple[dict, dict[str, list[dict]]]:
    """The compare's meta and, per setting in run order, its runs."""
    from callwm.settings import SETTINGS

    res = data["runs"][0]
    settings: dict[str, list[dict]] = {}
    order = list(SETTINGS)
    for r in sorted(res["runs"], key=lambda r: (order.index(r["setting"]), r["seed"])):
        settings.setdefault(r["setting"], []).append(r)
    return res["meta"], settings


def _compare(data: dict) -> str:
    """Per setting, mean ± std over seeds on the training road, and the paper's numbers."""
    from callwm.report.paper import paper_cell
    from callwm.tables import mean_std

    meta, settings = _per_setting(data)
    acc = [f"latent_accuracy@{h}" for h in meta["horizons"]]
    iou = [f"iou@{h}" for h in (meta["horizons"][0], meta["horizons"][-1])]
    header = ["setting", "success %", "collision %", "return", "TTC closing in (s)"]
    header += ["MB / 0.1 s", *[f"latent acc. @{h} %" for h in meta["horizons"]]]
    header += [f"IoU @{k.split('@')[1]}" for k in iou]
    header += ["paper: success / MB / " + " / ".join(f"@{h}" for h in meta["horizons"])]
    digits = {"bandwidth_mb": 4, "collision_rate": 2, "avg_ttc_closing": 2}
    rows = []
    for s, runs in settings.items():
        ms = [r["roads"][meta["map"]] for r in runs]
        rows.append(
            [s]
            + [mean_std([m.get(k) for m in ms], digits.get(k, 1)) for k in (*COMPARE_KEYS, *acc)]
            + [mean_std([m.get(k) for m in ms], 3) for k in iou]
            + [paper_cell(s, ("success_rate", "bandwidth_mb", *acc))]
        )
    return _table(header, rows) + _source(data)


def _rise(data: dict) -> str:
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
                    f"{_fmt(t['first'][k], 1)} / {_fmt(t['last'][k], 1)}"
                    for k in ("success_rate", "return")
                ]
                + [r["selected_step"] if r["selected_step"] is not None else "-"]
                + [_fmt(r["roads"][meta["map"]]["success_rate"], 1)]
            )
    return _table(header, rows) + _source(data)


def _roads(data: dict) -> str:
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
    return _table(header, rows) + _source(data)


TABLES: dict[str, Callable[[dict], str]] = {
    "compare": _compare,
    "keyframes": _keyframes,
    "keyframe_history": _keyframe_history,
    "keyframe_resync": _keyframe_resync,
    "roads": _roads,
    "rise": _rise,
    "sim": _sim,
    "bev": _bev,
    "comm": _comm,
    "receiver": _receiver,
    "model": _model,
    "params": _params,
    "train": _train,
    "learn": _learn,
    "route_reward": _route_reward,
    "policy_misses": _policy_misses,
}


def _fmt(x, digits: int | None = None) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        if digits is not None:
            return f"{x:.{digits}f}"
        return f"{x:,.0f}" if abs(x) >= 100 else f"{x:.3g}"
    return f"{x:,}" if isinstance(x, int) else str(x)


def render(text: str) -> str:
    def one(m: re.Match) -> str:
        data = json.loads((RESULTS / f"{m.group(2)}.json").read_text())
        return m.group(1) + TABLES[m.group(3)](data) + m.group(5)

    return BLOCK.sub(one, text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="action", required=True)
    rec = sub.add_parser("record", help="run bench commands and write results/NAME.json")
    rec.add_argument("name")
    rec.add_argument("--note", required=True, help="how the machine was used meanwhile")
    new = sub.add_parser("add", help="file bench learn's learn.json files as results/NAME.json")
    new.add_argument("name")
    new.add_argument("--note", required=True, help="how the machine was used meanwhile")
    new.add_argument("files", nargs="+", help="[LABEL=]RUN_DIR/learn.json files")
    cmp = sub.add_parser("compare", help="file a callwm compare directory as results/NAME.json")
    cmp.add_argument("name")
    cmp.add_argument("--note", required=True, help="how the machine was used meanwhile")
    cmp.add_argument("--minutes", type=float, help="the compare's wall time")
    cmp.add_argument("--command", help="its command line (default: callwm compare --preset P)")
    cmp.add_argument("dir", help="the compare's --out directory")
    ren = sub.add_parser("render", help="rewrite the results tables in README.md and docs/")
    ren.add_argument("--check", action="store_true", help="only report tables that differ")
    argv = sys.argv[1:] if argv is None else argv
    cut = argv.index("--") if "--" in argv else len(argv)
    args = parser.parse_args(argv[:cut])
    if args.action == "record":
        commands, cur = [], []
        for word in [*argv[cut:], "--"]:
            if word != "--":
                cur.append(word)
            elif cur:
                commands.append(cur)
                cur = []
        if not commands:
            parser.error("record needs commands after --, e.g. -- callwm bench sim --json")
        print(record(args.name, args.note, commands))
        return 0
    if args.action == "add":
        print(add(args.name, args.note, args.files))
        return 0
    if args.action == "compare":
        print(compare(args.name, args.note, args.dir, args.minutes, args.command))
        return 0
    stale = []
    for path in [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]:
        text = path.read_text()
        new = render(text)
        if new != text:
            stale.append(path.relative_to(ROOT))
            if not args.check:
                path.write_text(new)
    for path in stale:
        print(f"{'stale' if args.check else 'rendered'}: {path}")
    return 1 if stale and args.check else 0


if __name__ == "__main__":
    sys.exit(main())
