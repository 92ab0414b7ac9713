"""Markdown tables for reports and metrics files."""

from __future__ import annotations

from collections.abc import Sequence


def _cell(value: object, digits: int) -> str:
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]], digits: int = 3) -> str:
    """A GitHub-flavoured Markdown table; floats printed with ``digits`` decimals."""
    lines = [
        "| " + " | ".join(header) + " |",
        "|" + "|".join("---" for _ in header) + "|",
    ]
    for row in rows:
        if len(row) != len(header):
            raise ValueError(f"row {row!r} has {len(row)} cells, header has {len(header)}")
        lines.append("| " + " | ".join(_cell(v, digits) for v in row) + " |")
    return "\n".join(lines) + "\n"


def mean_std(values: Sequence[float | None], digits: int = 3) -> str:
    """ "mean ± std" of the values that are not None (population std), the value alone
    when there is one, "-" when there is none."""
    kept = [float(v) for v in values if v is not None]
    if not kept:
        return "-"
    mean = sum(kept) / len(kept)
    if len(kept) == 1:
        return f"{mean:.{digits}f}"
    std = (sum((v - mean) ** 2 for v in kept) / len(kept)) ** 0.5
    return f"{mean:.{digits}f} ± {std:.{digits}f}"
