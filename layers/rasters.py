"""Raster layer plugins: HiRISE DTM and ortho image, THEMIS TI, terrain classes, slip risk."""

from __future__ import annotations

from gisslip.layer import Category, Style
from gisslip.layer_raster import RasterLayer

__all__ = ["HiRISEDTM", "HiRISEOrtho", "THEMISTI", "TerrainClasses", "SlipRisk", "TERRAIN_CLASSES", "SAND"]

#: Terrain classes, modelled on the six SPOC-G classes of the paper's Fig. 3.
TERRAIN_CLASSES = (
    Category(1, "sand", "#e8c15a"),
    Category(2, "smooth regolith", "#c98d5b"),
    Category(3, "rough regolith", "#9c6b4a"),
    Category(4, "small rocks", "#7f7f7f"),
    Category(5, "bedrock", "#5a4f66"),
    Category(6, "big rocks", "#2f2f2f"),
)
#: Class value of sand.
SAND = 1


class HiRISEDTM(RasterLayer):
    """A HiRISE-like digital terrain model: elevation in metres (GeoTIFF, or PDS3 .IMG via GDAL)."""

    description = "Digital terrain model (elevation, m)"
    units = "m"
    valid_range = (-9000.0, 22000.0)  # Mars: Hellas floor to Olympus Mons summit
    dtype_kinds = "f"
    name_patterns = ("dtm", "dteec", "dteed", "dem")
    default_style = Style(label="Elevation (m)", colormap="gist_earth")


class HiRISEOrtho(RasterLayer):
    """An orthorectified image on the DTM grid: 8-bit or reflectance, 1 or 3 bands.

    A HiRISE orthoimage as published (a JPEG 2000 file with its detached PDS3 label) stores
    DN with the label's scaling to I/F (``I/F = DN * SCALING_FACTOR + OFFSET``): ``read``
    gives the DN as stored (what the viewer draws and the exports write), ``read(scaled=True)``
    the I/F (:attr:`scaled_units` "I/F"); the scaling is the bands' GDAL scale and offset, so
    GDAL readers of the layer's file apply it too. ``CORE_NULL`` is nodata, and the bands are
    named by the label's ``FILTER_NAME`` (:mod:`gisslip.pds3`).
    """

    description = "Orthorectified image"
    units = "DN"
    valid_range = (0.0, 255.0)
    band_count = (1, 3)
    name_patterns = ("ortho", "esp_", "psp_", "irb", "red")
    default_style = Style(label="Ortho image", colormap="gray", vmin=0.0, vmax=255.0)

    def _adapt_to_file(self) -> None:
        scales, offsets = self.scales_offsets
        if any(s != 1.0 for s in scales) or any(o != 0.0 for o in offsets):
            self.scaled_units = "I/F"  # HiRISE's RDR and ortho scaling (the labels' note): reflectance factor


class THEMISTI(RasterLayer):
    """A thermal inertia raster (THEMIS from orbit, or one made from GTS fits)."""

    description = "Thermal inertia (J m-2 K-1 s-1/2)"
    units = "J m-2 K-1 s-1/2"
    valid_range = (5.0, 5000.0)
    dtype_kinds = "f"
    name_patterns = ("themis", "_ti", "ti_", "thermal_inertia")
    default_style = Style(label="Thermal inertia (J m-2 K-1 s-1/2)", colormap="viridis", vmin=15.0, vmax=800.0,
                          log=True)


class TerrainClasses(RasterLayer):
    """A terrain-class raster (integers; see :data:`TERRAIN_CLASSES`; 0 or nodata = unknown)."""

    description = "Terrain classes"
    units = "class"
    valid_range = (0.0, 255.0)
    dtype_kinds = "iu"
    name_patterns = ("class", "terrain")
    default_style = Style(label="Terrain class", categories=TERRAIN_CLASSES)

    def class_labels(self) -> dict[int, str]:
        return {c.value: c.label for c in self.style.categories}


class SlipRisk(RasterLayer):
    """A slip-risk map written by :mod:`gisslip.riskmap` (one band per output, described in the file)."""

    description = ("Slip risk (expected slip, std, P(exceed), expert, flags; with uncertainty the 5 and 95 % "
                   "quantiles and the spread source)")
    units = "%"
    valid_range = None
    dtype_kinds = "f"
    band_count = tuple(range(1, 64))
    name_patterns = ("risk",)
    default_style = Style(label="Expected slip (%)", colormap="inferno", vmin=0.0, vmax=100.0)
    #: Style of each band, by the head of its description (the band order is the writer's).
    BAND_STYLES = {
        "expected slip": default_style,
        "slip standard deviation": Style(label="Slip std (%)", colormap="viridis", vmin=0.0, vmax=40.0),
        "p(slip": Style(label="P(slip > limit)", colormap="RdYlGn_r", vmin=0.0, vmax=1.0),
        "most likely expert": Style(label="Most likely expert", categories=(
            Category(0, "expert 0 (low TI, loose)", "#d62728"), Category(1, "expert 1 (high TI, compact)", "#1f77b4"),
            Category(2, "expert 2", "#2ca02c"), Category(3, "expert 3", "#9467bd"))),
        "flags": Style(label="Flags (bit mask)", colormap="tab20", vmin=0.0, vmax=63.0),
        "5 % slip quantile": Style(label="Slip, 5 % quantile (%)", colormap="inferno", vmin=0.0, vmax=100.0),
        "95 % slip quantile": Style(label="Slip, 95 % quantile (%)", colormap="inferno", vmin=0.0, vmax=100.0),
        "dominant source of the spread": Style(label="What dominates the spread", categories=(
            Category(0, "intrinsic (the experts' own spread)", "#7f7f7f"), Category(1, "TI", "#ff7f0e"),
            Category(2, "slope (DTM precision)", "#2ca02c"), Category(3, "model parameters", "#9467bd"))),
        "signed slope": Style(label="Slope along heading (deg, uphill +)", colormap="coolwarm", vmin=-20.0, vmax=20.0),
        "heading": Style(label="Heading (deg from north)", colormap="twilight", vmin=0.0, vmax=360.0),
    }

    def band_style(self, band: int = 1) -> Style | None:
        """The style of one band (the colour range and units that band's values need).

        P(slip > limit) names the file's own limit (its ``GISSLIP_SETTINGS`` ``limit_pct``).
        """
        desc = (self.descriptions[band - 1] or "").lower() if band - 1 < len(self.descriptions) else ""
        for head, style in self.BAND_STYLES.items():
            if desc.startswith(head):
                limit = self.limit_pct
                if head == "p(slip" and limit is not None:
                    return style.replace(label=f"P(slip > {limit:g} %)")
                return style
        return None

    @property
    def limit_pct(self) -> float | None:
        """The slip limit of the P(slip > limit) band, percent (None when the file does not say)."""
        import json

        try:
            limit = json.loads(self._tags.get("GISSLIP_SETTINGS", "{}")).get("limit_pct")
        except ValueError:
            return None
        return float(limit) if isinstance(limit, (int, float)) else None
