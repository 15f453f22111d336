"""Curiosity's REMS calibrated products as published: the RMD (MODRDR) and ADR tables.

One RMD and one ADR product per sol, each a fixed-width ASCII table with a PDS3 ``.LBL``
and a PDS4 ``.xml`` label; every field is read by its label (:mod:`gisslip.pds_table`),
with its unit. What this module adds is what the labels' descriptions say the fields mean
(docs/rems_products.md has the derivations):

- ``-999.00`` (the labels' ``unknown_constant``) is missing; ``X`` in a flag is unknown.
- ``LMST`` (``SSSSSMHH:MM:SS.sss``) and ``LTST`` (``SSSSS HH:MM:SS``) become a sol and the
  seconds of that sol (local Mars seconds, 1/86,400 sol).
- ``GTS_CONFIDENCE_LEVEL``'s four characters (right-aligned in eight) become the flags
  ``asic_power_in_range``, ``recalibration_high_quality``, ``rover_still``, ``no_shadow``
  (True, False, or NA for ``X``); :func:`gts_series` maps them onto the GTS pipeline's
  ``power_anomaly``, ``out_of_calibration`` and ``shadowed`` columns, so
  :func:`gisslip.thermal.gts.filter_samples` drops what the paper drops.
- The ADR's rover position (``MSL_TOPO``: +X north, +Z outward normal at the landing site,
  +Y west) becomes easting, northing and elevation in the scene's Mars CRS, with the landing
  site a mission constant (:data:`LANDING_SITES`); yaw, pitch and roll in
  ``MSL_LOCAL_LEVEL`` (+X north, +Y east, +Z down) are the pose's heading (clockwise from
  north, turned to grid north), nose-up pitch and right-down roll (gisslip/pose.py).
- ``SOLAR_LONGITUDE_ANGLE`` is the Sun's azimuth in the rover frame, not Ls: it is kept
  under its own name, and :func:`adr_poses` names it ``sun_azimuth_rover_deg``.

The ADR's rows are grouped into stationary poses (position, attitude and velocity
unchanged); a GTS block (a run of samples with a brightness temperature) during which the
rover moves is flagged, or an error if asked.
"""

from __future__ import annotations

import dataclasses
import os
import re
import types
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np

from gisslip.errors import InputError, SchemaError
from gisslip.pds_table import ProductLabel, Table, read_file_bytes, read_label, read_raw, read_table_bytes

__all__ = ["LandingSite", "LANDING_SITES", "RemsRMD", "RemsADR", "GTS_FLAGS", "REMS_MISSING", "LMST_LAYOUT",
           "LTST_LAYOUT", "read_rmd", "read_adr", "parse_sol_time", "format_sol_time", "gts_flags", "topo_to_crs",
           "local_level_to_pose", "adr_poses", "gts_series", "product_key", "find_products", "read_products",
           "daily_extremes", "rems_footprints"]

#: REMS's "no value" (the labels' ``unknown_constant``; the README of the products says so).
REMS_MISSING = ("-999.00",)
#: The four GTS_CONFIDENCE_LEVEL characters, left to right, as the field's description names them.
GTS_FLAGS = ("asic_power_in_range", "recalibration_high_quality", "rover_still", "no_shadow")
#: Text layouts of the two time fields (their descriptions): d sol, h hour, m minute,
#: s second, f fraction; other characters are literal.
LMST_LAYOUT = "dddddMhh:mm:ss.fff"
LTST_LAYOUT = "ddddd hh:mm:ss"
#: Equatorial and polar radii of the IAU Mars ellipsoid (NAIF pck00010), metres: the
#: ellipsoid whose normal is a TOPO frame's +Z.
MARS_ELLIPSOID_M = (3_396_190.0, 3_376_200.0)
_PRODUCT = re.compile(r"^(RME_\d+)(RMD|ADR)(\w*)$", re.I)


