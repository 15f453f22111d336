"""The terrain's vertex colours (a part of the viewer): the current session's drape over its base,
times the relief shade, for the single mesh or one tile of the level of detail.

Colours: a drape's values become sRGB colours through its style (:meth:`Style.colorize`);
:class:`~gisslip.viewer.colours.TerrainPalette` then blends, linearises and shades them.
Given the viewer's state only; it draws nothing.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np

from .colours import is_ramp, shaded_colours
from .drape import GREY_BASE, NO_DATA_RGB, NONE_DRAPE, Drape

if TYPE_CHECKING:
    from .colours import TerrainPalette
    from .terrain import TerrainGrid
    from .tile_cache import TileData

__all__ = ["TerrainColouring"]


class ColouringState(Protocol):
    """What the colouring reads of the viewer's state."""

    base_key: str
    drape_key: str
    drape_opacity: float
    drapes: dict[str, Drape]
    palette: TerrainPalette
    shade: np.ndarray
    shading: bool

    @property
    def grid(self) -> TerrainGrid: ...


class TerrainColouring:
    """(N, 4) linear RGBA colours of the terrain's vertices in the current session's drape."""

    def __init__(self, state: ColouringState) -> None:
        self.state = state

    def terrain_colors(self, tile: TileData | None = None) -> np.ndarray:
        """(N, 4) uint16 *linear* RGBA vertex colours: drape over base, times relief shading.

        The drape's sRGB colours come from its style (:meth:`Style.colorize`). A ramp drape
        shown alone is one table look-up per vertex (:class:`~gisslip.viewer.colours.TerrainPalette`),
        so a new slip limit costs one P(exceed) pass and that look-up; otherwise blending,
        linearisation (a lookup table) and shading are integer passes. ``tile``: that tile's
        vertices (its own drape samples, the whole terrain's styles).
        """
        st = self.state
        drapes, shade = (None, st.shade) if tile is None else (tile.drapes, tile.shade)
        n = st.grid.n_vertices if tile is None else tile.grid.n_vertices
        drape = self._drape_entry(st.drape_key, drapes) if st.drape_key != NONE_DRAPE else None
        if (drape is not None and drape.style is not None and is_ramp(drape.style) and st.base_key == GREY_BASE
                and st.drape_opacity >= 1.0):
            return st.palette.ramp(drape.values(), drape.style, drape.valid_range, shade if st.shading else None)
        base = self._drape_entry(st.base_key, drapes) if st.base_key != GREY_BASE else None
        rgb = np.empty((n, 3), np.uint8)
        rgb[:] = NO_DATA_RGB
        if base is not None:
            base_rgba = base.rgba()
            ok = base_rgba[:, 3] > 0
            rgb[ok] = base_rgba[ok, :3]
        if drape is not None:
            rgb = _over(rgb, drape.rgba(), st.drape_opacity)
        return shaded_colours(rgb, shade if st.shading else None)

    def _drape_entry(self, key: str, drapes: dict[str, Drape] | None) -> Drape | None:
        """The drape ``key`` of the terrain, or of a tile (``drapes``) with the whole terrain's style."""
        whole = self.state.drapes
        d = (whole if drapes is None else drapes).get(key)
        if d is not None and drapes is not None and key in whole:  # a tile's: the terrain's colours
            d.style, d.valid_range = whole[key].style, whole[key].valid_range
        return d


def _over(rgb: np.ndarray, drape: np.ndarray, opacity: float) -> np.ndarray:
    """sRGB ``rgb`` with the (N, 4) ``drape`` laid over it at ``opacity`` (its alpha too)."""
    alpha = drape[:, 3]
    if opacity >= 1.0 and np.all((alpha == 0) | (alpha == 255)):
        ok = alpha == 255
        if ok.all():
            return drape[:, :3]
        rgb[ok] = drape[ok, :3]
        return rgb
    a = alpha[:, None].astype(np.float32) * (opacity / 255.0)
    return np.clip(rgb * (1.0 - a) + drape[:, :3] * a, 0, 255).astype(np.uint8)
