"""The sample scene: Curiosity's real path through the sols 500-1000 sand sites, with
synthetic layers made around it by a seeded, deterministic generator.

What is real: the traverse geometry and elevations (MMGIS traverse, sample_data/source/), the site
names, sols, sample counts, maximum slopes and slips and TI of the paper's Table I.
Everything else is made here (``sample_data/README.md`` says how), from one seed:

* DTM (2 m/px): a smooth surface through the traverse's own elevations plus multi-scale
  noise that fades out within ~15 m of the path (so the DTM agrees with the traverse).
* terrain classes (six SPOC-G-like classes) from smooth random fields, with a sand patch
  at each Table I site and a few elsewhere (away from the path).
* fine TI and albedo by class; each site's sand TI is calibrated so that the matched GTS
  footprints average the site's Table I GTS TI.
* THEMIS-like TI at 100 m/px: the 100 m area mean of the fine TI through a linear
  retrieval bias (orbital TI is on another scale, as the paper found) and a smooth
  regional term calibrated so each site's pixels average its Table I THEMIS TI; small sand
  patches read high from orbit, as at Moosilauke Valley.
* poses at the end of each drive of the real path (yaw from the path, pitch/roll from the
  DTM) and extra parking poses inside each site, in MSL waypoint format (IAU_2015:49910).
* GTS footprints cast onto the DTM, a full diurnal GTS series for each made with gisslip's
  thermal model from the true TI and albedo under the footprint, with noise and artefacts.
* drives: each site's Table I count of VO drives in sand with slope and slip drawn from two
  true monotone slip curves (loose sand below the TI threshold, compact above) plus a site
  effect that reproduces the site's maximum slip; drives that fail the paper's filters;
  drives on other classes; and "Moonlight Valley", sand with no GTS footprint nearby.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import shapely
from scipy import ndimage

from gisslip.crs import DEFAULT_PROJECTED, from_lonlat, local_equirectangular, to_lonlat
from gisslip.errors import InputError
from gisslip.overwrite import refuse_overwrite
from gisslip.progress import bar

__all__ = ["SampleConfig", "SiteSpec", "TABLE_I", "build_sample", "loose_slip_pct", "compact_slip_pct"]


@dataclasses.dataclass(frozen=True)
class SiteSpec:
    """One row of the paper's Table I (sol, samples, max slope deg, max slip %, TI_GTS, TI_THEMIS)."""

    name: str
    sol: int
    n: int
    slope_max_deg: float
    slip_max_pct: float
    ti_gts: float
    ti_themis: float
    patch_radius_m: float

    @property
    def key(self) -> str:
        return f"{self.name} {self.sol}"


#: Table I of the paper, with the radius of each synthetic sand patch (m).
TABLE_I = (
    SiteSpec("Moosilauke Valley", 672, 4, 3.5, 79.7, 20, 451, 36.0),
    SiteSpec("Hidden Valley", 709, 50, 7.4, 80.7, 31, 413, 70.0),
    SiteSpec("Logans Pass", 983, 4, 9.6, 75.2, 47, 438, 40.0),
    SiteSpec("Logans Pass", 978, 4, 8.2, 59.8, 51, 400, 40.0),
    SiteSpec("Jubilee Pass", 747, 5, 8.4, 15.4, 88, 467, 40.0),
    SiteSpec("Ripple Crossing", 683, 11, 8.4, 47.9, 107, 456, 45.0),
    SiteSpec("Dingo Gap", 528, 13, 13.9, 46.4, 108, 478, 45.0),
    SiteSpec("Ripple Crossing", 606, 23, 8.1, 33.3, 109, 483, 50.0),
    SiteSpec("Artists Drive", 923, 21, 16.4, 83.4, 143, 456, 50.0),
)
#: Sand with no GTS footprint of its own within reach (left out, as in the paper).
MOONLIGHT = SiteSpec("Moonlight Valley", 820, 6, 6.0, 60.0, 40, 440, 7.0)

# Terrain class values (layers.rasters.TERRAIN_CLASSES).
SAND, SMOOTH, ROUGH, SMALL_ROCKS, BEDROCK, BIG_ROCKS = 1, 2, 3, 4, 5, 6
CLASS_TI = {SAND: 150.0, SMOOTH: 300.0, ROUGH: 380.0, SMALL_ROCKS: 480.0, BEDROCK: 850.0, BIG_ROCKS: 1100.0}
CLASS_ALBEDO = {SAND: 0.22, SMOOTH: 0.25, ROUGH: 0.24, SMALL_ROCKS: 0.21, BEDROCK: 0.18, BIG_ROCKS: 0.17}
CLASS_BRIGHTNESS = {SAND: 170, SMOOTH: 150, ROUGH: 130, SMALL_ROCKS: 110, BEDROCK: 95, BIG_ROCKS: 70}