@dataclasses.dataclass(frozen=True)
class LandingSite:
    """A mission's landing site: the origin and axes of its ``*_TOPO`` frame.

    ``x_m, y_m, z_m`` are the site's body-fixed Cartesian position (IAU Mars, metres);
    ``lon_deg, lat_deg`` the planetodetic longitude and latitude that set the frame's axes
    (+Z along the ellipsoid normal); ``elevation_m`` the site's elevation on the DTM's datum
    (the MOLA areoid), which a rover's height above the site is added to.
    """

    mission: str
    name: str
    x_m: float
    y_m: float
    z_m: float
    lon_deg: float
    lat_deg: float
    elevation_m: float
    source: str

    def height_m(self, p: np.ndarray) -> np.ndarray:
        """Heights of body-fixed points ``(..., 3)`` above the ellipsoid of the frame (IAU Mars:
        3,396.19 x 3,376.20 km), metres (Bowring's iteration, to well under a millimetre)."""
        a, b = MARS_ELLIPSOID_M
        e2 = 1.0 - (b / a) ** 2
        rho = np.hypot(p[..., 0], p[..., 1])
        lat = np.arctan2(p[..., 2], rho * (1.0 - e2))
        h = np.zeros_like(rho)
        for _ in range(6):  # iterations, not rows: converges in three
            n = a / np.sqrt(1.0 - e2 * np.sin(lat) ** 2)
            h = rho / np.cos(lat) - n
            lat = np.arctan2(p[..., 2], rho * (1.0 - e2 * n / (n + h)))
        return h

    def axes(self) -> np.ndarray:
        """Rows: the frame's north, west and up unit vectors in body-fixed coordinates."""
        lon, lat = np.radians(self.lon_deg), np.radians(self.lat_deg)
        up = np.array([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)])
        east = np.array([-np.sin(lon), np.cos(lon), 0.0])
        north = np.cross(up, east)
        return np.stack([north, -east, up])


#: Landing sites by INSTRUMENT_HOST_ID. Curiosity's is Bradbury Landing.
LANDING_SITES: Mapping[str, LandingSite] = types.MappingProxyType({"MSL": LandingSite(
    mission="MSL", name="Bradbury Landing", x_m=-2_489_864.0, y_m=2_286_206.0, z_m=-271_346.0,
    lon_deg=137.4416893405198, lat_deg=-4.6438540943152, elevation_m=-4501.0,
    source="NAIF frames kernel em16_tgo_relay_locations_v01.tf (site MSL: body-fixed X, Y, Z km and "
           "planetodetic lon/lat); elevation -4,501 m on the MOLA areoid (Vasavada et al. 2014, JGR Planets "
           "119, 'Overview of the MSL mission: Bradbury Landing to Yellowknife Bay and beyond')")})


@dataclasses.dataclass
class RemsRMD:
    """An RMD (MODRDR) product: its table and what its text fields hold."""

    label: ProductLabel
    table: Table
    product_id: str

    @property
    def source(self) -> str:
        return self.table.source


@dataclasses.dataclass
class RemsADR:
    """An ADR product: its corrections record and its geometry rows."""

    label: ProductLabel
    corrections: Table
    geometry: Table
    product_id: str

    @property
    def source(self) -> str:
        return self.geometry.source


def product_key(product_id: str) -> tuple[str, str]:
    """``(pairing key, kind)`` of a REMS product id: the RMD and ADR of a sol share the key.

    >>> product_key("RME_823829944RMD48030000000_______P1")
    ('RME_823829944*48030000000_______P1', 'RMD')
    """
    m = _PRODUCT.match(product_id.strip())
    if not m:
        raise SchemaError(f"expected a REMS product id like RME_<sclk>RMD<sol...>, found {product_id!r}",
                          field="PRODUCT_ID")
    return f"{m.group(1).upper()}*{m.group(3)}", m.group(2).upper()


def _product_id(label: ProductLabel) -> str:
    pid = label.attrs.get("PRODUCT_ID") or label.path.stem
    return pid.strip().upper()


def _mission(label: ProductLabel) -> str:
    host = label.attrs.get("INSTRUMENT_HOST_ID", "").strip().upper()
    if host not in LANDING_SITES:
        raise SchemaError(f"expected a mission with a known landing site ({sorted(LANDING_SITES)}), found "
                          f"{host or 'none'!r}", source=label.path, field="INSTRUMENT_HOST_ID")
    return host


def read_rmd(path: str | os.PathLike[str]) -> RemsRMD:
    """Read an RMD (MODRDR) product from its label (``.xml`` or ``.LBL``)."""
    label = read_label(path)
    _mission(label)
    t = label.table(0)
    data, source = read_raw(label, t)
    table = read_table_bytes(data, t, source=source, missing=REMS_MISSING, eager_text=False)
    for name in ("TIMESTAMP", "LMST", "LTST", "BRIGHTNESS_TEMP", "BRIGHTNESS_TEMP_LONG_TERM_UNCERTAINTY",
                 "BRIGHTNESS_TEMP_SHORT_TERM_UNCERTAINTY", "GTS_CONFIDENCE_LEVEL"):
        if name not in table.columns:
            _missing_field(label, name)
    return RemsRMD(label=label, table=table, product_id=_product_id(label))


