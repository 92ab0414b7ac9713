"""Locate SUMO's command-line tools through the installed ``sumo`` (eclipse-sumo) package."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from callwm.errors import UserError


def sumo_home() -> Path:
    """SUMO_HOME of the eclipse-sumo package (never a hard-coded path)."""
    try:
        import sumo
    except ImportError:
        raise UserError(
            "the 'eclipse-sumo' package is not installed; run: pip install eclipse-sumo"
        ) from None
    return Path(sumo.SUMO_HOME)


def sumo_binary(name: str) -> Path:
    """Path of a SUMO tool such as ``netconvert`` or ``sumo``."""
    home = sumo_home()
    for candidate in (home / "bin" / name, home / "bin" / f"{name}.exe"):
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    found = shutil.which(name)
    if found:
        return Path(found)
    raise UserError(f"SUMO tool '{name}' not found under {home / 'bin'}; reinstall eclipse-sumo")
