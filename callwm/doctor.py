"""``callwm doctor``: check that every real component is installed and usable."""

from __future__ import annotations

import subprocess
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from rich.console import Console
from rich.table import Table

from callwm.errors import UserError


@dataclass
class Check:
    name: str
    ok: bool
    detail: str


def _torch() -> str:
    import torch

    if torch.cuda.is_available():
        device = f"cuda ({torch.cuda.get_device_name(0)})"
    else:
        device = "cpu"
    return f"torch {torch.__version__}, device {device}, {torch.get_num_threads()} threads"


def _libsumo() -> str:
    import libsumo

    return f"libsumo {libsumo.getVersion()[1]}"


def _netconvert() -> str:
    from callwm.sim.sumo_tools import sumo_binary

    exe = sumo_binary("netconvert")
    proc = subprocess.run([str(exe), "--version"], capture_output=True, text=True, timeout=60)
    if proc.returncode != 0:
        raise RuntimeError(f"{exe} --version exited {proc.returncode}")
    first = proc.stdout.strip().splitlines()[0] if proc.stdout.strip() else "?"
    return f"{first} ({exe})"


def _run_dir(run_root: str) -> Callable[[], str]:
    def check() -> str:
        root = Path(run_root)
        root.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=root, prefix=".doctor-") as f:
            f.write(b"ok")
        return f"{root.resolve()} is writable"

    return check


def run_checks(run_root: str = "runs") -> list[Check]:
    checks: list[tuple[str, Callable[[], str]]] = [
        ("torch", _torch),
        ("libsumo", _libsumo),
        ("netconvert", _netconvert),
        ("run directory", _run_dir(run_root)),
    ]
    results = []
    for name, fn in checks:
        try:
            results.append(Check(name, True, fn()))
        except (ImportError, OSError, RuntimeError, UserError, subprocess.SubprocessError) as exc:
            results.append(Check(name, False, f"{type(exc).__name__}: {exc}"))
    return results


def doctor(run_root: str = "runs") -> int:
    results = run_checks(run_root)
    table = Table(title="callwm doctor")
    table.add_column("check")
    table.add_column("status")
    table.add_column("detail", overflow="fold")
    for r in results:
        table.add_row(r.name, "[green]ok[/green]" if r.ok else "[red]FAIL[/red]", r.detail)
    Console().print(table)
    return 0 if all(r.ok for r in results) else 1
