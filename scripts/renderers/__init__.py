"""The docs' results tables. In ``README.md`` and ``docs/*.md`` a table lives between
``<!-- results NAME TABLE -->`` and ``<!-- /results -->``; ``render`` replaces what is
between them with ``TABLES[TABLE]`` applied to ``results/NAME.json``, or, for a summary
(``SUMMARIES``), with it applied to every file of a comma-separated ``NAME,NAME,...``."""

from __future__ import annotations

import re
from collections.abc import Callable

from scripts.filing import read
from scripts.renderers import (
    bench,
    compare,
    errors,
    flood,
    information,
    keyframes,
    learn,
    misses,
)

BLOCK = re.compile(r"(<!-- results (\S+) (\S+) -->\n)(.*?)(<!-- /results -->)", re.S)

TABLES: dict[str, Callable[[dict], str]] = {
    "compare": compare.compare,
    "hetero": compare.hetero,
    "keyframes": keyframes.keyframes,
    "keyframe_history": keyframes.keyframe_history,
    "keyframe_resync": keyframes.keyframe_resync,
    "roads": compare.roads,
    "rise": compare.rise,
    "sim": bench.sim,
    "bev": bench.bev,
    "comm": bench.comm,
    "comm_flood": flood.comm_flood,
    "receiver": bench.receiver,
    "model": bench.model,
    "model_phases": bench.model_phases,
    "params": bench.params,
    "train": bench.train,
    "learners": bench.learners,
    "group_actors": bench.group_actors,
    "learn": learn.learn,
    "route_reward": misses.route_reward,
    "policy_misses": misses.policy_misses,
    "range_errors": errors.range_errors,
}
SUMMARIES: dict[str, Callable[[list[dict]], str]] = {
    "budget": learn.budget,
    "information": information.information,
}


def names(match: re.Match) -> list[str]:
    """The results files a table's block renders from."""
    return match.group(2).split(",")


def render(text: str) -> str:
    """``text`` with every results block rendered from its files; a block naming a file or a
    kind there is not raises ``FileNotFoundError`` or ``ValueError``."""

    def one(m: re.Match) -> str:
        kind, files = m.group(3), [read(n) for n in names(m)]
        if kind in SUMMARIES:
            return m.group(1) + SUMMARIES[kind](files) + m.group(5)
        if kind not in TABLES:
            raise ValueError(f"no table kind {kind!r}; there are {', '.join(TABLES)}")
        if len(files) != 1:
            raise ValueError(f"a {kind} table renders one results file, not {len(files)}")
        return m.group(1) + TABLES[kind](files[0]) + m.group(5)

    return BLOCK.sub(one, text)
