"""Built-in road networks, written as SUMO plain XML (nodes and edges) for ``netconvert``.

Each generator returns a ``PlainNet``: the XML texts plus where the agents' task section
lies; ``callwm.registry.MAP_GENERATORS`` holds each under its map name.
``maps.py`` hashes the texts, runs netconvert and caches the result.
"""

from __future__ import annotations

from dataclasses import dataclass

LANE_WIDTH = 3.5  # m, as in CARLA's Town04 highway
SPEED = 13.89  # m/s (50 km/h) speed limit of the built-in roads


@dataclass(frozen=True)
class Section:
    """The agents' task section begins on ``edge`` at ``start`` m along its lanes."""

    edge: str
    start: float


@dataclass(frozen=True)
class PlainNet:
    nodes: str  # <nodes> XML
    edges: str  # <edges> XML
    section: Section | None  # None: agents start anywhere on the network


def _xml(tag: str, rows: list[str]) -> str:
    body = "\n".join(f"    {r}" for r in rows)
    return f'<?xml version="1.0" encoding="UTF-8"?>\n<{tag}>\n{body}\n</{tag}>\n'


def _node(nid: str, x: float, y: float, kind: str = "priority") -> str:
    return f'<node id="{nid}" x="{x:.2f}" y="{y:.2f}" type="{kind}"/>'


def _edge(eid: str, a: str, b: str, lanes: int) -> str:
    return (
        f'<edge id="{eid}" from="{a}" to="{b}" numLanes="{lanes}" '
        f'speed="{SPEED}" width="{LANE_WIDTH}"/>'
    )


def four_lane(length: float = 1500.0) -> PlainNet:
    """A straight one-way 4-lane highway; the task section sits in its middle."""
    nodes = [_node("start", 0.0, 0.0), _node("end", length, 0.0)]
    edges = [_edge("main", "start", "end", 4)]
    section = Section(edge="main", start=length / 2 - 75.0)
    return PlainNet(_xml("nodes", nodes), _xml("edges", edges), section)


def two_lane(length: float = 600.0) -> PlainNet:
    """A straight two-way road, one lane each way."""
    nodes = [_node("west", 0.0, 0.0), _node("east", length, 0.0)]
    edges = [_edge("eastbound", "west", "east", 1), _edge("westbound", "east", "west", 1)]
    section = Section(edge="eastbound", start=length / 2 - 75.0)
    return PlainNet(_xml("nodes", nodes), _xml("edges", edges), section)


def crossroad(arm: float = 250.0) -> PlainNet:
    """A signalised 4-way junction, two lanes each way on every arm."""
    ends = {"n": (0.0, arm), "e": (arm, 0.0), "s": (0.0, -arm), "w": (-arm, 0.0)}
    nodes = [_node("c", 0.0, 0.0, "traffic_light")]
    nodes += [_node(k, x, y) for k, (x, y) in ends.items()]
    edges = []
    for k in ends:
        edges.append(_edge(f"{k}_in", k, "c", 2))
        edges.append(_edge(f"{k}_out", "c", k, 2))
    return PlainNet(_xml("nodes", nodes), _xml("edges", edges), None)
