"""Rock abundance: the percentage of the ground covered by rocks, as a gisslip raster layer."""

from __future__ import annotations

from gisslip.layer import Style
from gisslip.layer_raster import RasterLayer

__all__ = ["RockAbundance"]


class RockAbundance(RasterLayer):
    """A rock-abundance map: percent of the ground covered by rocks, one float band.

    ``plugin``, the registry name, is set from the entry point (``rock_abundance``).
    """

    description = "Rock abundance (% of the ground)"
    units = "%"
    valid_range = (0.0, 100.0)  # validate() refuses a file with values outside it
    dtype_kinds = "f"
    # Sniffing: a raster gisslip wrote names its plugin in a tag; an untagged file is
    # claimed by its name.
    name_patterns = ("rock_abundance", "rocks_pct")
    default_style = Style(label="Rock abundance (%)", colormap="magma", vmin=0.0, vmax=40.0)
