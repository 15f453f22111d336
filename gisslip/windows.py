"""Raster windows: the one place that turns map bounds into a pixel window."""

from __future__ import annotations

import math

from rasterio.windows import Window, from_bounds

__all__ = ["window_for_bounds"]


def window_for_bounds(transform, width: int, height: int, bounds: tuple[float, float, float, float],
                      pad: int = 0) -> Window | None:
    """The whole-pixel window covering ``bounds`` (xmin, ymin, xmax, ymax), clipped to the raster.

    ``pad`` extra pixels are added on each side (the halo a kernel needs). Returns None
    when the bounds miss the raster.

    Examples
    --------
    >>> from rasterio.transform import from_origin
    >>> window_for_bounds(from_origin(0, 100, 1, 1), 100, 100, (10.5, 20.2, 12.1, 30.0))
    Window(col_off=10, row_off=70, width=3, height=10)
    """
    raw = from_bounds(*bounds, transform=transform)
    col0 = max(math.floor(raw.col_off) - pad, 0)
    row0 = max(math.floor(raw.row_off) - pad, 0)
    col1 = min(math.ceil(raw.col_off + raw.width) + pad, width)
    row1 = min(math.ceil(raw.row_off + raw.height) + pad, height)
    if col1 <= col0 or row1 <= row0:
        return None
    return Window(col0, row0, col1 - col0, row1 - row0)
