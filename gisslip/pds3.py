"""PDS3 image products (HiRISE DTMs and orthoimages) read by their labels, through GDAL.

GDAL's PDS driver reads a PDS3 label and its image (attached, detached, or a JPEG 2000 file
named by a ``COMPRESSED_FILE`` object), but it leaves three things to its caller:

- the **projection offsets**: it turns ``SAMPLE_PROJECTION_OFFSET`` / ``LINE_PROJECTION_OFFSET``
  into a geotransform by a convention that GDAL configuration options (``PDS_SampleProjOffset_Shift``,
  ``PDS_LineProjOffset_Shift``) can change for the whole process;
- the **scaling, nodata and band names** of an image wrapped in a JPEG 2000 file: the label's
  ``SCALING_FACTOR`` / ``OFFSET`` (to I/F), ``CORE_NULL`` and ``FILTER_NAME`` are not applied;
- the **checks**: a label whose sizes disagree with its JPEG 2000 file, or which lacks an
  offset, still opens (GDAL then puts the grid at 0).

:func:`pds3_view` checks the label and writes a small VRT (in the cache folder, named by a hash
of the label, its image file and the convention) that every gisslip reader opens instead of the
label: its geotransform is :func:`label_geotransform`'s, whatever the environment says, and its
bands carry the label's nodata, scale/offset and names, so GDAL readers of the view (warps,
exports, the viewer) see them as GDAL metadata.

The convention (see ``docs/hirise.md`` for the evidence): a projection offset is the sample (line)
of the projection origin counted from the centre of pixel (1, 1), the PDS3 standard's
``SAMPLE = SAMPLE_PROJECTION_OFFSET + x / MAP_SCALE + 1``, so the grid's outer corner is at
``x0 = -(SAMPLE_PROJECTION_OFFSET + 0.5) * MAP_SCALE`` and ``y0 = (LINE_PROJECTION_OFFSET + 0.5) *
MAP_SCALE``: GDAL's default shift of 0.5.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gisslip._atomic import atomic_path
from gisslip.cache import default_cache_dir
from gisslip.errors import CRSError, InputError, SchemaError

__all__ = ["PROJECTION_OFFSET_SHIFT", "PDS3Image", "label_geotransform", "pds3_label", "read_pds3", "pds3_view",
           "is_pds3"]

#: Pixels added to a PDS3 projection offset to reach the grid's outer corner (the PDS3 standard).
PROJECTION_OFFSET_SHIFT = 0.5
_MARS_RADIUS_KM = (3370.0, 3400.0)  # the range gisslip.crs accepts, in the label's unit


@dataclass(frozen=True)
class PDS3Image:
    """What a PDS3 image label says, checked against the file GDAL opened."""

    label: Path
    lines: int
    samples: int
    bands: int
    geotransform: tuple[float, float, float, float, float, float]
    radius_m: float
    nodata: float | None
    scale: float
    offset: float
    band_names: tuple[str | None, ...]
    band_descriptions: tuple[str | None, ...]
    compressed: bool


def is_pds3(ds: Any) -> bool:
    """True when an open rasterio dataset was read by GDAL's PDS (PDS3) driver."""
    return ds.driver == "PDS"


def pds3_label(ds: Any, *, source: object) -> dict[str, Any]:
    """The label of a dataset GDAL's PDS driver opened, as GDAL parsed it (its ``json:PDS`` domain)."""
    items = ds.tags(ns="json:PDS")
    if len(items) != 1:
        raise SchemaError("GDAL gave no PDS3 label for this file", source=source, field="PDS_VERSION_ID")
    key, value = next(iter(items.items()))  # rasterio split GDAL's one JSON text at its first ':'
    try:
        label = json.loads(f"{key}:{value}")
    except ValueError as exc:
        raise SchemaError(f"cannot read GDAL's parse of the label ({exc})", source=source,
                          field="PDS_VERSION_ID") from None
    return label


