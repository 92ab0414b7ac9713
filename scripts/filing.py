"""Reading and filing results: ``results/NAME.json`` with the date, the machine, a note and
every run, from commands run here, from ``callwm bench learn``'s ``learn.json`` files or
from a ``callwm compare`` directory. Paths are filed relative (``runs/S20``), never as
the absolute paths of the machine that measured them."""

from __future__ import annotations

import datetime as dt
import json
import os
import platform
import re
import shlex
import statistics
import subprocess
import sys
from pathlib import Path

from callwm.layout import ExperimentDir, RunDir

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
ABSOLUTE = re.compile(r"(?<![\w.~:/\\-])/[\w.+-]+/[\w.+/-]*")


def read(name: str) -> dict:
    """``results/NAME.json``."""
    return json.loads((RESULTS / f"{name}.json").read_text())


def relative(text: str, cwd: Path | None = None) -> str:
    """``text`` with each absolute path made relative: to ``cwd`` (the working directory)
    when it lies under it, else its last two parts (``runs/S20`` of ``/any/where/runs/S20``)."""
    cwd = (cwd or Path.cwd()).resolve()

    def one(m: re.Match) -> str:
        path = Path(m.group(0))
        if path.is_relative_to(cwd):
            return str(path.relative_to(cwd)) or "."
        return str(Path(*path.parts[-2:]))

    return ABSOLUTE.sub(one, text)


def _relative_all(value):
    """``value`` (JSON: dicts, lists, strings) with every string's paths made relative."""
    if isinstance(value, str):
        return relative(value)
    if isinstance(value, list):
        return [_relative_all(v) for v in value]
    if isinstance(value, dict):
        return {k: _relative_all(v) for k, v in value.items()}
    return value


def machine() -> dict:
    from importlib.metadata import version

    import torch

    import callwm
    from callwm.host import cpu_name

    return {
        "cpu": cpu_name(),
        "cores": os.cpu_count(),
        "gpu": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
        "os": platform.platform(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "sumo": version("eclipse-sumo"),
        "callwm": callwm.__version__,
    }


def record(name: str, note: str, commands: list[list[str]]) -> Path:
    """Run each command under ``nice`` and file the JSON object each printed."""
    runs = []
    load_before = os.getloadavg()
    for cmd in commands:
        print("$", shlex.join(cmd), file=sys.stderr)
        out = subprocess.run(["nice", "-n", "10", *cmd], capture_output=True, text=True)
        if out.returncode != 0:
            sys.exit(f"results: {shlex.join(cmd)} failed: {out.stderr.strip()[-500:]}")
        runs.append({"command": shlex.join(cmd), "result": json.loads(out.stdout)})
    return write(name, note, runs, [load_before[0], os.getloadavg()[0]])


def add(name: str, note: str, files: list[str]) -> Path:
    """``results/NAME.json`` from ``learn.json`` files, each with the command that made it
    and, given as ``LABEL=PATH``, a label (what the code of that run differed in)."""
    runs = []
    for spec in files:
        label, _, file = spec.rpartition("=")
        result = json.loads(Path(file).read_text())
        runs.append({"command": result.pop("command"), "label": label, "result": result})
    load = os.getloadavg()[0]
    return write(name, note, runs, [load, load])


def write(name: str, note: str, runs: list[dict], load: list[float]) -> Path:
    data = {
        "name": name,
        "date": dt.datetime.now(dt.UTC).date().isoformat(),
        "machine": {**machine(), "load_avg_1min": load},
        "note": relative(note),
        "runs": _relative_all(runs),
    }
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps(data, indent=2) + "\n")
    return path


def compare(name: str, note: str, out_dir: str, minutes: float | None, command: str | None) -> Path:
    """``results/NAME.json`` from a ``callwm compare`` directory: per run its setting,
    seed and scalar metrics, on the training road and on each road of ``eval.maps``;
    ``command`` is the compare's command line (default: ``callwm compare --preset P``)."""
    import yaml

    experiment = ExperimentDir(out_dir)
    runs = []
    for path in sorted(experiment.runs.iterdir()):
        run = RunDir(path)
        if not run.metrics.is_file():
            continue
        cfg = yaml.safe_load(run.config.read_text())
        entry = {"run": path.name, "setting": cfg["setting"], "seed": cfg["seed"]}
        entry["vehicles"] = cfg["sim"]["vehicles"]
        entry["training"] = _fifths(path, cfg["train"]["steps"])
        summary = json.loads(run.summary.read_text())
        entry["selected_step"] = summary.get("selected_step")
        for evaluation in [run, *run.map_evals()]:
            m = json.loads(evaluation.metrics.read_text())
            scalars = {k: v for k, v in m.items() if isinstance(v, int | float) or v is None}
            if "per_episode" in m:  # the episodes the tables' intervals are drawn from
                scalars["per_episode"] = m["per_episode"]
            if m.get("bandwidth_by_kind"):  # hetero: latent and BEV messages
                scalars["bandwidth_by_kind"] = m["bandwidth_by_kind"]
            entry.setdefault("roads", {})[m["map"]] = scalars
        runs.append(entry)
    if not runs:
        sys.exit(f"results: no evaluated runs under {experiment.runs}")
    first = yaml.safe_load(experiment.config.read_text())
    meta = {"preset": first["preset"], "seeds": first["seeds"], "steps": first["train"]["steps"]}
    meta |= {"map": first["sim"]["map"], "eval_maps": first["eval"]["maps"]}
    meta |= {"horizons": first["eval"]["horizons"], "wall_minutes": minutes}
    load = os.getloadavg()[0]
    command = command or f"callwm compare --preset {meta['preset']}"
    return write(name, note, [{"command": command, "meta": meta, "runs": runs}], [load, load])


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
