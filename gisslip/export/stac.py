"""A run folder as a STAC 1.0 catalog: an item per product, on Mars.

``RUN_DIR/stac/catalog.json`` links one item per product of the run (``stac/<id>/<id>.json``):
the risk-map COGs and other GeoTIFFs, the GeoPackages, the tables (CSV, the slip report) and
the figures (PNG). Asset links are relative, so the run folder can be moved whole.

Each item carries:

- the projection extension (v1.1.0): the product's Mars CRS as WKT2 (``proj:wkt2``, and
  ``proj:epsg`` null: Mars has no EPSG code), its grid (``proj:shape``, ``proj:transform``) and
  ``proj:bbox`` in that CRS;
- for a raster, the raster extension (v1.1.0): each band's data type, nodata, unit and
  statistics (exact, through GDAL);
- the file extension (v2.1.0): ``file:size`` and ``file:checksum`` (a SHA2-256 multihash);
- the solar-system extension (v1.0.0): ``ssys:targets: ["Mars"]``;
- ``start_datetime`` and ``end_datetime`` from the sols of the run's data (Curiosity mission
  sols, :func:`gisslip.thermal.orbit.utc_jd_from_msl_sol`); ``geometry`` and ``bbox`` in Mars
  planetocentric longitude and latitude (STAC's "WGS84" read as the target body's, as the
  solar-system extension has it).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gisslip._atomic import write_text_atomic
from gisslip.digest import FileDigests
from gisslip.errors import InputError

__all__ = ["write_stac", "STAC_VERSION", "STAC_EXTENSIONS", "STAC_DIR", "product_files", "item_id_of"]

STAC_VERSION = "1.0.0"
#: Schema URIs of the extensions an item declares.
STAC_EXTENSIONS = {
    "proj": "https://stac-extensions.github.io/projection/v1.1.0/schema.json",
    "raster": "https://stac-extensions.github.io/raster/v1.1.0/schema.json",
    "file": "https://stac-extensions.github.io/file/v2.1.0/schema.json",
    "ssys": "https://stac-extensions.github.io/ssys/v1.0.0/schema.json",
}
#: Folder of the catalog inside the run folder.
STAC_DIR = "stac"
_MEDIA = {".tif": "image/tiff; application=geotiff", ".gpkg": "application/geopackage+sqlite3",
          ".csv": "text/csv", ".json": "application/json", ".md": "text/markdown", ".png": "image/png"}
_ROLES = {".tif": ["data"], ".gpkg": ["data"], ".csv": ["data"], ".json": ["metadata"], ".md": ["metadata"],
          ".png": ["visual"]}
#: Products by pattern, relative to the run folder (the index, caches and the catalog itself are not).
_PATTERNS = ("*.tif", "*.gpkg", "*.csv", "table2.json", "table2.md", "*.png", "figures/*.png")
_JD_UNIX = 2440587.5


def product_files(run_dir: Path) -> list[Path]:
    """The run's products, in a stable order."""
    found: dict[Path, None] = {}
    for pattern in _PATTERNS:
        for p in sorted(run_dir.glob(pattern)):
            if p.is_file() and not p.name.startswith("."):
                found[p] = None
    return list(found)


def _iso(jd_utc: float) -> str:
    stamp = _dt.datetime.fromtimestamp((jd_utc - _JD_UNIX) * 86400.0, tz=_dt.timezone.utc)
    return stamp.strftime("%Y-%m-%dT%H:%M:%SZ")


def _sol_range(scene) -> tuple[float, float] | None:
    """First and last sol of the run's vector layers that have a ``sol`` column."""
    from gisslip.layer import LayerKind

    lo, hi = np.inf, -np.inf
    for layer in scene.layers.values():
        if layer.kind is not LayerKind.VECTOR or "sol" not in layer.data.columns:
            continue
        sols = np.asarray(layer.data["sol"], dtype=float)
        sols = sols[np.isfinite(sols)]
        if sols.size:
            lo, hi = min(lo, float(sols.min())), max(hi, float(sols.max()))
    return (lo, hi) if np.isfinite(lo) else None


def _datetimes(sols: tuple[float, float] | None, created: str) -> dict[str, Any]:
    from gisslip.thermal.orbit import utc_jd_from_msl_sol

    if sols is None:  # no sols in the data: the run's own time
        return {"datetime": created}
    start, end = utc_jd_from_msl_sol([sols[0], sols[1] + 1.0], 0.0)
    return {"datetime": None, "start_datetime": _iso(float(start)), "end_datetime": _iso(float(end))}


