"""The sample's own sols as REMS RMD and ADR products, in the PDS bundle's layout.

:func:`write_sample_products` reads the sample scene's poses, GTS observations and GTS
series back from their files and writes them as the REMS team publishes them: per pose one
RMD and one ADR product (PDS4 ``.xml`` and PDS3 ``.LBL`` labels, the table gzipped as
``.TAB.gz``, which the readers take for the ``.TAB`` the labels name), under
``rems/SOL_<first>_<last>/SOL<nnnnn>/`` as in ``msl_rems_bundle/data_calibrated/``. Only the
rows the sample needs are written (each observation's GTS samples, a row an hour for a pose
that saw nothing), with the labels' row counts to match. The values are the sample's, put
into the products' frames and clocks, the inverse of :mod:`gisslip.rems_products`:

- position: the pose's point in the scene's CRS and its elevation as ``MSL_TOPO`` metres
  from the landing site (+X north, +Y west, +Z up), :func:`crs_to_topo`;
- attitude: the grid heading as the ``MSL_LOCAL_LEVEL`` yaw (clockwise from true north,
  -180 to 180), pitch and roll as they are;
- ``BRIGHTNESS_TEMP`` the sample's; its ``uncertainty_k`` (the stated long-term uncertainty,
  :func:`gisslip.thermal.simulate.simulate_gts_series`) as the long-term uncertainty, the
  short-term one 0, so their quadrature is the sample's value exactly;
- ``GTS_CONFIDENCE_LEVEL``: the bitfield's rover shadow, out-of-calibration and power flags
  as ``no_shadow``, ``recalibration_high_quality``, ``asic_power_in_range`` (the rover still);
- clocks: a product is a mission sol (an LMST day at Gale, as REMS products are). The
  sample's LTST becomes LMST through the equation of time
  (:func:`gisslip.thermal.orbit.equation_of_time_deg`); samples whose LMST falls outside
  the sol (LTST 00:00 to the equation of time, when it is positive) are the end of the sol
  and carry the next LTST sol, as in real products. ``TIMESTAMP`` (whole seconds since noon
  1 January 2000) runs from the template's first real row at the mean sol length.
"""

from __future__ import annotations

import gzip
import os
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["crs_to_topo", "heading_to_local_level", "write_sample_products", "SAMPLE_PRODUCTS_DIR"]

#: Folder of the products inside the sample.
SAMPLE_PRODUCTS_DIR = "rems"
_DAY = 86_400.0  # local Mars seconds in a sol


def crs_to_topo(x: Any, y: Any, elevation_m: Any, crs: Any, site: Any = None) -> np.ndarray:
    """Points of ``crs`` with their elevations as ``MSL_TOPO`` offsets ``(n, 3)`` (north, west,
    up metres from the landing site): the inverse of :func:`gisslip.rems_products.topo_to_crs`.

    >>> from gisslip.rems_products import topo_to_crs
    >>> from gisslip.crs import local_equirectangular
    >>> crs = local_equirectangular(137.4, -4.6)
    >>> e, n, z, _, _ = topo_to_crs([-2500.0], [1200.0], [30.0], crs)
    >>> crs_to_topo(e, n, z, crs).round(4).tolist()
    [[-2500.0, 1200.0, 30.0]]
    """
    from gisslip.crs import to_lonlat
    from gisslip.rems_products import LANDING_SITES

    site = LANDING_SITES["MSL"] if site is None else site
    lon, lat = (np.radians(np.asarray(v, float)) for v in to_lonlat(np.asarray(x, float), np.asarray(y, float), crs))
    ray = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], axis=-1)
    origin = np.array([site.x_m, site.y_m, site.z_m])
    target = np.asarray(elevation_m, float) - site.elevation_m + site.height_m(origin)
    r = np.full(ray.shape[:-1], np.linalg.norm(origin))
    for _ in range(4):  # iterations, not rows: the height grows with r at nearly 1 m per m
        r = r + target - site.height_m(ray * r[..., None])
    return np.asarray((ray * r[..., None] - origin) @ site.axes().T)


def heading_to_local_level(x: Any, y: Any, heading_deg: Any, crs: Any) -> np.ndarray:
    """Grid headings (clockwise from the grid north of ``crs``) as ``MSL_LOCAL_LEVEL`` yaw,
    clockwise from true north in (-180, 180]: the inverse of
    :func:`gisslip.rems_products.local_level_to_pose`."""
    from gisslip.crs import to_lonlat
    from gisslip.rems_products import local_level_to_pose

    lon, lat = to_lonlat(np.asarray(x, float), np.asarray(y, float), crs)
    grid = np.asarray(heading_deg, float)
    yaw = grid.copy()
    for _ in range(3):  # grid north turns from true north by a smooth angle: converges at once
        err = (local_level_to_pose(lon, lat, yaw, crs) - grid + 180.0) % 360.0 - 180.0
        yaw = yaw - err
    return 180.0 - (180.0 - yaw) % 360.0


