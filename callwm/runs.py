"""Run directories: every run keeps its resolved config, versions and metrics."""

from __future__ import annotations

import platform
import subprocess
import time
from pathlib import Path
from typing import Any

from callwm import __version__
from callwm.config import Config, to_dict
from callwm.errors import UserError
from callwm.host import describe
from callwm.io import atomic_write_json, atomic_write_yaml
from callwm.layout import RunDir


def versions() -> dict[str, Any]:
    """Versions of callwm and of the components a result depends on."""
    out: dict[str, Any] = {"callwm": __version__, "python": platform.python_version()}
    for module in ("torch", "numpy", "sumolib"):
        try:
            out[module] = __import__(module).__version__
        except Exception:  # an optional part that is missing is recorded as absent
            out[module] = None
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            cwd=Path(__file__).resolve().parent,
        )
        out["git_commit"] = commit.stdout.strip() or None
    except (OSError, subprocess.TimeoutExpired):
        out["git_commit"] = None
    return out


def create_run_dir(
    cfg: Config, kind: str, out: str | Path | None = None, reuse: bool = False
) -> Path:
    """Make a fresh run directory and write its config and versions into it.

    ``out`` names the directory; by default it is ``<run_root>/<kind>-<preset>-<time>``.
    A directory that already holds a run is refused, unless ``reuse`` (an experiment
    that goes on with its unfinished runs).
    """
    if out is None:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        base = Path(cfg.run_root) / f"{kind}-{cfg.preset}-{stamp}"
        path, n = base, 1
        while path.exists():
            n += 1
            path = base.with_name(f"{base.name}-{n}")
    else:
        path = Path(out)
        if not reuse:
            refuse_existing_run(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create run directory '{path}': {exc.strerror}") from None
    save_run_config(path, cfg)
    host = describe(cfg.model.precision, _device_type(cfg.model.device))
    atomic_write_json(RunDir(path).versions, {**versions(), "host": host})
    return path


def _device_type(device: str) -> str:
    """'cuda' or 'cpu' for ``model.device`` ('auto': CUDA where torch sees it)."""
    if device == "auto":
        import torch

        return "cuda" if torch.cuda.is_available() else "cpu"
    return device.split(":")[0]


def refuse_existing_run(out: str | Path | None) -> None:
    """A new run must not write into a directory that holds one already."""
    if out is not None and RunDir(out).config.is_file():
        raise UserError(
            f"'{out}' already holds a run; continue it with --resume {out}, "
            f"or give --out a new directory"
        )


def save_run_config(path: Path, cfg: Config) -> None:
    atomic_write_yaml(RunDir(path).config, to_dict(cfg))