def _number(obj: dict[str, Any], key: str, *, source: object, required: bool = True,
            default: float | None = None) -> tuple[float | None, str | None]:
    """(value, unit) of a numeric keyword; a missing or non-numeric one raises naming it."""
    if key not in obj:
        if required:
            raise SchemaError("keyword missing; expected a number", source=source, field=key)
        return default, None
    raw = obj[key]
    value, unit = (raw.get("value"), raw.get("unit")) if isinstance(raw, dict) else (raw, None)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SchemaError(f"expected a finite number, found {raw!r}", source=source, field=key)
    return float(value), unit


def _metres(value: float, unit: str | None) -> float:
    """A length in the label's unit (KM by the PDS3 standard when none is given) in metres."""
    u = (unit or "KM").upper().split("/")[0]
    return value * (1.0 if u in ("M", "METERS", "METRES", "METER") else 1000.0)


def label_geotransform(label: dict[str, Any], *, source: object,
                       shift: float = PROJECTION_OFFSET_SHIFT) -> tuple[float, float, float, float, float, float]:
    """The GDAL geotransform of a PDS3 map-projected image by gisslip's offset convention.

    ``shift`` is the pixels from the offset to the grid's outer corner (0.5: the PDS3
    standard; -0.5: the older reading GDAL's driver options offer).

    Examples
    --------
    >>> proj = {"IMAGE_MAP_PROJECTION": {"MAP_SCALE": {"value": 0.5, "unit": "METERS/PIXEL"},
    ...         "SAMPLE_PROJECTION_OFFSET": 12278395.5, "LINE_PROJECTION_OFFSET": 1872006.5}}
    >>> label_geotransform(proj, source="label")
    (-6139198.0, 0.5, 0.0, 936003.5, 0.0, -0.5)
    """
    proj = label.get("IMAGE_MAP_PROJECTION")
    if not isinstance(proj, dict):
        raise SchemaError("no IMAGE_MAP_PROJECTION object; expected a map-projected product", source=source,
                          field="IMAGE_MAP_PROJECTION")
    scale, unit = _number(proj, "MAP_SCALE", source=source)
    assert scale is not None
    if scale <= 0:
        raise SchemaError(f"expected a positive pixel size, found {scale!r}", source=source, field="MAP_SCALE")
    rotation, _ = _number(proj, "MAP_PROJECTION_ROTATION", source=source, required=False, default=0.0)
    if rotation:
        raise SchemaError(f"expected 0 (a north-up grid), found {rotation!r}", source=source,
                          field="MAP_PROJECTION_ROTATION")
    res = _metres(scale, unit)
    sample, _ = _number(proj, "SAMPLE_PROJECTION_OFFSET", source=source)
    line, _ = _number(proj, "LINE_PROJECTION_OFFSET", source=source)
    assert sample is not None and line is not None
    return (-(sample + shift) * res, res, 0.0, (line + shift) * res, 0.0, -res)


def _image_object(label: dict[str, Any], *, source: object) -> tuple[dict[str, Any], bool]:
    """The IMAGE object (inside UNCOMPRESSED_FILE for a JPEG 2000 product) and whether it is compressed."""
    compressed = isinstance(label.get("COMPRESSED_FILE"), dict)
    holder = label.get("UNCOMPRESSED_FILE") if compressed else label
    image = holder.get("IMAGE") if isinstance(holder, dict) else None
    if not isinstance(image, dict):
        where = "UNCOMPRESSED_FILE.IMAGE" if compressed else "IMAGE"
        raise SchemaError("no IMAGE object in the label", source=source, field=where)
    return image, compressed


def _count(image: dict[str, Any], key: str, found: int, *, source: object, what: str) -> int:
    value, _ = _number(image, key, source=source, required=key != "BANDS", default=1.0)
    assert value is not None
    if value != int(value) or value < 1:
        raise SchemaError(f"expected a positive whole number, found {value!r}", source=source, field=key)
    if int(value) != found:
        raise SchemaError(f"the label says {int(value):,}; the image file holds {found:,} {what}", source=source,
                          field=key)
    return int(value)


