"""What every table shares: Markdown rows, number formats, and the line under a table
that names the date, the machine, the note and the results file."""

from __future__ import annotations


def table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def source(data: dict) -> str:
    m = data["machine"]
    load = "-".join(f"{x:.1f}" for x in m["load_avg_1min"])
    return (
        f"\n{data['date']}, {m['cpu']} ({m['cores']} cores, load average {load}), "
        f"torch {m['torch']}, SUMO {m['sumo']}. {data['note']} "
        f"Source: `results/{data['name']}.json`.\n"
    )


def fmt(x, digits: int | None = None) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        if digits is not None:
            return f"{x:.{digits}f}"
        return f"{x:,.0f}" if abs(x) >= 100 else f"{x:.3g}"
    return f"{x:,}" if isinstance(x, int) else str(x)
