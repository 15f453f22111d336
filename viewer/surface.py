"""What layers and paths are draped on: the overview grid, or with the level of detail the
full-resolution heights under it."""

from __future__ import annotations

from typing import Any

import numpy as np

from .measure import bilinear_heights
from .terrain import TerrainGrid

__all__ = ["DtmSurface"]


class DtmSurface:
    """The overview grid, but heights from the full-resolution DTM (bilinear), so layers and
    paths drawn on full-resolution tiles sit on them rather than on the coarser overview."""

    def __init__(self, grid: TerrainGrid, dtm: Any) -> None:
        self.grid, self.dtm = grid, dtm
        self.cell = tuple(float(r) for r in dtm.res)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.grid, name)

    def drape_z(self, x: np.ndarray, y: np.ndarray, offset: float = 0.0) -> np.ndarray:
        x, y = np.atleast_1d(np.asarray(x, float)), np.atleast_1d(np.asarray(y, float))
        if x.size == 0:
            return np.zeros(0)
        z = bilinear_heights(self.dtm, np.column_stack([x, y])) - self.grid.origin[2]
        coarse = self.grid.drape_z(x, y, 0.0)
        return np.where(np.isfinite(z), z, coarse) + offset