def _missing_field(label: ProductLabel, name: str) -> None:
    raise SchemaError("expected this field in the product's table (is it a REMS RMD/ADR?)", source=label.path,
                      field=name)


def read_adr(path: str | os.PathLike[str]) -> RemsADR:
    """Read an ADR product from its label: the corrections record, then the geometry rows."""
    label = read_label(path)
    _mission(label)
    if len(label.tables) != 2:
        raise SchemaError(f"expected two tables (corrections, geometry), found {len(label.tables)}",
                          source=label.path, field="Table_Character")
    blob, _ = read_file_bytes(label)
    raw = [read_raw(label, t, blob) for t in label.tables]
    corrections = read_table_bytes(raw[0][0], label.tables[0], source=raw[0][1], missing=REMS_MISSING)
    geometry = read_table_bytes(raw[1][0], label.tables[1], source=raw[1][1], missing=REMS_MISSING,
                                first_row=label.tables[0].records, eager_text=False)
    for name in ("TIMESTAMP", "ROVER_POSITION_X", "ROVER_POSITION_Y", "ROVER_POSITION_Z", "ROVER_VELOCITY",
                 "ROVER_YAW", "ROVER_PITCH", "ROVER_ROLL"):
        if name not in geometry.columns:
            _missing_field(label, name)
    return RemsADR(label=label, corrections=corrections, geometry=geometry, product_id=_product_id(label))


# --------------------------------------------------------------------------- text fields
def parse_sol_time(cols: np.ndarray, layout: str, *, source: object = "table",
                   field: str = "LMST") -> tuple[np.ndarray, np.ndarray]:
    """Sol and seconds of the sol from fixed-layout text such as ``04803M13:14:41.097``.

    Parameters
    ----------
    cols : ndarray of uint8, shape (rows, len(layout))
    layout : str
        ``d`` sol digits, ``h``/``m``/``s`` hour, minute, second digits, ``f`` fraction
        digits; any other character must appear as it is.

    Examples
    --------
    >>> b = np.frombuffer(b"04803M13:14:41.097", np.uint8).reshape(1, -1)
    >>> sol, sec = parse_sol_time(b, LMST_LAYOUT)
    >>> int(sol[0]), round(float(sec[0]), 3)
    (4803, 47681.097)
    """
    c = np.asarray(cols, np.uint8)
    if c.shape[1] != len(layout):
        raise SchemaError(f"expected {len(layout)} characters laid out as {layout!r}, the label gives "
                          f"{c.shape[1]}", source=source, field=field)
    lay = np.frombuffer(layout.encode(), np.uint8)
    is_digit = np.isin(lay, np.frombuffer(b"dhmsf", np.uint8))
    d = c.astype(np.int64) - 48
    good = ((d[:, is_digit] >= 0) & (d[:, is_digit] <= 9)).all(axis=1) & (c[:, ~is_digit] == lay[~is_digit]).all(axis=1)
    if not good.all():
        row = int(np.flatnonzero(~good)[0])
        raise SchemaError(f"expected {layout!r}, found {bytes(c[row]).decode('ascii', 'replace')!r} in row "
                          f"{row + 1}", source=source, field=field)

    def number(letter: str) -> np.ndarray:
        cols_of = np.flatnonzero(lay == ord(letter))
        if cols_of.size == 0:
            return np.zeros(len(c))
        weights = 10 ** np.arange(cols_of.size - 1, -1, -1)
        return (d[:, cols_of] * weights).sum(axis=1).astype(np.float64)

    h, m, s = number("h"), number("m"), number("s")
    if ((h > 24) | (m > 59) | (s > 60)).any():
        row = int(np.flatnonzero((h > 24) | (m > 59) | (s > 60))[0])
        raise SchemaError(f"expected hours 0-24, minutes 0-59, seconds 0-60, found "
                          f"{bytes(c[row]).decode('ascii', 'replace')!r} in row {row + 1}", source=source, field=field)
    n_frac = int((lay == ord("f")).sum())
    seconds = h * 3600.0 + m * 60.0 + s + number("f") / 10.0 ** n_frac
    return number("d").astype(np.int64), seconds