def _lonlat_box(bounds: Sequence[float], crs: Any) -> list[float]:
    from gisslip.crs import GEOGRAPHIC, transformer

    if crs.is_geographic:
        return [float(b) for b in bounds]
    left, bottom, right, top = (float(b) for b in bounds)
    x0, y0, x1, y1 = transformer(crs, GEOGRAPHIC).transform_bounds(left, bottom, right, top, densify_pts=21)
    return [float(x0), float(y0), float(x1), float(y1)]


def _polygon(box: Sequence[float]) -> dict[str, Any]:
    x0, y0, x1, y1 = box
    return {"type": "Polygon", "coordinates": [[[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]]}


def _band(ds, i: int) -> dict[str, Any]:
    band: dict[str, Any] = {"data_type": ds.dtypes[i - 1]}
    nodata = ds.nodatavals[i - 1]
    if nodata is not None:
        band["nodata"] = "nan" if np.isnan(nodata) else float(nodata)
    unit = ds.units[i - 1] if ds.units else None
    if unit:
        band["unit"] = unit
    try:
        st = ds.stats(indexes=[i], approx=False)[0]
    except Exception:  # noqa: BLE001 - a band with no valid cell has no statistics
        st = None
    if st is not None and np.isfinite(st.min):
        band["statistics"] = {"minimum": float(st.min), "maximum": float(st.max), "mean": float(st.mean),
                              "stddev": float(st.std)}
    desc = ds.descriptions[i - 1]
    if desc:
        band["description"] = desc
    return band


def _raster_fields(path: Path) -> tuple[dict[str, Any], dict[str, Any], Any]:
    """(item properties, asset fields, CRS) of a GeoTIFF."""
    import rasterio

    from gisslip.crs import ensure_mars

    with rasterio.open(path) as ds:
        crs = ensure_mars(ds.crs, source=path)
        b = ds.bounds
        t = ds.transform
        props = {"proj:epsg": None, "proj:wkt2": crs.to_wkt(), "proj:shape": [ds.height, ds.width],
                 "proj:transform": [t.a, t.b, t.c, t.d, t.e, t.f], "proj:bbox": [b.left, b.bottom, b.right, b.top]}
        bands = [_band(ds, i) for i in range(1, ds.count + 1)]
        cog = ds.tags(ns="IMAGE_STRUCTURE").get("LAYOUT") == "COG" or bool(ds.overviews(1)) and ds.is_tiled
    media = "image/tiff; application=geotiff; profile=cloud-optimized" if cog else _MEDIA[".tif"]
    return props, {"raster:bands": bands, "type": media}, crs


def _asset(path: Path, href: str, title: str, digests: FileDigests) -> dict[str, Any]:
    suffix = path.suffix.lower()
    return {"href": href, "type": _MEDIA.get(suffix, "application/octet-stream"), "title": title,
            "roles": _ROLES.get(suffix, ["data"]), "file:size": path.stat().st_size,
            "file:checksum": "1220" + digests.hexdigest(path)}


def item_id_of(path: Path, run_dir: Path) -> str:
    """The STAC id of a product (its path in the run folder, ``/`` as ``-``, the suffix as ``_tif``)."""
    rel = path.relative_to(run_dir)
    return str(rel.with_suffix("")).replace(os.sep, "-") + rel.suffix.replace(".", "_")


def _earlier(item_path: Path) -> dict[str, Any] | None:
    """The item a product had in the catalog (None: none, or not readable)."""
    try:
        item = json.loads(item_path.read_text())
        return item if isinstance(item, dict) and isinstance(item.get("assets", {}).get("data"), dict) else None
    except (OSError, ValueError):
        return None


def _item(path: Path, run_dir: Path, stac_dir: Path, scene_crs: Any, scene_bounds: Sequence[float],
          when: dict[str, Any], created: str, earlier: dict[str, Any] | None,
          digests: FileDigests) -> tuple[str, dict[str, Any]]:
    rel = path.relative_to(run_dir)
    item_id = item_id_of(path, run_dir)
    href = os.path.relpath(path, stac_dir / item_id).replace(os.sep, "/")
    asset = _asset(path, href, str(rel), digests)
    old_asset = (earlier or {}).get("assets", {}).get("data", {})
    same = bool(old_asset) and all(old_asset.get(k) == asset[k] for k in ("file:checksum", "file:size", "href"))
    if same:  # the product's bytes are those of the item: its time stamp and what GDAL read stay
        created = str((earlier or {}).get("properties", {}).get("created", created))
    extensions = ["proj", "file", "ssys"]
    earlier_props = (earlier or {}).get("properties", {})
    if path.suffix.lower() == ".tif":
        if same and "raster:bands" in old_asset and "bbox" in (earlier or {}):
            props = {k: earlier_props[k] for k in ("proj:epsg", "proj:wkt2", "proj:shape", "proj:transform",
                                                    "proj:bbox") if k in earlier_props}
            asset.update({"raster:bands": old_asset["raster:bands"], "type": old_asset["type"]})
            box = list((earlier or {})["bbox"])
        else:
            props, fields, crs = _raster_fields(path)
            asset.update(fields)
            box = _lonlat_box(props["proj:bbox"], crs)
        extensions.insert(1, "raster")
    else:
        props = {"proj:epsg": None, "proj:wkt2": scene_crs.to_wkt(), "proj:bbox": [float(v) for v in scene_bounds]}
        box = _lonlat_box(scene_bounds, scene_crs)
    properties = {**when, **props, "created": created, "ssys:targets": ["Mars"], "title": str(rel)}
    # relative links only (a self-contained catalog: STAC's "self" would have to be absolute)
    links = [{"rel": rel, "href": "../catalog.json", "type": "application/json"} for rel in ("root", "parent")]
    item = {"type": "Feature", "stac_version": STAC_VERSION,
            "stac_extensions": [STAC_EXTENSIONS[e] for e in extensions], "id": item_id,
            "geometry": _polygon(box), "bbox": box, "properties": properties, "links": links,
            "assets": {"data": asset}}
    return item_id, item


def _scene_extent(scene) -> tuple[Any, list[float]]:
    from gisslip.layer import LayerKind

    rasters = [lyr for lyr in scene.layers.values() if lyr.kind is LayerKind.RASTER]
    crs = scene.crs
    boxes = np.array([lyr.bounds for lyr in (rasters or list(scene.layers.values()))], dtype=float)
    return crs, [float(boxes[:, 0].min()), float(boxes[:, 1].min()), float(boxes[:, 2].max()), float(boxes[:, 3].max())]


def write_stac(run_dir: str | os.PathLike[str], *, files: Iterable[Path] | None = None,
               digests: FileDigests | None = None, input_scene: Any = None) -> Path:
    """Write ``RUN_DIR/stac/catalog.json`` and an item per product; return the catalog's path.

    Each file is replaced atomically, and only when its content changes: an item whose
    product has the bytes (SHA-256) the item records keeps its ``created`` time and the
    band statistics GDAL read (the product is not read again), and is not rewritten when
    its dates are unchanged too (a sol added to the run moves every item's
    ``start_datetime``/``end_datetime``). Items of products no longer in the run are
    removed from the catalog's links (their files are left). ``digests``: the products'
    SHA-256s already known (by default the run folder's, kept there for the next catalog);
    ``input_scene``: the run's input scene, when the caller has it open.
    """
    from gisslip.run import Run

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError("expected a run folder", source=run_dir)
    scene = Run.open(run_dir).scene(input_scene)
    stac_dir = run_dir / STAC_DIR
    stac_dir.mkdir(exist_ok=True)
    created = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    when = _datetimes(_sol_range(scene), created)
    scene_crs, scene_bounds = _scene_extent(scene)
    links = [{"rel": "root", "href": "./catalog.json", "type": "application/json"}]
    with FileDigests.kept(run_dir, digests) as known:
        for path in (list(files) if files is not None else product_files(run_dir)):
            item_path = stac_dir / item_id_of(path, run_dir) / f"{item_id_of(path, run_dir)}.json"
            earlier = _earlier(item_path)
            item_id, item = _item(path, run_dir, stac_dir, scene_crs, scene_bounds, when, created, earlier, known)
            text = json.dumps(item, indent=1) + "\n"
            if earlier is None or item != earlier:  # an item whose product and dates are unchanged is not rewritten
                item_path.parent.mkdir(exist_ok=True)
                write_text_atomic(item_path, text)
            links.append({"rel": "item", "href": f"./{item_id}/{item_id}.json", "type": "application/json",
                          "title": item["properties"]["title"]})
    catalog = {"type": "Catalog", "stac_version": STAC_VERSION, "stac_extensions": [], "id": f"gisslip-{run_dir.name}",
               "title": f"gisslip run {run_dir.name}",
               "description": f"Products of a gisslip run on Mars (scene: {scene.name})", "links": links}
    out = stac_dir / "catalog.json"
    text = json.dumps(catalog, indent=1) + "\n"
    with contextlib.suppress(OSError):
        if out.read_text() == text:
            return out
    write_text_atomic(out, text)
    return out