@dataclasses.dataclass(frozen=True)
class SampleConfig:
    """Settings of the sample-scene generator (defaults build ``sample_data/``).

    Parameters
    ----------
    seed : int
        Seed of every random number.
    odometry_km : (float, float)
        The stretch of the real traverse used, km of cumulative path length.
    sol_range : (int, int)
        Sols assigned to the stretch's start and end (linear in path length).
    res_m : float
        DTM, ortho, class and fine-TI grid spacing, m.
    themis_res_m : float
        THEMIS-like TI grid spacing, m.
    margin_m : float
        Grid margin around the path, m.
    ti_threshold : float
        True TI separating loose from compact sand, J m^-2 K^-1 s^-1/2 (the paper learned 69).
    orbital_offset, orbital_gain : float
        Linear retrieval bias of the orbital TI: ``a + b * (100 m mean of fine TI)``.
    series_rate_hz : float
        GTS sampling rate inside each hourly block, Hz (1 Hz on Curiosity; lower keeps the
        sample small).
    footprint_every : int
        One GTS observation (a full diurnal series) every this many drive-end poses.
    match_distance_m : float
        Largest distance at which a drive may take a footprint's TI (the matching step's default).
    """

    seed: int = 20170529
    odometry_km: tuple[float, float] = (5.0, 11.0)
    sol_range: tuple[int, int] = (500, 1000)
    res_m: float = 2.0
    themis_res_m: float = 100.0
    margin_m: float = 200.0
    ti_threshold: float = 69.0
    orbital_offset: float = 380.0
    orbital_gain: float = 0.2
    tau: float = 0.6
    series_rate_hz: float = 0.2
    footprint_every: int = 3
    match_distance_m: float = 100.0


def loose_slip_pct(slope_deg: Any) -> np.ndarray:
    """True slip of loose (low-TI) sand, percent: rises steeply and saturates near 80 %."""
    s = np.asarray(slope_deg, float)
    return 80.0 * (1.0 - np.exp(-(s + 2.0) / 3.0))


def compact_slip_pct(slope_deg: Any) -> np.ndarray:
    """True slip of compact (high-TI) sand, percent: low at small slopes, rising with slope."""
    s = np.asarray(slope_deg, float)
    return 3.0 + 2.0 * s + 0.16 * s * np.abs(s)


def _smooth_noise(rng: np.random.Generator, shape, scale_px: float) -> np.ndarray:
    field = ndimage.gaussian_filter(rng.standard_normal(shape), scale_px, mode="reflect")
    return field / (field.std() + 1e-12)


def _path_segment(traverse_path: Path, config: SampleConfig):
    from gisslip.layer import get_plugin

    trav = get_plugin("traverse").open(traverse_path).data
    cum = np.cumsum(trav["length_m"].to_numpy())
    lo, hi = (1000.0 * k for k in config.odometry_km)
    keep = (cum > lo) & (cum - trav["length_m"].to_numpy() < hi)
    seg = trav[keep].copy()
    if len(seg) < 10:
        raise InputError(f"the odometry range {config.odometry_km} km selects {len(seg)} drives", source=traverse_path)
    seg["odometry_m"] = cum[keep]
    s0, s1 = config.sol_range
    frac = (seg["odometry_m"] - seg["odometry_m"].iloc[0]) / (seg["odometry_m"].iloc[-1] - seg["odometry_m"].iloc[0])
    seg["sol"] = np.round(s0 + frac * (s1 - s0)).astype(int)
    return seg


