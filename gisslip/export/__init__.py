"""Export a run or a scene for GIS tools: one GeoPackage, GeoTIFF/COG rasters, GeoJSON for web maps.

The GeoPackage (:func:`export_run`, :func:`export_scene`, :func:`export_layers`) holds

* every vector layer as a feature table (geometry column ``geom``), every table layer
  (no geometry) as an attributes table, plus extra tables such as the ``sites`` summary;
* every raster band as its own tiled gridded coverage (the GeoPackage 2D gridded coverage
  extension; a coverage is single band, so a 5-band risk map is 5 tables): floating point
  bands as Float32 TIFF tiles, integer quantities (``uint8``/``uint16`` bands, and bands in
  integer units such as the risk map's expert index and flag bits) as 16-bit PNG tiles,
  nodata in ``gpkg_2d_gridded_coverage_ancillary.data_null``, each band's own units in its
  ``uom``, overviews as lower zoom levels for large rasters;
* the Mars CRS as WKT2 in ``gpkg_spatial_ref_sys.definition_12_063`` (the ``gpkg_crs_wkt``
  extension, ``CRS_WKT_EXTENSION=YES``) beside the WKT1 ``definition``; the IAU authority
  code may not survive, the definition does (compare with :func:`gisslip.crs.same_crs`);
* a default QGIS style per table in ``layer_styles`` (QML and SLD made from each layer's
  :class:`~gisslip.layer.Style`; continuous rasters stretched over the data's 2nd-98th
  percentiles, integer ones as labelled classes);
* a QGIS project (``qgis_projects``, see :mod:`gisslip.qgis_project`) with every layer
  styled in groups, for QGIS versions (before about 3.34) that ignore raster styles in
  ``layer_styles``;
* ids as integers in every table (joins match), and a run layer that keeps only some of
  the scene's features (the matched drives) completed with the others;
* run metadata (gisslip version, model parameters, inputs and their SHA-256) in
  ``gpkg_metadata`` / ``gpkg_metadata_reference`` (the GeoPackage metadata extension), as
  JSON: one ``geopackage``-scope record and one ``table``-scope record per table.

Table names are the layer names (as in ``scene.toml`` and ``run.json``) made SQL-safe
(lower case, ``[a-z0-9_]``); a raster of several bands gives ``<layer>_<band description>``
tables. See ``docs/export.md``.

Only the layer protocol is used (``kind``, ``style``, ``units``, ``band_style``,
``band_units``, ``valid_range``, ``crs``, ``read``/``data``, ``sample``, ``transform``,
``nodata``, ``descriptions``, and where a plugin has it ``id_column``): no layer kind is
special-cased. The file is a GeoPackage 1.3, which GDAL 3.6 and QGIS 3.22 read without a
warning.

Writes are atomic: each file is built in a hidden temporary beside its target, named
``.<target name>.<random>.<pid>.part<suffix>``, fsynced and renamed over the target. A
failure (or Ctrl-C / SIGTERM in the CLI) removes the temporary; a SIGKILL cannot, so every
export first removes the temporaries of its target left by processes that no longer run.
An earlier file is never touched until the rename.

The parts, one job each: :mod:`~gisslip.export.tables` (names, plan, result),
:mod:`~gisslip.export.vectors` (feature and attribute tables), :mod:`~gisslip.export.coverages`
and :mod:`~gisslip.export.tiles` (gridded coverages), :mod:`~gisslip.export.band_styles`,
:mod:`~gisslip.export.colours`, :mod:`~gisslip.export.qml` and :mod:`~gisslip.export.sld`
(styles), :mod:`~gisslip.export.metadata` (hashes, ``gpkg_metadata``, ``layer_styles``),
:mod:`~gisslip.export.project` (the QGIS project), :mod:`~gisslip.export.sites`,
:mod:`~gisslip.export.geopackage` (the file), :mod:`~gisslip.export.geotiff` and
:mod:`~gisslip.export.geojson` (side outputs), :mod:`~gisslip.export.runs` (a run folder).
"""

from gisslip._atomic import clean_stale_temporaries
from gisslip.export.coverages import INTEGER_UNITS, STRETCH_PERCENTILES
from gisslip.export.geojson import GEOJSON_CRS_URN, export_geojson
from gisslip.export.geopackage import export_layers, export_scene
from gisslip.export.geotiff import export_rasters
from gisslip.export.metadata import sha256_file
from gisslip.export.project import GROUP_BASE, GROUP_ROVER, GROUP_TABLES, GROUP_TI
from gisslip.export.qml import raster_qml, vector_qml
from gisslip.export.runs import IN_RUN_COLUMN, export_run
from gisslip.export.sites import SITES_STYLE, sites_summary
from gisslip.export.sld import raster_sld, vector_sld
from gisslip.export.tables import (
    DEFAULT_GPKG_NAME,
    GPKG_VERSION,
    LAYER_STYLES_TABLE,
    OVERVIEW_MIN_SIZE,
    PNG_ZLEVEL,
    QGIS_VERSION,
    RUN_METADATA_URI,
    SITES_TABLE,
    TABLE_METADATA_URI,
    TILE_SIZE,
    TRAINING_TABLE,
    ExportedTable,
    ExportResult,
    table_name,
)

__all__ = [
    "export_run",
    "export_scene",
    "export_layers",
    "export_rasters",
    "export_geojson",
    "sites_summary",
    "vector_qml",
    "raster_qml",
    "vector_sld",
    "raster_sld",
    "table_name",
    "clean_stale_temporaries",
    "sha256_file",
    "ExportResult",
    "ExportedTable",
    "DEFAULT_GPKG_NAME",
    "LAYER_STYLES_TABLE",
    "SITES_TABLE",
    "TRAINING_TABLE",
    "RUN_METADATA_URI",
    "TABLE_METADATA_URI",
    "TILE_SIZE",
    "OVERVIEW_MIN_SIZE",
    "PNG_ZLEVEL",
    "QGIS_VERSION",
    "GPKG_VERSION",
    "INTEGER_UNITS",
    "STRETCH_PERCENTILES",
    "GEOJSON_CRS_URN",
    "IN_RUN_COLUMN",
    "SITES_STYLE",
    "GROUP_ROVER",
    "GROUP_TI",
    "GROUP_BASE",
    "GROUP_TABLES",
]
