"""One logging setup for every part of callwm.

Modules log through ``get_logger(__name__)``; the CLI calls ``setup_logging`` once with
the verbosity from ``-v``/``--quiet``. Messages go to stderr so that stdout stays clean
for JSON output (``callwm bench ... --json``).
"""

from __future__ import annotations

import logging
import sys

from rich.console import Console
from rich.logging import RichHandler

_ROOT = "callwm"


def setup_logging(verbosity: int = 0) -> None:
    """verbosity: -1 quiet (warnings only), 0 info, 1+ debug."""
    level = logging.WARNING if verbosity < 0 else logging.INFO if verbosity == 0 else logging.DEBUG
    root = logging.getLogger(_ROOT)
    root.handlers.clear()
    handler = RichHandler(
        console=Console(file=sys.stderr),
        show_path=verbosity > 0,
        show_time=verbosity > 0,
        markup=False,
        rich_tracebacks=False,
    )
    handler.setFormatter(logging.Formatter("%(message)s"))
    root.addHandler(handler)
    root.setLevel(level)
    root.propagate = False


def get_logger(name: str) -> logging.Logger:
    """A logger under the ``callwm`` tree (pass ``__name__``)."""
    if name == _ROOT or name.startswith(_ROOT + "."):
        return logging.getLogger(name)
    return logging.getLogger(f"{_ROOT}.{name}")
