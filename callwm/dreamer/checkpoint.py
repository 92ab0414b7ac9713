"""Checkpoint files: one atomic write, a format tag and version, clear load errors."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import torch

from callwm.errors import UserError
from callwm.io import atomic_write_bytes

FORMAT = "callwm-dreamer"
VERSION = 1


def save(path: str | Path, payload: dict[str, Any]) -> Path:
    buf = io.BytesIO()
    torch.save({"format": FORMAT, "version": VERSION, **payload}, buf)
    return atomic_write_bytes(path, buf.getvalue())


def load(path: str | Path, arch: dict[str, Any]) -> dict[str, Any]:
    """Read a checkpoint and check it was written for the architecture ``arch``."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"checkpoint '{path}' not found")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a damaged zip or pickle
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UserError(f"checkpoint '{path}' is corrupt or unreadable ({first})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise UserError(f"'{path}' is not a callwm world-model checkpoint")
    if data.get("version") != VERSION:
        raise UserError(
            f"checkpoint '{path}' has format version {data.get('version')}; "
            f"this callwm reads version {VERSION}"
        )
    if data.get("arch") != arch:
        diff = {k: (data.get("arch", {}).get(k), v) for k, v in arch.items()}
        diff = {k: v for k, v in diff.items() if v[0] != v[1]}
        names = ", ".join(f"{k}: file {a!r} vs config {b!r}" for k, (a, b) in diff.items())
        raise UserError(f"checkpoint '{path}' was written for another model ({names})")
    return data
