"""A SUMO ``.net.xml`` read into plain Python/numpy: lanes, their links, road geometry.

Only lanes that passenger cars may use are kept. Shapes are 2-D (an OpenDRIVE import's z
is dropped: the BEV and the dynamics are planar). SUMO lane positions are measured in the
lane's ``length`` attribute, which can differ from the drawn shape's length; ``Lane.scale``
converts.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from callwm.errors import UserError
from callwm.sim import polyline
from callwm.sim.world_state import RoadGeometry


@dataclass(frozen=True)
class Lane:
    id: str
    edge: str
    index: int  # 0 = rightmost
    internal: bool  # inside a junction
    length: float  # SUMO's length (lane positions use it)
    width: float
    shape: np.ndarray  # (P, 2) centre line in the driving direction

    @cached_property
    def shape_length(self) -> float:
        return float(polyline.arc_length(self.shape)[-1])

    @property
    def scale(self) -> float:
        """Shape metres per SUMO lane-position metre."""
        return self.shape_length / max(self.length, 1e-9)


@dataclass
class Network:
    name: str
    path: Path
    lanes: dict[str, Lane]
    edges: dict[str, list[str]]  # normal edge -> its lane ids by index
    links: dict[str, list[str]] = field(default_factory=dict)  # lane -> next lanes (via first)

    def neighbour(self, lane_id: str, side: int) -> str | None:
        """The car lane right beside ``lane_id`` on the same edge: side +1 left, -1 right
        (None where the lane beside it is not a car lane, or there is none)."""
        lane = self.lanes[lane_id]
        if lane.internal:
            return None
        beside = lane.index + side  # SUMO's index; the edge keeps only its car lanes
        return next((i for i in self.edges[lane.edge] if self.lanes[i].index == beside), None)

    def next_lanes(self, lane_id: str, edge: str | None = None) -> list[str]:
        """Lanes that ``lane_id`` continues into (the junction-internal lane first, if any).

        With ``edge``, only links that lead onto that edge.
        """
        out = self.links.get(lane_id, [])
        if edge is None:
            return out
        return [n for n in out if self._leads_to(n, edge)]

    def _leads_to(self, lane_id: str, edge: str) -> bool:
        lane = self.lanes[lane_id]
        if not lane.internal:
            return lane.edge == edge
        return any(self._leads_to(n, edge) for n in self.links.get(lane_id, []))

    def geometry(self) -> RoadGeometry:
        """Lane outlines, centre lines and markings in the world frame."""
        ids = list(self.lanes)
        centres = tuple(self.lanes[i].shape for i in ids)
        widths = np.array([self.lanes[i].width for i in ids])
        polygons = tuple(
            np.concatenate([polyline.offset(c, w / 2), polyline.offset(c, -w / 2)[::-1]])
            for c, w in zip(centres, widths, strict=True)
        )
        markings, dashed = [], []
        for lane_ids in self.edges.values():
            first = self.lanes[lane_ids[0]]
            markings.append(polyline.offset(first.shape, -first.width / 2))
            dashed.append(False)
            for k, lid in enumerate(lane_ids):
                lane = self.lanes[lid]
                markings.append(polyline.offset(lane.shape, lane.width / 2))
                dashed.append(k < len(lane_ids) - 1)  # the leftmost boundary stays solid
        allpts = np.concatenate(polygons)
        lo, hi = allpts.min(axis=0), allpts.max(axis=0)
        return RoadGeometry(
            name=self.name,
            lane_polygons=polygons,
            lane_centerlines=centres,
            lane_widths=widths,
            markings=tuple(markings),
            bounds=(float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])),
            dashed=tuple(dashed),
        )


def _allows_cars(el: ET.Element) -> bool:
    allow, disallow = el.get("allow"), el.get("disallow")
    if allow is not None:
        return "passenger" in allow.split() or "all" in allow.split()
    if disallow is not None:
        return "passenger" not in disallow.split() and "all" not in disallow.split()
    return True


def _shape(text: str) -> np.ndarray:
    pts = [tuple(float(v) for v in p.split(",")[:2]) for p in text.split()]
    return np.array(pts, dtype=np.float64)


def read_network(path: str | Path, name: str | None = None) -> Network:
    """Parse a SUMO network file (normal and junction-internal lanes, connections)."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise UserError(f"cannot read SUMO network '{path}': {exc}") from None
    lanes: dict[str, Lane] = {}
    edges: dict[str, list[str]] = {}
    for edge in root.iter("edge"):
        func = edge.get("function", "normal")
        if func not in ("normal", "internal"):
            continue
        kept = []
        for el in edge.iter("lane"):
            if not _allows_cars(el):
                continue
            shape = _shape(el.get("shape", ""))
            if shape.shape[0] < 2 or polyline.arc_length(shape)[-1] < 1e-3:
                continue
            lane = Lane(
                id=el.get("id"),
                edge=edge.get("id"),
                index=int(el.get("index")),
                internal=func == "internal",
                length=float(el.get("length")),
                width=float(el.get("width", 3.2)),
                shape=shape,
            )
            lanes[lane.id] = lane
            kept.append(lane)
        if func == "normal" and kept:
            kept.sort(key=lambda ln: ln.index)
            edges[edge.get("id")] = [ln.id for ln in kept]
    links: dict[str, list[str]] = {}
    for c in root.iter("connection"):
        src = f"{c.get('from')}_{c.get('fromLane')}"
        via = c.get("via")
        dst = via if via else f"{c.get('to')}_{c.get('toLane')}"
        if src in lanes and dst in lanes and dst not in links.setdefault(src, []):
            links[src].append(dst)
    if not edges:
        raise UserError(f"SUMO network '{path}' has no lanes that cars may drive on")
    return Network(
        name=name or path.name.split(".")[0], path=path, lanes=lanes, edges=edges, links=links
    )