def _densify(coords: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every ``step`` metres along a polyline, and their path distance."""
    seg = np.hypot(*np.diff(coords[:, :2], axis=0).T)
    dist = np.r_[0.0, np.cumsum(seg)]
    s = np.arange(0.0, dist[-1], step)
    pts = np.column_stack([np.interp(s, dist, coords[:, k]) for k in range(coords.shape[1])])
    return pts, s


#: Files :func:`build_sample` writes into its folder.
SAMPLE_FILES = ("dtm.tif", "ortho.tif", "terrain_classes.tif", "themis_ti.tif", "truth_ti.tif", "traverse.geojson",
                "poses.csv", "gts_footprints.gpkg", "gts_series.csv.gz", "drives.gpkg", "truth.json", "scene.toml")


def build_sample(out_dir: str | os.PathLike[str], traverse_path: str | os.PathLike[str], *,
                 config: SampleConfig = SampleConfig()) -> Path:
    """Build the sample scene into ``out_dir`` (deterministic for a given config).

    Returns the folder; it holds ``scene.toml`` so :meth:`gisslip.Scene.open` reads it.
    """
    from rasterio.transform import from_origin

    from gisslip.footprint import gts_footprints
    from gisslip.layer import cells_in_polygons
    from gisslip.match import drive_midpoints
    from gisslip.raster_io import write_raster
    from gisslip.scene import write_manifest
    from gisslip.thermal.orbit import ls_from_msl_sol
    from gisslip.thermal.simulate import simulate_gts_series
    from gisslip.vector_io import write_csv, write_vector

    out = Path(out_dir)
    refuse_overwrite([out / name for name in SAMPLE_FILES], {"traverse": traverse_path})
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(config.seed)
    progress = bar(desc="sample scene", total=8, unit="step")

    # --- the real path, in a local equirectangular CRS centred on it ---------------------------
    seg = _path_segment(Path(traverse_path), config)
    lon0, lat0 = (float(v) for v in seg.geometry.union_all().centroid.coords[0][:2])
    crs = local_equirectangular(round(lon0, 3), round(lat0, 3))
    seg_local = seg.to_crs(crs)
    verts = shapely.get_coordinates(seg_local.geometry.values, include_z=True)
    path_pts, path_s = _densify(verts, 0.5)
    b = seg_local.total_bounds
    tr = config.themis_res_m
    x0 = math.floor((b[0] - config.margin_m) / tr) * tr
    y1 = math.ceil((b[3] + config.margin_m) / tr) * tr
    x1 = math.ceil((b[2] + config.margin_m) / tr) * tr
    y0 = math.floor((b[1] - config.margin_m) / tr) * tr
    res = config.res_m
    ncol, nrow = int(round((x1 - x0) / res)), int(round((y1 - y0) / res))
    transform = from_origin(x0, y1, res, res)
    xs = x0 + (np.arange(ncol) + 0.5) * res
    ys = y1 - (np.arange(nrow) + 0.5) * res
    progress.update()

    # --- DTM: smooth through the path's elevations, noise away from it ---------------------------
    # The regional surface: a plane fitted to the path's elevations, plus their residual
    # as a Gaussian-weighted mean (150 m kernel) that fades to the quadratic away from the
    # path, on a 20 m grid: smooth everywhere, no triangulation creases or Voronoi ridges,
    # and no curvature extrapolated beyond the path.
    from scipy.interpolate import RegularGridInterpolator

    coarse = 20.0
    cx = np.arange(x0, x1 + coarse, coarse)
    cy = np.arange(y0, y1 + coarse, coarse)
    CX, CY = np.meshgrid(cx, cy)
    sub = path_pts[:: max(1, int(10 / 0.5))]
    def plane(x, y):
        return np.stack([np.ones_like(x), (x - x0) / 1000.0, (y - y0) / 1000.0], -1)

    coef, *_ = np.linalg.lstsq(plane(sub[:, 0], sub[:, 1]), sub[:, 2], rcond=None)
    d2 = (CX.ravel()[:, None] - sub[None, :, 0]) ** 2 + (CY.ravel()[:, None] - sub[None, :, 1]) ** 2
    w = np.exp(-0.5 * d2 / 150.0**2)
    den = w.sum(1)
    resid_path = sub[:, 2] - plane(sub[:, 0], sub[:, 1]) @ coef
    base = (plane(CX.ravel(), CY.ravel()) @ coef + (w @ resid_path) / np.maximum(den, 0.2 * den.max())).reshape(CX.shape)
    interp = RegularGridInterpolator((cy, cx), base, bounds_error=False, fill_value=None)
    XX, YY = np.meshgrid(xs, ys)
    dtm = interp((YY, XX))
    path_mask = np.zeros((nrow, ncol), bool)
    pr = np.clip(((y1 - path_pts[:, 1]) / res).astype(int), 0, nrow - 1)
    pc = np.clip(((path_pts[:, 0] - x0) / res).astype(int), 0, ncol - 1)
    path_mask[pr, pc] = True
    dist_path = ndimage.distance_transform_edt(~path_mask) * res
    fade = 1.0 - np.exp(-0.5 * (dist_path / 15.0) ** 2)
    dtm = dtm + 4.0 * _smooth_noise(rng, (nrow, ncol), 100.0) + 1.2 * _smooth_noise(rng, (nrow, ncol), 20.0) \
        + fade * 0.35 * _smooth_noise(rng, (nrow, ncol), 4.0)
    # pass through the path's own elevations: the residual on path cells, spread as a local
    # Gaussian-weighted mean (smooth everywhere, fading away from the path), coarse then fine
    z_sum = np.zeros((nrow, ncol))
    z_n = np.zeros((nrow, ncol))
    np.add.at(z_sum, (pr, pc), path_pts[:, 2])
    np.add.at(z_n, (pr, pc), 1.0)
    z_path = z_sum / np.maximum(z_n, 1)
    for sigma_px in (15.0, 4.0, 1.5):
        resid = np.where(path_mask, z_path - dtm, 0.0)
        num = ndimage.gaussian_filter(resid, sigma_px)
        den = ndimage.gaussian_filter(path_mask.astype(float), sigma_px)
        dtm = dtm + num / np.maximum(den, 0.2 * den.max())
    progress.update()

    # --- terrain classes ---------------------------------------------------------------------------
    f1, f2 = _smooth_noise(rng, (nrow, ncol), 40.0), _smooth_noise(rng, (nrow, ncol), 12.0)
    classes = np.full((nrow, ncol), SMOOTH, np.uint8)
    classes[f1 > 0.3] = ROUGH
    classes[(f1 > 0.9) & (f2 > -0.2)] = SMALL_ROCKS
    classes[f1 < -0.6] = BEDROCK
    classes[(f1 < -1.2) & (f2 > 0.8)] = BIG_ROCKS
    site_rows = []
    for spec in (*TABLE_I, MOONLIGHT):
        frac = (spec.sol - config.sol_range[0]) / (config.sol_range[1] - config.sol_range[0])
        s_at = frac * path_s[-1]
        i = int(np.clip(np.searchsorted(path_s, s_at), 0, len(path_s) - 1))
        site_rows.append({"spec": spec, "s": float(path_s[i]), "x": path_pts[i, 0], "y": path_pts[i, 1]})
    # Each site's sand patch: an ellipse elongated along the path and pushed to its right, where
    # the GTS looks (4 o'clock), so parking poses see sand. Overlapping patches (Logans Pass,
    # visited on sols 978 and 983) are split between their sites by nearest centre.
    patch_id = np.zeros((nrow, ncol), np.int16)  # 1 + site index inside a site patch
    best = np.full((nrow, ncol), np.inf)
    for k, row in enumerate(site_rows):
        spec = row["spec"]
        i = int(np.searchsorted(path_s, row["s"]))
        j0, j1 = max(i - 20, 0), min(i + 20, len(path_pts) - 1)
        heading = math.atan2(path_pts[j1, 0] - path_pts[j0, 0], path_pts[j1, 1] - path_pts[j0, 1])
        row["heading"] = heading
        r = spec.patch_radius_m
        shift = 0.45 * r  # to the right of the path
        cx_, cy_ = row["x"] + shift * math.cos(heading), row["y"] - shift * math.sin(heading)
        u = (XX - cx_) * math.sin(heading) + (YY - cy_) * math.cos(heading)
        v = (XX - cx_) * math.cos(heading) - (YY - cy_) * math.sin(heading)
        wobble = 1.0 + 0.12 * _smooth_noise(np.random.default_rng(config.seed + k), (nrow, ncol), 6.0)
        q = (u / (1.4 * r)) ** 2 + (v / r) ** 2
        inside = q <= wobble
        classes[inside] = SAND
        closer = inside & (q < best)
        patch_id[closer] = k + 1
        best[closer] = q[closer]
    # a few sand patches well away from the path (risk maps have sand to show off-path)
    far_sand = (_smooth_noise(rng, (nrow, ncol), 15.0) > 2.0) & (dist_path > 60.0)
    moon = site_rows[-1]
    far_sand &= np.hypot(XX - moon["x"], YY - moon["y"]) > 200.0
    classes[far_sand] = SAND
    progress.update()

    # --- fine TI and albedo --------------------------------------------------------------------------
    lut_ti = np.zeros(7)
    lut_alb = np.zeros(7)
    for c in CLASS_TI:
        lut_ti[c], lut_alb[c] = CLASS_TI[c], CLASS_ALBEDO[c]
    variation = np.exp(0.12 * _smooth_noise(rng, (nrow, ncol), 25.0))
    unit = variation ** 0.25  # sand varies less (+/- 3 %) than the rest
    ti_base = lut_ti[classes] * variation
    albedo = np.clip(lut_alb[classes] + 0.015 * _smooth_noise(rng, (nrow, ncol), 25.0), 0.08, 0.45)
    site_ti = np.array([row["spec"].ti_gts for row in site_rows], float)

    def fine_ti(site_values):
        ti = ti_base.copy()
        m = patch_id > 0
        ti[m] = site_values[patch_id[m] - 1] * unit[m]
        return ti

    # --- poses: drive ends of the real path, plus parking poses inside each site --------------------
    end_xyz = np.array([shapely.get_coordinates(g, include_z=True)[-1] for g in seg_local.geometry.values])
    end_s = np.interp(np.arange(len(end_xyz)), np.arange(len(end_xyz)),
                      [path_s[np.argmin(np.hypot(*(path_pts[:, :2] - p[:2]).T))] for p in end_xyz])
    # Drive-end poses away from the sites (a site's own parking poses observe it: the rover
    # stops in sand to study it), plus parking poses inside each site.
    end_sol = seg["sol"].to_numpy()
    near_site = np.zeros(len(end_s), bool)
    for row in site_rows[:-1]:
        near_site |= np.abs(end_s - row["s"]) < 2.5 * row["spec"].patch_radius_m
    pose_s = list(end_s[~near_site][:: config.footprint_every])
    pose_sol = list(end_sol[~near_site][:: config.footprint_every])
    for row in site_rows[:-1]:  # Moonlight Valley gets no parking poses
        for k, ds in enumerate(np.linspace(-0.7, 0.7, 6) * row["spec"].patch_radius_m):
            pose_s.append(row["s"] + ds)
            pose_sol.append(row["spec"].sol - 2 + k)
    pose_s, pose_sol = np.asarray(pose_s), np.asarray(pose_sol)
    order = np.argsort(pose_sol, kind="stable")
    pose_s, pose_sol = pose_s[order], pose_sol[order]
    px, py = np.interp(pose_s, path_s, path_pts[:, 0]), np.interp(pose_s, path_s, path_pts[:, 1])
    ahead_x = np.interp(pose_s + 3.0, path_s, path_pts[:, 0])
    ahead_y = np.interp(pose_s + 3.0, path_s, path_pts[:, 1])
    behind_x = np.interp(pose_s - 3.0, path_s, path_pts[:, 0])
    behind_y = np.interp(pose_s - 3.0, path_s, path_pts[:, 1])
    yaw = np.degrees(np.arctan2(ahead_x - behind_x, ahead_y - behind_y)) % 360.0
    gy, gx = np.gradient(ndimage.gaussian_filter(dtm, 1.5 / res), res)
    gy = -gy  # rows run south
    rr = np.clip(((y1 - py) / res).astype(int), 0, nrow - 1)
    cc = np.clip(((px - x0) / res).astype(int), 0, ncol - 1)
    yr = np.radians(yaw)
    along = gx[rr, cc] * np.sin(yr) + gy[rr, cc] * np.cos(yr)
    right = gx[rr, cc] * np.cos(yr) - gy[rr, cc] * np.sin(yr)
    pitch = np.degrees(np.arctan(along))
    roll = -np.degrees(np.arctan(right))
    pz = dtm[rr, cc]
    progress.update()

    # --- footprints on the DTM ---------------------------------------------------------------------
    import geopandas as gpd

    dtm_path = write_raster(out / "dtm.tif", dtm.astype(np.float32), transform=transform, crs=crs, nodata=-3.4e38,
                            plugin="hirise_dtm", descriptions=["elevation"], units=["m"])
    poses = gpd.GeoDataFrame({"pose_id": np.arange(len(px)), "sol": pose_sol, "x": px, "y": py, "z": pz,
                              "yaw_deg": yaw, "pitch_deg": pitch, "roll_deg": roll},
                             geometry=shapely.points(px, py), crs=crs)
    fp = gts_footprints(poses, ground=dtm_path)
    fp.insert(0, "footprint_id", np.arange(len(fp)))
    poly_i, cr, cc2 = cells_in_polygons(transform, (nrow, ncol), fp.geometry.values)
    counts = np.bincount(poly_i, minlength=len(fp)).astype(float)

    def zonal_mean(arr):
        return np.bincount(poly_i, weights=arr[cr, cc2], minlength=len(fp)) / np.maximum(counts, 1)

    class_counts = np.stack([np.bincount(poly_i, weights=(classes[cr, cc2] == c), minlength=len(fp))
                             for c in range(1, 7)], 1)
    fp["terrain_class"] = 1 + np.argmax(class_counts, 1)
    fp["sand_fraction"] = class_counts[:, 0] / np.maximum(counts, 1)
    # The rover observes a sand site from inside it: near a site, keep only observations that
    # see mostly one kind of ground (the synthetic mission plans its GTS looks well).
    cxy = np.c_[shapely.get_x(fp.geometry.centroid.values), shapely.get_y(fp.geometry.centroid.values)]
    near = np.zeros(len(fp), bool)
    for row in site_rows[:-1]:
        near |= np.hypot(cxy[:, 0] - row["x"], cxy[:, 1] - row["y"]) < 2.5 * row["spec"].patch_radius_m
    ambiguous = near & (fp["sand_fraction"].to_numpy() > 0.2) & (fp["sand_fraction"].to_numpy() < 0.95)
    fp = fp[~ambiguous].reset_index(drop=True)
    fp["footprint_id"] = np.arange(len(fp))
    poly_i, cr, cc2 = cells_in_polygons(transform, (nrow, ncol), fp.geometry.values)
    counts = np.bincount(poly_i, minlength=len(fp)).astype(float)
    progress.update()

    # --- drives -------------------------------------------------------------------------------------
    drive_rows = []

    def add_drive(s_mid, length, spec_key, sol, slope, slip, wheels, kind):
        s0, s1 = s_mid - length / 2, s_mid + length / 2
        xa, ya = np.interp(s0, path_s, path_pts[:, 0]), np.interp(s0, path_s, path_pts[:, 1])
        xb, yb = np.interp(s1, path_s, path_pts[:, 0]), np.interp(s1, path_s, path_pts[:, 1])
        drive_rows.append({"site": spec_key, "sol": int(sol), "slope_deg": round(float(slope), 2),
                           "slip_pct": round(float(np.clip(slip, -100, 100)), 2), "length_m": round(float(length), 3),
                           "heading_deg": round(math.degrees(math.atan2(xb - xa, yb - ya)) % 360.0, 2),
                           "wheels_on_sand": int(wheels), "kind": kind, "geometry": shapely.LineString([(xa, ya), (xb, yb)])})

    site_slopes = {}
    for k, row in enumerate(site_rows):
        spec = row["spec"]
        r = np.random.default_rng(config.seed + 100 + k)
        slopes = r.uniform(-0.25 * spec.slope_max_deg, spec.slope_max_deg, spec.n)
        slopes[np.argmax(slopes)] = spec.slope_max_deg
        site_slopes[k] = slopes
        s_mid = row["s"] + r.uniform(-0.8, 0.8, spec.n) * spec.patch_radius_m * 1.2
        length = r.uniform(0.5, 1.0, spec.n)
        row.update(slopes=slopes, s_mid=s_mid, length=length, noise=r.normal(0.0, 5.0, spec.n))
        # drives that the paper's filters remove: short, or fewer than four wheels on sand
        for j in range(2):
            add_drive(row["s"] + r.uniform(-0.5, 0.5) * spec.patch_radius_m, r.uniform(0.1, 0.45), spec.key,
                      spec.sol, r.uniform(0, spec.slope_max_deg), r.uniform(0, 30), 6, "filtered_short")
            add_drive(row["s"] + r.uniform(-0.5, 0.5) * spec.patch_radius_m, r.uniform(0.5, 1.0), spec.key,
                      spec.sol, r.uniform(0, spec.slope_max_deg), r.uniform(0, 30), int(r.integers(1, 4)),
                      "filtered_wheels")

    # --- calibrate each site's sand TI so its matched footprints average Table I's TI_GTS --------
    sand_fp = fp["terrain_class"].to_numpy() == SAND
    fp_xy = np.c_[shapely.get_x(fp.geometry.centroid.values), shapely.get_y(fp.geometry.centroid.values)]

    def matched_footprints(row):
        xm = np.interp(row["s_mid"], path_s, path_pts[:, 0])
        ym = np.interp(row["s_mid"], path_s, path_pts[:, 1])
        pts = shapely.points(xm, ym)
        cand = np.flatnonzero(sand_fp)
        d = shapely.distance(pts[:, None], np.asarray(fp.geometry.values)[cand][None, :])
        best = np.argmin(d, 1)
        ok = d[np.arange(len(pts)), best] <= config.match_distance_m
        return cand[best], ok

    # footprint TI = A + B * t_s over the footprints a site's drives match (A: cells outside the
    # site's patch, B: the site's patch cells per unit sand TI), so t_s is one linear solve.
    for k, row in enumerate(site_rows[:-1]):
        idx, ok = matched_footprints(row)
        # the footprints a site's drives match must see sand of the site's own kind (loose or
        # compact), else its calibration (and the demo's threshold) would be meaningless
        loose = row["spec"].ti_gts < config.ti_threshold
        kind = np.array([-1] + [int(r["spec"].ti_gts < config.ti_threshold) for r in site_rows])[patch_id[cr, cc2]]
        same_kind = np.bincount(poly_i, weights=kind == int(loose), minlength=len(fp)) / np.maximum(counts, 1) > 0.9
        if not ok.any() or not same_kind[idx[ok]].all():
            raise InputError(f"site {row['spec'].key}: its drives match GTS footprints that do not see its own "
                             "kind of sand; widen its patch", source="sample generator", field="patch_radius_m")
        in_patch = patch_id == k + 1
        others = site_ti.copy()
        others[k] = 0.0
        a = zonal_mean(fine_ti(others))[idx[ok]].mean()
        b = zonal_mean(np.where(in_patch, unit, 0.0))[idx[ok]].mean()
        solved = (row["spec"].ti_gts - a) / b if b > 0.05 else row["spec"].ti_gts
        # stay on the site's own side of the threshold (its kind of sand decides its slip)
        lo, hi = (0.5 * row["spec"].ti_gts, 0.9 * config.ti_threshold) if loose else \
            (1.1 * config.ti_threshold, 1.5 * row["spec"].ti_gts)
        site_ti[k] = float(np.clip(solved, lo, hi))
    ti_fine = fine_ti(site_ti)
    fp["ti_true"] = zonal_mean(ti_fine)
    fp["albedo_true"] = zonal_mean(albedo)
    progress.update()

    # --- slip of each site's drives from the true curves, with a site effect hitting Table I y_max --
    for k, row in enumerate(site_rows):
        spec = row["spec"]
        loose = spec.ti_gts < config.ti_threshold  # Table I's side of the threshold
        curve = loose_slip_pct(row["slopes"]) if loose else compact_slip_pct(row["slopes"])
        raw = curve + row["noise"]
        effect = spec.slip_max_pct - raw.max()
        row.update(loose=bool(loose), site_effect=float(effect))
        for j in range(spec.n):
            add_drive(row["s_mid"][j], row["length"][j], spec.key, spec.sol + j // 10, row["slopes"][j],
                      raw[j] + effect, 6, "sand")
    # drives on other terrain: low slip, a mild slope dependence
    r = np.random.default_rng(config.seed + 999)
    for s_mid in np.arange(20.0, path_s[-1] - 20.0, 25.0):
        xm, ym = np.interp(s_mid, path_s, path_pts[:, 0]), np.interp(s_mid, path_s, path_pts[:, 1])
        c = classes[int((y1 - ym) / res), int((xm - x0) / res)]
        if c == SAND:
            continue
        slope = r.uniform(-8, 12)
        sol = int(np.interp(s_mid, end_s, seg["sol"].to_numpy()))
        add_drive(s_mid, r.uniform(0.5, 1.0), "", sol, slope, 0.8 * max(slope, 0) + r.normal(0, 2), 0, "other")
    drives = gpd.GeoDataFrame(drive_rows, geometry="geometry", crs=crs)
    drives.insert(0, "drive_id", np.arange(len(drives)))
    mids = drive_midpoints(drives)
    mr = ((y1 - shapely.get_y(mids)) / res).astype(int)
    mc = ((shapely.get_x(mids) - x0) / res).astype(int)
    drives["terrain_class"] = classes[mr, mc].astype(int)
    drives.loc[drives["kind"] != "other", "terrain_class"] = SAND
    drives = drives.sort_values(["sol", "drive_id"]).reset_index(drop=True)
    drives["drive_id"] = np.arange(len(drives))

    # --- THEMIS-like TI: 100 m area mean, retrieval bias, calibrated regional term ---------------
    k_px = int(round(config.themis_res_m / res))
    blocks = ti_fine.reshape(nrow // k_px, k_px, ncol // k_px, k_px).mean(axis=(1, 3))
    orbital = config.orbital_offset + config.orbital_gain * blocks
    tx = x0 + (np.arange(blocks.shape[1]) + 0.5) * config.themis_res_m
    ty = y1 - (np.arange(blocks.shape[0]) + 0.5) * config.themis_res_m
    TX, TY = np.meshgrid(tx, ty)
    regional = np.zeros_like(orbital)
    sand_drives = drives[drives["kind"] == "sand"]
    for _ in range(15):
        themis = orbital + regional
        corr_num, corr_den = np.zeros_like(orbital), np.full_like(orbital, 1e-9)
        for row in site_rows:
            spec = row["spec"]
            d = sand_drives[sand_drives["site"] == spec.key]
            m = drive_midpoints(d)
            ri = ((y1 - shapely.get_y(m)) / config.themis_res_m).astype(int)
            ci = ((shapely.get_x(m) - x0) / config.themis_res_m).astype(int)
            err = spec.ti_themis - themis[ri, ci].mean()
            w = np.exp(-0.5 * (np.hypot(TX - row["x"], TY - row["y"]) / 60.0) ** 2)
            corr_num += w * err
            corr_den += w
        regional += corr_num / np.maximum(corr_den, 1.0)
    themis = (orbital + regional).astype(np.float32)
    progress.update()

    # --- GTS series from the thermal model ----------------------------------------------------------
    fp_elev = zonal_mean(dtm)
    ls = ls_from_msl_sol(fp["sol"].to_numpy())
    fp["lat_deg"] = to_lonlat(fp_xy[:, 0], fp_xy[:, 1], crs)[1]
    fp["ls_deg"] = np.round(ls, 2)
    fp["tau"] = config.tau
    fp["elevation_m"] = np.round(fp_elev, 1)
    series = simulate_gts_series(fp["ti_true"].to_numpy(), fp["albedo_true"].to_numpy(), lat_deg=fp["lat_deg"].to_numpy(),
                                 ls_deg=fp["ls_deg"].to_numpy(), tau=config.tau, elevation_m=fp["elevation_m"].to_numpy(),
                                 rng=np.random.default_rng(config.seed + 7), footprint_id=fp["footprint_id"].to_numpy(),
                                 sol=fp["sol"].to_numpy(), rate_hz=config.series_rate_hz)
    series = series[["footprint_id", "sol", "ltst_h", "brightness_temp_k", "uncertainty_k", "confidence"]]
    series = series.assign(ltst_h=series["ltst_h"].round(5), brightness_temp_k=series["brightness_temp_k"].round(2),
                           uncertainty_k=series["uncertainty_k"].round(2))
    progress.update()

    # --- ortho: hillshade times class brightness ------------------------------------------------------
    az, alt = np.radians(315.0), np.radians(35.0)
    slope_r = np.arctan(np.hypot(gx, gy))
    aspect = np.arctan2(-gx, -gy)
    shade = np.sin(alt) * np.cos(slope_r) + np.cos(alt) * np.sin(slope_r) * np.cos(az - aspect)
    lut_b = np.zeros(7)
    for c, v in CLASS_BRIGHTNESS.items():
        lut_b[c] = v
    ortho = np.clip(lut_b[classes] * (0.55 + 0.75 * shade) + 6 * rng.standard_normal((nrow, ncol)), 1, 255).astype(np.uint8)

    # --- write -----------------------------------------------------------------------------------------
    write_raster(out / "ortho.tif", ortho, transform=transform, crs=crs, nodata=0, plugin="hirise_ortho",
                 descriptions=["brightness"], units=["DN"])
    write_raster(out / "terrain_classes.tif", classes, transform=transform, crs=crs, nodata=0,
                 plugin="terrain_classes", descriptions=["terrain class"], units=["class"])
    write_raster(out / "themis_ti.tif", themis, transform=from_origin(x0, y1, config.themis_res_m, config.themis_res_m),
                 crs=crs, nodata=-1.0, plugin="themis_ti", descriptions=["thermal inertia"], units=["J m-2 K-1 s-1/2"])
    write_raster(out / "truth_ti.tif", np.round(ti_fine, 1).astype(np.float32), transform=transform, crs=crs,
                 nodata=-1.0, plugin="themis_ti", descriptions=["true thermal inertia (generator)"],
                 units=["J m-2 K-1 s-1/2"])
    trav_out = seg[["Length", "sol", "odometry_m", "geometry"]].rename(columns={"odometry_m": "odometry_m"})
    _write_mmgis_geojson(trav_out, out / "traverse.geojson")
    # poses as an MSL waypoint table (easting/northing in IAU_2015:49910, as the mission's files)
    lon, lat = to_lonlat(px, py, crs)
    east, north = from_lonlat(lon, lat, DEFAULT_PROJECTED)
    waypoints = pd.DataFrame({"RMC": [f"{s}_{i}" for i, s in enumerate(pose_sol)], "site": pose_sol // 30,
                              "drive": np.arange(len(px)), "sol": pose_sol, "easting": np.round(east, 3),
                              "northing": np.round(north, 3), "elev_geoid": np.round(pz, 3), "lon": np.round(lon, 7),
                              "lat": np.round(lat, 7), "roll": np.round(roll, 3), "pitch": np.round(pitch, 3),
                              "yaw": np.round(yaw, 3), "tilt": np.round(np.hypot(roll, pitch), 3)})
    write_csv(waypoints, out / "poses.csv")
    fp_out = fp[["footprint_id", "pose_id", "sol", "terrain_class", "sand_fraction", "area_m2", "lat_deg", "ls_deg",
                 "tau", "elevation_m", "ti_true", "albedo_true", "clipped", "geometry"]].copy()
    fp_out["ti_true"] = fp_out["ti_true"].round(2)
    fp_out["albedo_true"] = fp_out["albedo_true"].round(4)
    write_vector(fp_out, out / "gts_footprints.gpkg", layer="gts_footprints")
    write_csv(series, out / "gts_series.csv.gz", compression="gzip")
    write_vector(drives, out / "drives.gpkg", layer="drives")
    truth = {
        "seed": config.seed, "config": dataclasses.asdict(config), "crs_wkt": crs.to_wkt(),
        "ti_threshold": config.ti_threshold,
        "slip_curves": {"loose": "80 * (1 - exp(-(slope + 2) / 3))", "compact": "3 + 2 slope + 0.16 slope |slope|"},
        "sites": [{"site": row["spec"].key, "x": row["x"], "y": row["y"], "sand_ti": float(site_ti[k]),
                   "ti_gts_table_i": row["spec"].ti_gts, "ti_themis_table_i": row["spec"].ti_themis,
                   "loose": row.get("loose"), "site_effect_pct": row.get("site_effect")}
                  for k, row in enumerate(site_rows)],
    }
    from gisslip._atomic import write_text_atomic

    write_text_atomic(out / "truth.json", json.dumps(truth, indent=2, default=float) + "\n")
    write_manifest(out, {
        "dtm": {"plugin": "hirise_dtm", "path": "dtm.tif"},
        "ortho": {"plugin": "hirise_ortho", "path": "ortho.tif"},
        "terrain_classes": {"plugin": "terrain_classes", "path": "terrain_classes.tif"},
        "themis_ti": {"plugin": "themis_ti", "path": "themis_ti.tif"},
        "traverse": {"plugin": "traverse", "path": "traverse.geojson"},
        "poses": {"plugin": "poses", "path": "poses.csv", "crs": "IAU_2015:49910"},
        "drives": {"plugin": "drives", "path": "drives.gpkg"},
        "gts_footprints": {"plugin": "gts_footprints", "path": "gts_footprints.gpkg"},
        "gts_series": {"plugin": "gts_series", "path": "gts_series.csv.gz"},
    }, name="Gale sample: sols 500-1000 (real path, synthetic layers)")
    progress.update()
    progress.close()
    return out


def _write_mmgis_geojson(frame, path: Path) -> None:
    """The traverse as MMGIS writes it: lon/lat/elevation, no ``crs`` member, ``Length`` kept."""
    from gisslip._atomic import write_text_atomic

    feats = []
    for _, row in frame.iterrows():
        geom = shapely.geometry.mapping(row.geometry)
        props = {"Length": float(row["Length"]), "sol": int(row["sol"]), "odometry_m": round(float(row["odometry_m"]), 2)}
        feats.append({"type": "Feature", "properties": props, "geometry": geom})
    write_text_atomic(path, json.dumps({"type": "FeatureCollection", "name": "traverse", "features": feats}))
