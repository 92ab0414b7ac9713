"""Off-road test: is a point inside the drivable area (the union of all lane outlines,
junction-internal lanes included, i.e. what the BEV paints as drivable)?"""

from __future__ import annotations

import cv2
import numpy as np

from callwm.sim.world_state import RoadGeometry


class DrivableMask:
    def __init__(self, road: RoadGeometry, resolution: float = 0.2, margin: float = 5.0):
        self.res = resolution
        xmin, ymin, xmax, ymax = road.bounds
        self.origin = np.array([xmin - margin, ymin - margin])
        w = int(np.ceil((xmax - xmin + 2 * margin) / resolution)) + 1
        h = int(np.ceil((ymax - ymin + 2 * margin) / resolution)) + 1
        self.mask = np.zeros((h, w), np.uint8)  # row = y, column = x
        for p in road.lane_polygons:  # one call each: one call with all of them fills
            # overlapping lanes (junctions) by the even-odd rule, leaving holes
            cv2.fillPoly(self.mask, [np.round((p - self.origin) / resolution).astype(np.int32)], 1)
        # the raster inside a border of one undrivable cell, where every outside point lands
        self._padded = np.pad(self.mask, 1)
        self._last = np.array([w + 1, h + 1])

    def contains(self, pts: np.ndarray) -> np.ndarray:
        """(N, 2) world points -> (N,) bool, False outside the raster."""
        ij = np.floor((pts - self.origin) / self.res + 0.5).astype(np.int64)
        ij = np.minimum(np.maximum(ij + 1, 0), self._last)
        return self._padded[ij[:, 1], ij[:, 0]] > 0
