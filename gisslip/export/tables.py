"""What an export writes: table names, the plan of tables, the result, constants the parts share."""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, cast

from gisslip.errors import InputError
from gisslip.layer import Layer, LayerKind, Style
from gisslip.layer_raster import RasterLayer

#: Name of the run GeoPackage inside a run folder (``gisslip export RUN_DIR`` without ``-o``).
DEFAULT_GPKG_NAME = "gisslip_run.gpkg"
#: The table QGIS reads default styles from.
LAYER_STYLES_TABLE = "layer_styles"
#: Per-site summary of the drives / training table.
SITES_TABLE = "sites"
#: The slip-model training table, when the run recorded one.
TRAINING_TABLE = "training_table"
#: ``md_standard_uri`` of the run record and of the per-table records in ``gpkg_metadata``.
RUN_METADATA_URI = "urn:gisslip:metadata:run:1"
TABLE_METADATA_URI = "urn:gisslip:metadata:table:1"
#: Tile size of the gridded coverages, pixels.
TILE_SIZE = 256
#: DEFLATE level of the 16-bit PNG tiles of integer coverages (class and flag maps compress
#: well at any level; 1 is several times faster than GDAL's default 6).
PNG_ZLEVEL = 1
#: GDAL's block cache while the export reads its rasters and builds overviews, bytes (GDAL's
#: default, 5% of the memory, held a 1.2 GB cache of decoded source blocks on a 24 GiB
#: machine; a strip needs a few tens of MB). Bytes, as rasterio hands it to GDALSetCacheMax64.
GDAL_CACHE_BYTES = 128 * 2**20
#: Rasters whose longer side exceeds this many cells get coverage overviews.
OVERVIEW_MIN_SIZE = 2048
#: QGIS version written into QML documents (the format is read by QGIS 3.x).
QGIS_VERSION = "3.22.16-Białowieża"
#: GeoPackage version written: 1.3 is read without a warning by GDAL 3.6 and QGIS 3.22 (1.4 is not).
GPKG_VERSION = "1.3"
GEOMETRY_COLUMN = "geom"
_RESERVED = ("gpkg_", "rtree_", "sqlite_")
N_CLASSES = 8
# Each coverage's tile ids start at its own multiple of 2^32: GDAL 3.6 takes a coverage's
# min/max from gpkg_2d_gridded_tile_ancillary rows matched by tpudt_id alone, not by
# tpudt_name, so with every tile table numbered from 1 gdalinfo reported the DTM's maximum
# as the TI raster's. Overview tiles GDAL adds later continue each table's own range.
TILE_ID_BLOCK = 1 << 32


@dataclasses.dataclass(frozen=True)
class ExportedTable:
    """One table of an exported GeoPackage.

    Attributes
    ----------
    name : str
        Table name in the GeoPackage.
    layer : str
        Source layer (or extra table) name.
    data_type : str
        ``gpkg_contents.data_type``: ``"features"``, ``"attributes"`` or ``"2d-gridded-coverage"``.
    band : int or None
        Raster band (1-based) of a coverage.
    rows : int
        Features or rows; for a coverage, raster rows x columns.
    """

    name: str
    layer: str
    data_type: str
    band: int | None = None
    rows: int = 0

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class ExportResult:
    """What an export wrote: the GeoPackage, its tables, side files and the time taken (s)."""

    path: Path
    tables: tuple[ExportedTable, ...]
    seconds: float
    files: tuple[Path, ...] = ()

    def table(self, name: str) -> ExportedTable:
        for t in self.tables:
            if t.name == name:
                return t
        raise KeyError(name)

    @property
    def names(self) -> list[str]:
        return [t.name for t in self.tables]


def slug(text: str) -> str:
    s = re.sub(r"[^a-z0-9]+", "_", str(text).lower()).strip("_")
    return s


def table_name(layer_name: str, band_description: str | None = None, band: int | None = None) -> str:
    """The GeoPackage table name of a layer, or of one band of a multi-band raster.

    Examples
    --------
    >>> table_name("Risk map", "Expected slip (%)")
    'risk_map_expected_slip'
    >>> table_name("slip_risk", "Flags bit-mask (1 DTM nodata, 2 slope out of range)")
    'slip_risk_flags_bit_mask'
    >>> table_name("risk", None, 3)
    'risk_band3'
    >>> table_name("3d")
    't_3d'
    """
    base = slug(layer_name) or "layer"
    if band is not None or band_description:
        # the description's head names the band; a parenthetical (units, flag bits) would only lengthen it
        suffix = slug(re.split(r"[(:;]", band_description or "")[0]) or f"band{band}"
        base = f"{base}_{suffix}"
    if base[0].isdigit() or base.startswith(_RESERVED) or base == LAYER_STYLES_TABLE:
        base = f"t_{base}"
    return base


@dataclasses.dataclass(frozen=True)
class Planned:
    name: str
    layer_name: str
    layer: Any  # a Layer, or a DataFrame / GeoDataFrame for extra tables
    band: int | None = None
    style: Style | None = None


def plan_tables(layers: Mapping[str, Layer], tables: Mapping[str, Any], names: Mapping[str, str]) -> list[Planned]:
    """The tables to write: one per vector or table layer, one per raster band, then the extra tables."""
    plan: list[Planned] = []
    for lname, layer in layers.items():
        base = names.get(lname)
        if layer.kind is LayerKind.RASTER:
            raster = cast(RasterLayer, layer)
            count = int(raster.count)
            # a band's short name (NAME tag) when it has one, else its description
            desc = [raster.band_name(b) or d for b, d in enumerate(raster.descriptions, 1)] + [None] * count
            for b in range(1, count + 1):
                if count == 1:
                    name = base or table_name(lname)
                else:
                    name = (f"{base}_{slug(desc[b - 1] or '') or f'band{b}'}" if base
                            else table_name(lname, desc[b - 1], b))
                plan.append(Planned(name, lname, layer, b, layer.style))
        else:
            plan.append(Planned(base or table_name(lname), lname, layer, None, layer.style))
    for tname, frame in tables.items():
        style = None
        if isinstance(frame, tuple):
            frame, style = frame
        plan.append(Planned(names.get(tname) or table_name(tname), tname, frame, None, style))
    seen: dict[str, str] = {}
    for p in plan:
        if p.name in seen:
            raise InputError(f"layers {seen[p.name]!r} and {p.layer_name!r} both map to table {p.name!r}; "
                             "rename one, or give table_names", source="export")
        seen[p.name] = p.layer_name
    return plan


def as_mapping(layers: Mapping[str, Layer] | Iterable[Layer]) -> dict[str, Layer]:
    return dict(layers) if isinstance(layers, Mapping) else {layer.name: layer for layer in layers}