def _as_list(value: Any, n: int, *, source: object, field: str) -> tuple[str | None, ...]:
    if value is None:
        return (None,) * n
    values = value if isinstance(value, list) else [value]
    if len(values) != n:
        raise SchemaError(f"expected {n} value(s), one a band, found {len(values)}", source=source, field=field)
    return tuple(_text(v) for v in values)


def _text(value: Any) -> str:
    """A keyword value as text; a number with its unit as ``700 nm`` (GDAL gives ``{"value", "unit"}``
    or ``"700 <NM>"``)."""
    if isinstance(value, dict):
        return f"{value.get('value')} {str(value.get('unit', '')).lower()}".strip()
    text = str(value)
    unit = re.search(r"<([^>]*)>", text)
    return f"{text[:unit.start()].strip()} {unit.group(1).lower()}" if unit else text


def _check_body(label: dict[str, Any], *, source: object) -> float:
    """The target, the projection's centre and the sphere's radius (metres), checked."""
    target = str(label.get("TARGET_NAME", "MARS")).upper()
    if target != "MARS":
        raise CRSError(f"expected MARS, found {target!r} (gisslip works on Mars only)", source=source,
                       field="TARGET_NAME")
    proj = label["IMAGE_MAP_PROJECTION"]
    for key, limit in (("CENTER_LATITUDE", 90.0), ("CENTER_LONGITUDE", 360.0)):  # GDAL would take 0
        value, _ = _number(proj, key, source=source)
        assert value is not None
        if abs(value) > limit:
            raise SchemaError(f"expected degrees within +/-{limit:g}, found {value:g}", source=source, field=key)
    radius, unit = _number(proj, "A_AXIS_RADIUS", source=source)
    assert radius is not None
    metres = _metres(radius, unit)
    lo, hi = _MARS_RADIUS_KM
    if not lo * 1000 <= metres <= hi * 1000:
        raise CRSError(f"expected a Mars radius ({lo:,.0f} to {hi:,.0f} km), found {radius:g} {unit or 'KM'}",
                       source=source, field="A_AXIS_RADIUS")
    return metres


def read_pds3(ds: Any, *, source: object) -> PDS3Image:
    """Read and check the label of a dataset GDAL's PDS driver opened (``source`` names it in errors)."""
    label = pds3_label(ds, source=source)
    image, compressed = _image_object(label, source=source)
    lines = _count(image, "LINES", ds.height, source=source, what="lines")
    samples = _count(image, "LINE_SAMPLES", ds.width, source=source, what="samples a line")
    bands = _count(image, "BANDS", ds.count, source=source, what="bands")
    geotransform = label_geotransform(label, source=source)
    radius = _check_body(label, source=source)
    scale, _ = _number(image, "SCALING_FACTOR", source=source, required=False, default=1.0)
    offset, _ = _number(image, "OFFSET", source=source, required=False, default=0.0)
    assert scale is not None and offset is not None
    if scale == 0:
        raise SchemaError("expected a non-zero scaling factor", source=source, field="SCALING_FACTOR")
    nodata = ds.nodata
    if "CORE_NULL" in image:
        nodata, _ = _number(image, "CORE_NULL", source=source)
    names = _as_list(image.get("FILTER_NAME"), bands, source=source, field="FILTER_NAME")
    waves = _as_list(image.get("CENTER_FILTER_WAVELENGTH"), bands, source=source, field="CENTER_FILTER_WAVELENGTH")
    descriptions = tuple(None if n is None else f"{n} ({w})" if w is not None else n
                         for n, w in zip(names, waves, strict=True))
    if not compressed:
        _check_body_size(ds, label, image, lines * samples * bands, source=source)
    return PDS3Image(Path(str(source)), lines, samples, bands, geotransform, radius, nodata, scale, offset, names,
                     descriptions, compressed)