def _clock(sol: np.ndarray, ltst_h: np.ndarray, anchor: tuple[float, float]) -> dict[str, np.ndarray]:
    """TIMESTAMP, LMST (sol, s) and LTST (sol, s) of samples on mission sols at LTST hours."""
    from gisslip.thermal.orbit import SOL_S, equation_of_time_deg, msd_from_jd_tt

    ts0, lmst0 = anchor
    ltst = np.minimum(np.rint(ltst_h * 3600.0), _DAY - 1)
    lmst = sol * _DAY + ltst
    for _ in range(3):  # the equation of time changes by seconds a sol: two passes settle it
        ts = ts0 + (lmst - lmst0) * SOL_S / _DAY
        eot = equation_of_time_deg(msd_from_jd_tt(2_451_545.0 + ts / 86_400.0)) / 15.0 * 3600.0
        within = ltst - eot
        lmst = sol * _DAY + within % _DAY
    ltst_sol = sol - np.floor(within / _DAY).astype(np.int64)
    ticks = np.rint(lmst * 1000.0).astype(np.int64)
    lmst_sol, lmst_ms = np.divmod(ticks, 86_400_000)
    return {"ts": np.rint(ts0 + (lmst - lmst0) * SOL_S / _DAY), "lmst_sol": lmst_sol, "lmst_s": lmst_ms / 1000.0,
            "ltst_sol": ltst_sol, "ltst_s": ltst}


def _flags(confidence: np.ndarray) -> np.ndarray:
    """The sample's bitfield (1 shadow, 2 out of calibration, 4 power) as REMS's four characters."""
    c = np.asarray(confidence, np.int64)
    chars = np.stack([(c & 4) == 0, (c & 2) == 0, np.ones(len(c), bool), (c & 1) == 0], axis=1)
    return (chars.astype(np.uint8) + 48).view("S4").ravel()


def _product(templates: Any, sol: int, k: int, rows: dict[str, np.ndarray], pose: Any, crs: Any) -> Any:
    """One pose's RMD and ADR records (rows sorted by LMST within the sol)."""
    from gisslip.pds_table import write_table_bytes
    from gisslip.rems_products import LMST_LAYOUT, LTST_LAYOUT, format_sol_time
    from gisslip.samplegen_rems import SyntheticSol

    order = np.argsort(rows["ts"], kind="stable")
    rows = {name: v[order] for name, v in rows.items()}
    n = len(order)
    times = {"TIMESTAMP": rows["ts"],
             "LMST": format_sol_time(rows["lmst_sol"], rows["lmst_s"], LMST_LAYOUT).view(f"S{len(LMST_LAYOUT)}"),
             "LTST": format_sol_time(rows["ltst_sol"], rows["ltst_s"], LTST_LAYOUT).view(f"S{len(LTST_LAYOUT)}")}
    rt, gt = templates.rmd_label.table(0), templates.adr_label.tables[1]
    rmd = write_table_bytes({**times, "BRIGHTNESS_TEMP": rows["temp"], "GTS_CONFIDENCE_LEVEL": rows["flags"],
                             "BRIGHTNESS_TEMP_LONG_TERM_UNCERTAINTY": rows["u"],
                             "BRIGHTNESS_TEMP_SHORT_TERM_UNCERTAINTY": np.where(np.isfinite(rows["temp"]), 0.0,
                                                                                np.nan)},
                            rt, bytes(templates.rmd_rows[min(10, len(templates.rmd_rows) - 1)]), rows=n)
    topo = crs_to_topo([pose["x"]], [pose["y"]], [pose["z"]], crs)[0]
    yaw = heading_to_local_level([pose["x"]], [pose["y"]], [pose["yaw_deg"]], crs)[0]
    geo = write_table_bytes({**times, "ROVER_POSITION_X": topo[0], "ROVER_POSITION_Y": topo[1],
                             "ROVER_POSITION_Z": topo[2], "ROVER_VELOCITY": 0.0, "ROVER_YAW": yaw,
                             "ROVER_PITCH": float(pose["pitch_deg"]), "ROVER_ROLL": float(pose["roll_deg"])},
                            gt, bytes(templates.adr_rows[0]), rows=n)
    corrections = np.frombuffer(templates.adr_corrections, np.uint8).reshape(1, -1)
    sclk = int(rows["ts"][0]) - 65
    return SyntheticSol(sol=sol, rmd=rmd, adr=np.concatenate([corrections, geo]),
                        product_id=f"RME_{sclk:09d}RMD{sol:04d}{k:07d}_______P1")