def format_sol_time(sol: Any, seconds: Any, layout: str) -> np.ndarray:
    """The inverse of :func:`parse_sol_time`: ``(rows, len(layout))`` bytes.

    >>> format_sol_time([4803], [47681.097], LMST_LAYOUT).view("S18").ravel().tolist()
    [b'04803M13:14:41.097']
    """
    from gisslip.pds_table import format_numbers

    lay = np.frombuffer(layout.encode(), np.uint8)
    sol = np.asarray(sol, np.int64).ravel()
    n_frac = int((lay == ord("f")).sum())
    ticks = np.rint(np.asarray(seconds, float).ravel() * 10 ** n_frac).astype(np.int64)
    whole, frac = np.divmod(ticks, 10 ** n_frac)
    parts = {"d": sol, "h": whole // 3600, "m": whole // 60 % 60, "s": whole % 60, "f": frac}
    out = np.tile(lay, (len(sol), 1))
    for letter, value in parts.items():
        cols = np.flatnonzero(lay == ord(letter))
        if cols.size:
            out[:, cols] = format_numbers(value, cols.size, 0, zero_pad=True)
    return out


def gts_flags(table: Table) -> dict[str, np.ndarray]:
    """``GTS_CONFIDENCE_LEVEL`` as named flags: arrays of 1 (good), 0 (bad) or -1 (``X``, unknown).

    The field's description must name four bytes; they are its last four characters (the
    rest is blank).
    """
    f = table.definition.field("GTS_CONFIDENCE_LEVEL")
    n = len(re.findall(r"Byte \d+\s*:", f.description))
    if f.description and n != len(GTS_FLAGS):
        raise SchemaError(f"expected the description to define {len(GTS_FLAGS)} flag bytes, it defines {n}",
                          source=table.source, field=f.name)
    raw = table.raw(f.name)
    k = len(GTS_FLAGS)
    lead, chars = raw[:, :-k], raw[:, -k:]
    wrong = ~((lead == 32).all(axis=1) & np.isin(chars, np.frombuffer(b"01X", np.uint8)).all(axis=1))
    if wrong.any():
        row = int(np.flatnonzero(wrong)[0])
        raise SchemaError(f"expected {k} characters of 0, 1 or X right-aligned in {f.length}, found "
                          f"{bytes(raw[row]).decode('ascii', 'replace')!r} in row {row + 1}", source=table.source,
                          field=f.name)
    values = np.where(chars == ord("X"), -1, chars.astype(np.int8) - 48).astype(np.int8)
    return {name: values[:, i] for i, name in enumerate(GTS_FLAGS)}


def _times(table: Table, field: str, layout: str) -> tuple[np.ndarray, np.ndarray]:
    return parse_sol_time(table.raw(field), layout, source=table.source, field=field)


# --------------------------------------------------------------------------- frames
def topo_to_crs(x_m: Any, y_m: Any, z_m: Any, crs: Any, site: LandingSite = LANDING_SITES["MSL"]
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Positions in a landing site's ``*_TOPO`` frame (+X north, +Y west, +Z up at the site,
    metres from it) as ``(easting, northing, elevation, lon_deg, lat_deg)`` in ``crs``.

    The body-fixed point is the site plus the offsets along the frame's axes; its
    planetocentric longitude and latitude are projected into ``crs``; its elevation is the
    site's plus the change of height above the ellipsoid (the areoid's departure from the
    ellipsoid over a traverse, metres over kilometres, is ignored).

    Examples
    --------
    >>> from gisslip.crs import DEFAULT_PROJECTED
    >>> e, n, z, lon, lat = topo_to_crs([0.0], [0.0], [0.0], DEFAULT_PROJECTED)
    >>> round(float(lon[0]), 4), round(float(lat[0]), 4), float(z[0])
    (137.4417, -4.5895, -4501.0)
    """
    from gisslip.crs import ensure_mars, from_lonlat

    crs = ensure_mars(crs, source="scene CRS")
    offsets = np.stack(np.broadcast_arrays(*(np.asarray(v, float) for v in (x_m, y_m, z_m))), axis=-1)
    origin = np.array([site.x_m, site.y_m, site.z_m])
    p = origin + offsets @ site.axes()
    r = np.linalg.norm(p, axis=-1)
    lon = np.degrees(np.arctan2(p[..., 1], p[..., 0]))
    lat = np.degrees(np.arcsin(p[..., 2] / r))
    east, north = from_lonlat(lon, lat, crs)
    dz = site.height_m(p) - site.height_m(origin)
    return np.asarray(east), np.asarray(north), site.elevation_m + dz, lon, lat


def local_level_to_pose(lon_deg: Any, lat_deg: Any, yaw_deg: Any, crs: Any, step_m: float = 1.0) -> np.ndarray:
    """``MSL_LOCAL_LEVEL`` yaw (about +Z down: clockwise from north seen from above) as the
    pose's heading, clockwise from the grid north of ``crs``, degrees in [0, 360).

    A 1 m step along the true heading from each point is projected and re-measured on the
    grid (grid north leaves true north away from a projection's central meridian).
    """
    from gisslip.crs import MARS_RADIUS_M, from_lonlat

    lon, lat, yaw = np.broadcast_arrays(*(np.asarray(v, float) for v in (lon_deg, lat_deg, yaw_deg)))
    h = np.radians(yaw)
    dlat = np.degrees(step_m * np.cos(h) / MARS_RADIUS_M)
    dlon = np.degrees(step_m * np.sin(h) / (MARS_RADIUS_M * np.cos(np.radians(lat))))
    x0, y0 = from_lonlat(lon, lat, crs)
    x1, y1 = from_lonlat(lon + dlon, lat + dlat, crs)
    return np.round(np.degrees(np.arctan2(np.asarray(x1) - x0, np.asarray(y1) - y0)) % 360.0, 9) % 360.0


# --------------------------------------------------------------------------- poses
def _segments(adr: RemsADR, pos_tol_m: float, att_tol_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Per geometry row: the stationary segment it belongs to (-1 while moving), and 'moving'."""
    g = adr.geometry
    pos = np.stack([g[f"ROVER_POSITION_{a}"] for a in "XYZ"], axis=1)
    att = np.stack([g[f"ROVER_{a}"] for a in ("YAW", "PITCH", "ROLL")], axis=1)
    for name, col in (("ROVER_POSITION_X", pos), ("ROVER_YAW", att)):
        bad = ~np.isfinite(col).all(axis=1)
        if bad.any():
            raise SchemaError(f"expected a value in every geometry row, found none in row "
                              f"{int(np.flatnonzero(bad)[0]) + 1}", source=adr.source, field=name)
    velocity = np.nan_to_num(g["ROVER_VELOCITY"], nan=0.0)
    moving = velocity > 0
    step = np.zeros(len(pos), bool)
    if len(pos) > 1:
        d_att = np.abs((np.diff(att, axis=0) + 180.0) % 360.0 - 180.0).max(axis=1)
        step[1:] = (np.linalg.norm(np.diff(pos, axis=0), axis=1) > pos_tol_m) | (d_att > att_tol_deg)
    moving |= step
    new = np.ones(len(pos), bool)
    new[1:] = step[1:] | (moving[1:] != moving[:-1])
    seg = np.cumsum(new & ~moving) - 1
    return np.where(moving, -1, seg), moving


def adr_poses(adr: RemsADR, crs: Any, *, pos_tol_m: float = 0.05, att_tol_deg: float = 0.2) -> tuple[Any, np.ndarray]:
    """The ADR's stationary poses in ``crs``, and each geometry row's pose index (-1: moving).

    Returns
    -------
    poses : geopandas.GeoDataFrame
        One row per stationary pose: ``pose_id`` (``"<product>:<n>"``), ``sol``, ``x, y, z``,
        ``yaw_deg``, ``pitch_deg``, ``roll_deg`` (as gisslip/pose.py defines them),
        ``lon_deg, lat_deg``, ``topo_x_m, topo_y_m, topo_z_m`` (MSL_TOPO), ``timestamp_start``,
        ``timestamp_end`` (s since 2000-01-01 12:00), ``n_rows``, ``mast_azimuth_deg``,
        ``mast_elevation_deg`` (ADR's MASTHEAD angles, as published), ``sun_azimuth_rover_deg``
        (the ADR's SOLAR_LONGITUDE_ANGLE, which is an azimuth, not Ls) at the pose's start.
    row_pose : ndarray of int
    """
    import geopandas as gpd
    import pandas as pd
    import shapely

    from gisslip.pose import validate_angles

    site = LANDING_SITES[_mission(adr.label)]
    seg, _ = _segments(adr, pos_tol_m, att_tol_deg)
    g = adr.geometry
    still = seg >= 0
    frame = pd.DataFrame({k: g[c][still] for k, c in (
        ("topo_x_m", "ROVER_POSITION_X"), ("topo_y_m", "ROVER_POSITION_Y"), ("topo_z_m", "ROVER_POSITION_Z"),
        ("yaw", "ROVER_YAW"), ("pitch_deg", "ROVER_PITCH"), ("roll_deg", "ROVER_ROLL"), ("ts", "TIMESTAMP"))})
    frame["seg"] = seg[still]
    for extra, col in (("mast_azimuth_deg", "MASTHEAD_AZIMUTH"), ("mast_elevation_deg", "MASTHEAD_ELEVATION"),
                       ("sun_azimuth_rover_deg", "SOLAR_LONGITUDE_ANGLE")):
        frame[extra] = g[col][still] if col in g.columns else np.nan
    sol, _ = _times(g, "LMST", LMST_LAYOUT)
    frame["sol"] = sol[still]
    grouped = frame.groupby("seg", sort=True)
    p = grouped.median()
    p["timestamp_start"], p["timestamp_end"] = grouped["ts"].min(), grouped["ts"].max()
    p["n_rows"] = grouped.size()
    first = grouped.first()
    for col in ("mast_azimuth_deg", "mast_elevation_deg", "sun_azimuth_rover_deg", "sol"):
        p[col] = first[col]
    validate_angles(p["pitch_deg"], "ROVER_PITCH", source=adr.source, limit=90.0)
    validate_angles(p["roll_deg"], "ROVER_ROLL", source=adr.source, limit=90.0)
    x, y, z, lon, lat = topo_to_crs(p["topo_x_m"], p["topo_y_m"], p["topo_z_m"], crs, site)
    out = pd.DataFrame({"pose_id": [f"{adr.product_id}:{i}" for i in range(len(p))], "sol": p["sol"].astype(int),
                        "x": x, "y": y, "z": z, "yaw_deg": local_level_to_pose(lon, lat, p["yaw"], crs),
                        "pitch_deg": p["pitch_deg"], "roll_deg": p["roll_deg"], "lon_deg": lon, "lat_deg": lat})
    for col in ("topo_x_m", "topo_y_m", "topo_z_m", "timestamp_start", "timestamp_end", "n_rows",
                "mast_azimuth_deg", "mast_elevation_deg", "sun_azimuth_rover_deg"):
        out[col] = p[col].to_numpy()
    from gisslip.crs import ensure_mars

    return gpd.GeoDataFrame(out, geometry=shapely.points(x, y), crs=ensure_mars(crs)), seg


def _pair_rows(rmd: RemsRMD, adr: RemsADR) -> np.ndarray:
    """For each RMD row, its ADR geometry row (same TIMESTAMP and LMST)."""
    a, b = rmd.table["TIMESTAMP"], adr.geometry["TIMESTAMP"]
    if len(a) == len(b) and np.array_equal(a, b):
        idx = np.arange(len(a))
    else:
        order = np.argsort(b, kind="stable")
        pos = np.clip(np.searchsorted(b[order], a), 0, max(len(b) - 1, 0))
        idx = order[pos] if len(b) else np.zeros(len(a), np.int64)
        if len(b) == 0 or not np.array_equal(b[idx], a):
            row = int(np.flatnonzero(b[idx] != a)[0]) if len(b) else 0
            raise InputError(f"RMD row {row + 1} (TIMESTAMP {a[row]:.0f}) has no ADR geometry row of the same "
                             f"time in {Path(adr.source).name}", source=rmd.source, field="TIMESTAMP")
    differ = (rmd.table.raw("LMST") != adr.geometry.raw("LMST")[idx]).any(axis=1)
    if differ.any():
        row = int(np.flatnonzero(differ)[0])
        raise InputError(f"row {row + 1}: the RMD and ADR disagree on LMST at the same TIMESTAMP",
                         source=rmd.source, field="LMST")
    return idx


def gts_series(rmd: RemsRMD, adr: RemsADR | None, crs: Any, *, max_gap_s: float = 10.0,
               unknown: Literal["bad", "good"] = "bad", on_motion: Literal["flag", "error"] = "flag",
               pos_tol_m: float = 0.05, att_tol_deg: float = 0.2) -> tuple[Any, Any]:
    """The GTS series of one sol (gisslip/thermal/gts.py's schema) and its stationary poses.

    Parameters
    ----------
    rmd, adr : the sol's products (an RMD without its ADR is an error: no pose, no footprint).
    crs : the scene's Mars CRS.
    max_gap_s : float
        A gap longer than this between GTS samples starts a new block.
    unknown : "bad" or "good"
        How an ``X`` (unknown) in a confidence flag counts: by default as failing the filter.
    on_motion : "flag" or "error"
        A GTS block during which the rover moves (ADR velocity, position or attitude, or the
        GTS ``rover_still`` flag): its samples while moving are dropped and its poses get
        ``moved_during_gts``; with "error" it is an :class:`~gisslip.errors.InputError`.

    Returns
    -------
    series : pandas.DataFrame
        ``footprint_id`` (the pose id), ``sol``, ``ltst_h``, ``ltst_sol``, ``lmst_s``,
        ``timestamp``, ``brightness_temp_k``, ``uncertainty_k`` (the long- and short-term
        uncertainties in quadrature: both are systematic, neither averages down in a bin),
        ``uncertainty_long_k``, ``uncertainty_short_k``, the four GTS flags (-1 unknown), and
        the filter's ``power_anomaly``, ``out_of_calibration``, ``shadowed``.
        ``attrs["dropped_moving"]`` counts samples taken while the rover moved.
    poses : geopandas.GeoDataFrame
        :func:`adr_poses` with ``moved_during_gts`` and ``n_gts``.
    """
    if adr is None:
        raise InputError("the RMD has no ADR product (rover position and attitude): expected "
                         f"{product_key(rmd.product_id)[0].replace('*', 'ADR')} beside it", source=rmd.source,
                         field="PRODUCT_ID")
    t = rmd.table
    idx = _pair_rows(rmd, adr)
    poses, row_pose = adr_poses(adr, crs, pos_tol_m=pos_tol_m, att_tol_deg=att_tol_deg)
    flags = gts_flags(t)
    pose_of = row_pose[idx]
    moving = (pose_of < 0) | (flags["rover_still"] == 0)
    gts_rows = np.flatnonzero(np.isfinite(t["BRIGHTNESS_TEMP"]))
    in_moved = _in_moved_blocks(t["TIMESTAMP"], gts_rows, moving, max_gap_s, on_motion, adr.source)
    poses["moved_during_gts"] = np.isin(np.arange(len(poses)), pose_of[gts_rows][in_moved & ~moving[gts_rows]])
    keep = gts_rows[~moving[gts_rows]]
    series = _series_table(t, flags, poses["pose_id"].to_numpy(), pose_of, keep, unknown)
    series.attrs["dropped_moving"] = int(moving[gts_rows].sum())
    poses["n_gts"] = np.bincount(pose_of[keep], minlength=len(poses)) if keep.size else 0
    return series, poses


def _in_moved_blocks(ts: np.ndarray, gts_rows: np.ndarray, moving: np.ndarray, max_gap_s: float,
                     on_motion: Literal["flag", "error"], source: str) -> np.ndarray:
    """Whether each GTS sample (rows ``gts_rows``) is in a block (samples at most ``max_gap_s``
    apart) during which the rover moves; with ``on_motion="error"`` such a block is an error."""
    block = np.cumsum(np.r_[True, np.diff(ts[gts_rows]) > max_gap_s]) - 1 if gts_rows.size else gts_rows
    moved_blocks = np.unique(block[moving[gts_rows]])
    if moved_blocks.size and on_motion == "error":
        row = int(gts_rows[np.flatnonzero(moving[gts_rows])[0]])
        raise InputError(f"the rover moves during a GTS block (row {row + 1}, TIMESTAMP {ts[row]:.0f}): its "
                         "samples have no single footprint", source=source, field="ROVER_VELOCITY")
    return np.isin(block, moved_blocks)


def _series_table(t: Table, flags: Mapping[str, np.ndarray], pose_ids: np.ndarray, pose_of: np.ndarray,
                  keep: np.ndarray, unknown: Literal["bad", "good"]) -> Any:
    """The RMD rows ``keep`` as a GTS series (:func:`gts_series`' schema), each sample's
    footprint the pose it was taken at; an unknown flag fails the filter when ``unknown`` is "bad"."""
    import pandas as pd

    ts, temp = t["TIMESTAMP"], t["BRIGHTNESS_TEMP"]
    sol, ltst_s = _times(t, "LTST", LTST_LAYOUT)
    _, lmst_s = _times(t, "LMST", LMST_LAYOUT)
    bad_if = 1 if unknown == "bad" else 0

    def failed(name: str) -> np.ndarray:
        v = flags[name][keep]
        return (v == 0) | ((v < 0) & bool(bad_if))

    return pd.DataFrame({
        "footprint_id": pose_ids[pose_of[keep]] if keep.size else np.array([], object),
        "sol": sol[keep], "ltst_h": ltst_s[keep] / 3600.0, "ltst_sol": sol[keep], "lmst_s": lmst_s[keep],
        "timestamp": ts[keep], "brightness_temp_k": temp[keep],
        "uncertainty_k": np.hypot(t["BRIGHTNESS_TEMP_LONG_TERM_UNCERTAINTY"][keep],
                                  np.nan_to_num(t["BRIGHTNESS_TEMP_SHORT_TERM_UNCERTAINTY"][keep])),
        "uncertainty_long_k": t["BRIGHTNESS_TEMP_LONG_TERM_UNCERTAINTY"][keep],
        "uncertainty_short_k": t["BRIGHTNESS_TEMP_SHORT_TERM_UNCERTAINTY"][keep],
        **{name: flags[name][keep] for name in GTS_FLAGS},
        "power_anomaly": failed("asic_power_in_range"), "out_of_calibration": failed("recalibration_high_quality"),
        "shadowed": failed("no_shadow")})


def find_products(folder: str | os.PathLike[str]) -> list[tuple[Path, Path | None]]:
    """``(RMD label, ADR label or None)`` for every RMD product under ``folder`` (any depth),
    paired by product id; a PDS4 ``.xml`` is preferred to the PDS3 ``.LBL`` of the same product.

    Raises
    ------
    gisslip.errors.InputError
        No RMD product under the folder.
    """
    root = Path(folder)
    found: dict[tuple[str, str], Path] = {}
    for p in sorted(root.rglob("*")):
        if p.suffix.lower() not in (".xml", ".lbl") or not _PRODUCT.match(p.stem):
            continue
        key = product_key(p.stem)
        if key not in found or p.suffix.lower() == ".xml":
            found[key] = p
    rmds = sorted(k for k in found if k[1] == "RMD")
    if not rmds:
        raise InputError("expected REMS RMD products (RME_*RMD*.xml or .LBL) under the folder, found none",
                         source=root)
    return [(found[k], found.get((k[0], "ADR"))) for k in rmds]


def read_products(folder: str | os.PathLike[str], crs: Any, **options: Any) -> tuple[Any, Any]:
    """Every sol's GTS series and poses under ``folder`` (see :func:`gts_series`), one sol at a time.

    Products of more than one mission (two landing sites) in one folder are an error.
    """
    import geopandas as gpd
    import pandas as pd

    series, poses = [], []
    missions: dict[str, Path] = {}
    for rmd_path, adr_path in find_products(folder):
        rmd = read_rmd(rmd_path)
        missions.setdefault(_mission(rmd.label), rmd_path)
        if len(missions) > 1:
            raise InputError(f"products of two landing sites in one folder: {sorted(missions)} "
                             f"({missions[sorted(missions)[0]].name} and this one)", source=rmd_path,
                             field="INSTRUMENT_HOST_ID")
        adr = read_adr(adr_path) if adr_path is not None else None
        if adr is not None and _mission(adr.label) not in missions:
            raise InputError(f"the ADR's mission {_mission(adr.label)!r} is not its RMD's", source=adr_path,
                             field="INSTRUMENT_HOST_ID")
        s, p = gts_series(rmd, adr, crs, **options)
        series.append(s)
        poses.append(p)
    frame = pd.concat(series, ignore_index=True)
    frame.attrs["dropped_moving"] = sum(s.attrs["dropped_moving"] for s in series)
    return frame, gpd.GeoDataFrame(pd.concat(poses, ignore_index=True), crs=poses[0].crs)


def daily_extremes(rmds: Iterable[RemsRMD], *, unknown: Literal["bad", "good"] = "bad") -> Any:
    """Per sol (the LTST sol), the GTS maximum and minimum of the samples passing the paper's
    filter and the median pressure: ``sol, t_max_k, t_min_k, n_samples, pressure_pa``, the
    columns :func:`gisslip.thermal.rems.fit_rems_daily` takes (with ``ls_deg``)."""
    import pandas as pd

    rows = []
    for rmd in rmds:
        t = rmd.table
        flags = gts_flags(t)
        ok = np.isfinite(t["BRIGHTNESS_TEMP"])
        for name in ("asic_power_in_range", "recalibration_high_quality", "no_shadow"):
            ok &= (flags[name] == 1) | ((flags[name] < 0) & (unknown == "good"))
        sol, _ = _times(t, "LTST", LTST_LAYOUT)
        pressure = t["PRESSURE"] if "PRESSURE" in t.columns else np.full(len(t), np.nan)
        rows.append(pd.DataFrame({"sol": sol[ok], "t": t["BRIGHTNESS_TEMP"][ok], "p": pressure[ok]}))
    frame = pd.concat(rows, ignore_index=True) if rows else pd.DataFrame({"sol": [], "t": [], "p": []})
    agg = frame.groupby("sol").agg(t_max_k=("t", "max"), t_min_k=("t", "min"), n_samples=("t", "size"),
                                   pressure_pa=("p", "median"))
    return agg.reset_index()


def rems_footprints(poses: Any, mount: Any = None, ground: Any = None, **options: Any) -> Any:
    """The GTS footprint of every stationary pose (:func:`gisslip.footprint.gts_footprints`);
    the pose columns, ``moved_during_gts`` included, are kept."""
    from gisslip.footprint import gts_footprints

    return gts_footprints(poses, mount, ground, **options)