def _check_body_size(ds: Any, label: dict[str, Any], image: dict[str, Any], cells: int, *, source: object) -> None:
    """Refuse an uncompressed image file shorter than its label says (GDAL would fail on a later read)."""
    bits, _ = _number(image, "SAMPLE_BITS", source=source)
    assert bits is not None
    pointer = label.get("^IMAGE")
    record, _ = _number(label, "RECORD_BYTES", source=source, required=False, default=0.0)
    start = 0
    at = pointer[1] if isinstance(pointer, list) and len(pointer) > 1 else pointer
    if isinstance(at, dict) and str(at.get("unit", "")).upper() == "BYTES":
        start = int(at["value"]) - 1
    elif isinstance(at, int) and not isinstance(at, bool):
        start = (at - 1) * int(record or 0)
    prefix = int(_number(image, "LINE_PREFIX_BYTES", source=source, required=False, default=0.0)[0] or 0)
    suffix = int(_number(image, "LINE_SUFFIX_BYTES", source=source, required=False, default=0.0)[0] or 0)
    lines = ds.height * ds.count
    need = start + cells * int(bits) // 8 + lines * (prefix + suffix)
    body = Path(ds.files[-1]) if ds.files else None
    if body is not None and body.exists() and body.stat().st_size < need:
        raise SchemaError(f"the image file {body.name} holds {body.stat().st_size:,} bytes; the label's LINES, "
                          f"LINE_SAMPLES, BANDS and SAMPLE_BITS need {need:,}", source=source, field="^IMAGE")


def _key(ds: Any, label_path: Path) -> str:
    parts = [os.path.realpath(label_path), f"shift={PROJECTION_OFFSET_SHIFT}", "v1"]
    for f in ds.files:
        st = os.stat(f)
        parts += [os.path.realpath(f), str(st.st_size), str(st.st_mtime_ns)]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:20]


def pds3_view(path: str | os.PathLike[str], *, cache_dir: str | os.PathLike[str] | None = None) -> Path:
    """The path of a checked VRT of a PDS3 product: the label's grid, nodata, scaling and band names.

    Made once per label and image file (content-addressed in ``<cache>/pds3/``), then reused.
    """
    import rasterio
    from rasterio.shutil import copy as rio_copy

    from gisslip.raster_io import unreadable_raster_errors

    path = Path(path).resolve()
    try:
        with rasterio.open(path) as ds:
            if not is_pds3(ds):
                raise InputError(f"expected a PDS3 label, found a {ds.driver} file", source=path)
            folder = Path(cache_dir) if cache_dir is not None else default_cache_dir() / "pds3"
            key = _key(ds, path)
            view = folder / f"{path.stem}.{key}.vrt"
            if view.exists():
                return view
            product = read_pds3(ds, source=path)
            tags = ds.tags()
            with atomic_path(view) as tmp:
                rio_copy(ds, tmp, driver="VRT")
                with rasterio.open(tmp, "r+") as out:
                    _describe(out, product, tags, key)
    except unreadable_raster_errors() as exc:
        raise InputError(f"cannot read as a PDS3 product ({exc})", source=path) from None
    return view


def _describe(out: Any, product: PDS3Image, tags: dict[str, str], key: str) -> None:
    """Write the label's grid and band facts into an open VRT (``key``: the hash of the label and image
    files, so that the view's bytes, which a run's step cache hashes, change when they do)."""
    from affine import Affine

    out.transform = Affine.from_gdal(*product.geotransform)
    if product.nodata is not None:
        out.nodata = product.nodata
    if (product.scale, product.offset) != (1.0, 0.0):
        out.scales = (product.scale,) * product.bands
        out.offsets = (product.offset,) * product.bands
    out.update_tags(**tags, PDS3_LABEL=str(product.label), PDS3_FILES_KEY=key)
    for i in range(product.bands):
        if product.band_names[i]:
            out.update_tags(i + 1, NAME=product.band_names[i])
        if product.band_descriptions[i]:
            out.set_band_description(i + 1, product.band_descriptions[i])