def _gzip_tables(folder: Path, product_id: str) -> None:
    from gisslip._atomic import atomic_path

    for kind in ("RMD", "ADR"):
        table = folder / f"{product_id.replace('RMD', kind)}.TAB"
        with atomic_path(folder / f"{table.name}.gz") as tmp:
            Path(tmp).write_bytes(gzip.compress(table.read_bytes(), compresslevel=9, mtime=0))
        table.unlink()


def _pose_rows(sol: int, series: Any, anchor: tuple[float, float]) -> dict[str, np.ndarray]:
    """A pose's rows: its GTS samples, or (none) one row an hour with no brightness temperature."""
    if len(series):
        ltst_h = series["ltst_h"].to_numpy(float)
        temp, u = series["brightness_temp_k"].to_numpy(float), series["uncertainty_k"].to_numpy(float)
        flags = _flags(series["confidence"].to_numpy())
    else:
        ltst_h, temp, u = np.arange(24.0) + 0.5, np.full(24, np.nan), np.full(24, np.nan)
        flags = np.full(24, b"XXXX", dtype="S4")
    clock = _clock(np.full(len(ltst_h), sol, np.int64), ltst_h, anchor)
    return {**clock, "temp": temp, "u": u, "flags": flags}


def write_sample_products(sample_dir: str | os.PathLike[str], templates_dir: str | os.PathLike[str] | None = None
                          ) -> list[Path]:
    """Write the sample's sols as RMD and ADR products under ``sample_dir/rems`` (see the
    module notes); returns the RMD PDS4 labels written, in sol order. Products there that
    this build did not write (an earlier build's, of other sols) are removed.

    ``templates_dir`` holds sol 4803's real labels and rows (default: the repository's
    ``tests/data/pds/rems``; :func:`gisslip.samplegen_rems.sample_templates`).
    """

    from gisslip.pds_table import field_bytes
    from gisslip.rems_products import LMST_LAYOUT, parse_sol_time
    from gisslip.samplegen_rems import sample_templates, write_products
    from gisslip.scene import Scene

    sample = Path(sample_dir)
    default = Path(__file__).resolve().parents[1] / "tests" / "data" / "pds" / "rems"
    templates = sample_templates(default if templates_dir is None else templates_dir)
    first = templates.rmd_rows[:1]
    lsol, lsec = parse_sol_time(field_bytes(first, templates.rmd_label.table(0).field("LMST")), LMST_LAYOUT)
    anchor = (templates.first_timestamp, float(lsol[0]) * _DAY + float(lsec[0]))
    scene = Scene.open(sample)
    layers: dict[str, Any] = {name: scene[name] for name in ("poses", "gts_footprints", "gts_series")}
    poses, crs, series = layers["poses"].data, scene.crs, layers["gts_series"].data
    seen = layers["gts_footprints"].data[["footprint_id", "pose_id"]]
    by_pose = dict(zip(seen["pose_id"], seen["footprint_id"], strict=True))
    groups = dict(tuple(series.groupby("footprint_id")))
    written, index = [], poses.groupby("sol").cumcount()  # a second pose on a sol: product ...0000001
    for i, pose in poses.sort_values(["sol", "pose_id"], kind="stable").iterrows():  # poses, not rows: ~100
        sol = int(pose["sol"])
        obs = groups.get(by_pose.get(pose["pose_id"], None), series.iloc[:0])
        day = _product(templates, sol, int(index[i]), _pose_rows(sol, obs, anchor), pose, crs)
        lo = sol // 100 * 100
        folder = sample / SAMPLE_PRODUCTS_DIR / f"SOL_{lo:05d}_{lo + 99:05d}" / f"SOL{sol:05d}"
        rmd_label, _ = write_products(folder, templates, day)
        _gzip_tables(folder, day.product_id)
        written.append(rmd_label)
    _remove_stale(sample / SAMPLE_PRODUCTS_DIR, written)
    return written


def _remove_stale(root: Path, written: list[Path]) -> None:
    """Products of an earlier build that this one did not write (another seed's ids) go:
    ``init --rems`` would read every product under the folder."""
    keep = {p.stem.replace("RMD", kind) for p in written for kind in ("RMD", "ADR")}
    for p in root.glob("SOL_*/SOL*/RME_*"):
        if p.name.split(".")[0] not in keep:
            p.unlink()
