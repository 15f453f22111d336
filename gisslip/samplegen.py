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
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from scipy import ndimage

from gisslip.crs import local_equirectangular, to_lonlat
from gisslip.errors import InputError
from gisslip.overwrite import refuse_overwrite
from gisslip.progress import bar
from gisslip.samplegen_files import write_layers, write_raster_layer, write_sample_manifest, write_truth
from gisslip.samplegen_products import write_sample_products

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
    from gisslip.layer_vector import VectorLayer

    layer = get_plugin("traverse").open(traverse_path)
    assert isinstance(layer, VectorLayer)  # the traverse plugin is a vector layer
    trav = layer.data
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
    The steps run in a fixed order: they share one random generator, so the order is part
    of the output.
    """
    out = Path(out_dir)
    refuse_overwrite([out / name for name in SAMPLE_FILES], {"traverse": traverse_path})
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(config.seed)
    progress = bar(desc="sample scene", total=8, unit="step")
    path = _local_path(Path(traverse_path), config)
    grid = _Grid.around(path.seg_local, config)
    progress.update()
    dtm, dist_path = _dtm(grid, path, rng)
    progress.update()
    classes, sites, patch_id = _terrain_classes(grid, path, dist_path, rng, config)
    progress.update()
    fine = _FineTI.draw(grid, classes, patch_id, sites, rng)
    poses = _poses(path, grid, sites, dtm, config)
    progress.update()
    dtm_path = write_raster_layer(out / "dtm.tif", dtm.astype(np.float32), grid, "hirise_dtm", "elevation", "m",
                                   nodata=-3.4e38)
    fp, zonal = _footprints(poses, dtm_path, grid, classes, sites)
    progress.update()
    drives = _DriveRows(path)
    _site_drive_draws(drives, sites, config)
    site_ti = _calibrate_site_ti(fp, zonal, fine, path, sites, patch_id, config)
    ti_fine = fine.field(site_ti)
    fp["ti_true"] = zonal.mean(ti_fine)
    fp["albedo_true"] = zonal.mean(fine.albedo)
    progress.update()
    drive_frame = _drives_frame(drives, sites, path, grid, classes, config)
    themis = _themis_ti(ti_fine, grid, drive_frame, sites, config)
    progress.update()
    series = _gts_series(fp, zonal, dtm, grid, config)
    progress.update()
    ortho = _ortho(classes, poses.gx, poses.gy, rng, grid)
    write_layers(out, grid, path, poses, fp, series, drive_frame,
                   {"ortho": ortho, "classes": classes, "themis": themis, "ti_fine": ti_fine}, config.themis_res_m)
    write_truth(out, config, grid, sites, site_ti)
    write_sample_manifest(out)
    write_sample_products(out)  # the sols again as REMS RMD and ADR products, under rems/
    progress.update()
    progress.close()
    return out


# ---------------------------------------------------------------------------- the path and the grid
@dataclasses.dataclass(frozen=True)
class _Path:
    """The real path's stretch: its drives (lon/lat and local), and points every 0.5 m along it."""

    seg: Any          # the traverse rows, lon/lat, with odometry_m and sol
    seg_local: Any    # the same in the local CRS
    pts: np.ndarray   # (n, 3) x, y, z every 0.5 m
    s: np.ndarray     # (n,) path distance of each point, m

    def xy_at(self, s: Any) -> tuple[Any, Any]:
        """The path's x and y at path distances ``s``."""
        return np.interp(s, self.s, self.pts[:, 0]), np.interp(s, self.s, self.pts[:, 1])


def _local_path(traverse_path: Path, config: SampleConfig) -> _Path:
    """The real path, in a local equirectangular CRS centred on it."""
    seg = _path_segment(traverse_path, config)
    lon0, lat0 = (float(v) for v in seg.geometry.union_all().centroid.coords[0][:2])
    seg_local = seg.to_crs(local_equirectangular(round(lon0, 3), round(lat0, 3)))
    verts = shapely.get_coordinates(seg_local.geometry.values, include_z=True)
    pts, s = _densify(verts, 0.5)
    return _Path(seg, seg_local, pts, s)


@dataclasses.dataclass(frozen=True)
class _Grid:
    """The 2 m grid of the DTM, ortho, classes and fine TI, on whole THEMIS cells around the path."""

    crs: Any
    x0: float
    y0: float
    x1: float
    y1: float
    res: float
    nrow: int
    ncol: int
    transform: Any
    XX: np.ndarray    # cell-centre x, (nrow, ncol)
    YY: np.ndarray

    @classmethod
    def around(cls, seg_local: Any, config: SampleConfig) -> _Grid:
        from rasterio.transform import from_origin

        b = seg_local.total_bounds
        tr = config.themis_res_m
        x0 = math.floor((b[0] - config.margin_m) / tr) * tr
        y1 = math.ceil((b[3] + config.margin_m) / tr) * tr
        x1 = math.ceil((b[2] + config.margin_m) / tr) * tr
        y0 = math.floor((b[1] - config.margin_m) / tr) * tr
        res = config.res_m
        ncol, nrow = int(round((x1 - x0) / res)), int(round((y1 - y0) / res))
        xs = x0 + (np.arange(ncol) + 0.5) * res
        ys = y1 - (np.arange(nrow) + 0.5) * res
        XX, YY = np.meshgrid(xs, ys)
        return cls(seg_local.crs, x0, y0, x1, y1, res, nrow, ncol, from_origin(x0, y1, res, res), XX, YY)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.nrow, self.ncol)

    def row_col(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
        """Cell indices of points, clipped to the grid."""
        rows = np.clip(((self.y1 - np.asarray(y)) / self.res).astype(int), 0, self.nrow - 1)
        cols = np.clip(((np.asarray(x) - self.x0) / self.res).astype(int), 0, self.ncol - 1)
        return rows, cols


# ---------------------------------------------------------------------------- DTM
def _dtm(grid: _Grid, path: _Path, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Smooth through the path's elevations, noise away from it; and each cell's distance to the path, m."""
    dtm = _regional_surface(grid, path.pts)
    pr, pc = grid.row_col(path.pts[:, 0], path.pts[:, 1])
    path_mask = np.zeros(grid.shape, bool)
    path_mask[pr, pc] = True
    dist_path = ndimage.distance_transform_edt(~path_mask) * grid.res
    fade = 1.0 - np.exp(-0.5 * (dist_path / 15.0) ** 2)
    dtm = dtm + 4.0 * _smooth_noise(rng, grid.shape, 100.0) + 1.2 * _smooth_noise(rng, grid.shape, 20.0) \
        + fade * 0.35 * _smooth_noise(rng, grid.shape, 4.0)
    # pass through the path's own elevations: the residual on path cells, spread as a local
    # Gaussian-weighted mean (smooth everywhere, fading away from the path), coarse then fine
    z_sum = np.zeros(grid.shape)
    z_n = np.zeros(grid.shape)
    np.add.at(z_sum, (pr, pc), path.pts[:, 2])
    np.add.at(z_n, (pr, pc), 1.0)
    z_path = z_sum / np.maximum(z_n, 1)
    for sigma_px in (15.0, 4.0, 1.5):
        resid = np.where(path_mask, z_path - dtm, 0.0)
        num = ndimage.gaussian_filter(resid, sigma_px)
        den = ndimage.gaussian_filter(path_mask.astype(float), sigma_px)
        dtm = dtm + num / np.maximum(den, 0.2 * den.max())
    return dtm, dist_path


def _regional_surface(grid: _Grid, path_pts: np.ndarray) -> np.ndarray:
    """A plane fitted to the path's elevations plus their residual as a Gaussian-weighted mean.

    The mean (150 m kernel) fades to the plane away from the path, on a 20 m grid: smooth
    everywhere, no triangulation creases or Voronoi ridges, and no curvature extrapolated
    beyond the path.
    """
    from scipy.interpolate import RegularGridInterpolator

    coarse = 20.0
    cx = np.arange(grid.x0, grid.x1 + coarse, coarse)
    cy = np.arange(grid.y0, grid.y1 + coarse, coarse)
    CX, CY = np.meshgrid(cx, cy)
    sub = path_pts[:: max(1, int(10 / 0.5))]

    def plane(x, y):
        return np.stack([np.ones_like(x), (x - grid.x0) / 1000.0, (y - grid.y0) / 1000.0], -1)

    coef, *_ = np.linalg.lstsq(plane(sub[:, 0], sub[:, 1]), sub[:, 2], rcond=None)
    d2 = (CX.ravel()[:, None] - sub[None, :, 0]) ** 2 + (CY.ravel()[:, None] - sub[None, :, 1]) ** 2
    w = np.exp(-0.5 * d2 / 150.0**2)
    den = w.sum(1)
    resid_path = sub[:, 2] - plane(sub[:, 0], sub[:, 1]) @ coef
    base = (plane(CX.ravel(), CY.ravel()) @ coef + (w @ resid_path) / np.maximum(den, 0.2 * den.max())
            ).reshape(CX.shape)
    interp = RegularGridInterpolator((cy, cx), base, bounds_error=False, fill_value=None)
    return interp((grid.YY, grid.XX))


# ---------------------------------------------------------------------------- terrain classes and sites
@dataclasses.dataclass
class _Site:
    """A Table I site (or Moonlight Valley) placed on the path, and what the generator draws for it."""

    spec: SiteSpec
    s: float              # path distance of its centre, m
    x: float
    y: float
    heading: float = 0.0  # of the path there, radians clockwise from north
    slopes: Any = None    # its sand drives: slope, path distance of the middle, length, slip noise
    s_mid: Any = None
    length: Any = None
    noise: Any = None
    loose: bool | None = None
    site_effect: float | None = None


def _terrain_classes(grid: _Grid, path: _Path, dist_path: np.ndarray, rng: np.random.Generator,
                     config: SampleConfig) -> tuple[np.ndarray, list[_Site], np.ndarray]:
    """Six classes from smooth random fields, a sand patch per site, a few far from the path.

    Returns the classes, the sites and each cell's site patch (1 + site index, 0 outside).
    """
    f1, f2 = _smooth_noise(rng, grid.shape, 40.0), _smooth_noise(rng, grid.shape, 12.0)
    classes = np.full(grid.shape, SMOOTH, np.uint8)
    classes[f1 > 0.3] = ROUGH
    classes[(f1 > 0.9) & (f2 > -0.2)] = SMALL_ROCKS
    classes[f1 < -0.6] = BEDROCK
    classes[(f1 < -1.2) & (f2 > 0.8)] = BIG_ROCKS
    sites = _place_sites(path, config)
    patch_id = _sand_patches(classes, grid, path, sites, config)
    # a few sand patches well away from the path (risk maps have sand to show off-path)
    far_sand = (_smooth_noise(rng, grid.shape, 15.0) > 2.0) & (dist_path > 60.0)
    moon = sites[-1]
    far_sand &= np.hypot(grid.XX - moon.x, grid.YY - moon.y) > 200.0
    classes[far_sand] = SAND
    return classes, sites, patch_id


def _place_sites(path: _Path, config: SampleConfig) -> list[_Site]:
    """Each site at the path distance of its sol (sols linear in path length)."""
    sites = []
    for spec in (*TABLE_I, MOONLIGHT):
        frac = (spec.sol - config.sol_range[0]) / (config.sol_range[1] - config.sol_range[0])
        i = int(np.clip(np.searchsorted(path.s, frac * path.s[-1]), 0, len(path.s) - 1))
        sites.append(_Site(spec, float(path.s[i]), path.pts[i, 0], path.pts[i, 1]))
    return sites


def _sand_patches(classes: np.ndarray, grid: _Grid, path: _Path, sites: list[_Site],
                  config: SampleConfig) -> np.ndarray:
    """Each site's sand patch: an ellipse elongated along the path and pushed to its right.

    To the right is where the GTS looks (4 o'clock), so parking poses see sand. Overlapping
    patches (Logans Pass, visited on sols 978 and 983) are split between their sites by
    nearest centre. Sets SAND in ``classes``; returns 1 + site index inside a site patch.
    """
    patch_id = np.zeros(grid.shape, np.int16)
    best = np.full(grid.shape, np.inf)
    for k, site in enumerate(sites):
        i = int(np.searchsorted(path.s, site.s))
        j0, j1 = max(i - 20, 0), min(i + 20, len(path.pts) - 1)
        heading = math.atan2(path.pts[j1, 0] - path.pts[j0, 0], path.pts[j1, 1] - path.pts[j0, 1])
        site.heading = heading
        r = site.spec.patch_radius_m
        shift = 0.45 * r  # to the right of the path
        cx_, cy_ = site.x + shift * math.cos(heading), site.y - shift * math.sin(heading)
        u = (grid.XX - cx_) * math.sin(heading) + (grid.YY - cy_) * math.cos(heading)
        v = (grid.XX - cx_) * math.cos(heading) - (grid.YY - cy_) * math.sin(heading)
        wobble = 1.0 + 0.12 * _smooth_noise(np.random.default_rng(config.seed + k), grid.shape, 6.0)
        q = (u / (1.4 * r)) ** 2 + (v / r) ** 2
        inside = q <= wobble
        classes[inside] = SAND
        closer = inside & (q < best)
        patch_id[closer] = k + 1
        best[closer] = q[closer]
    return patch_id


# ---------------------------------------------------------------------------- fine TI and albedo
@dataclasses.dataclass(frozen=True)
class _FineTI:
    """TI and albedo by class with smooth variation; each site patch's sand TI set by :meth:`field`."""

    ti_base: np.ndarray
    unit: np.ndarray      # the variation of sand (+/- 3 %, less than the rest)
    albedo: np.ndarray
    patch_id: np.ndarray
    site_ti: np.ndarray   # Table I's TI_GTS of each site, the start of the calibration

    @classmethod
    def draw(cls, grid: _Grid, classes: np.ndarray, patch_id: np.ndarray, sites: list[_Site],
             rng: np.random.Generator) -> _FineTI:
        lut_ti = np.zeros(7)
        lut_alb = np.zeros(7)
        for c in CLASS_TI:
            lut_ti[c], lut_alb[c] = CLASS_TI[c], CLASS_ALBEDO[c]
        variation = np.exp(0.12 * _smooth_noise(rng, grid.shape, 25.0))
        albedo = np.clip(lut_alb[classes] + 0.015 * _smooth_noise(rng, grid.shape, 25.0), 0.08, 0.45)
        return cls(lut_ti[classes] * variation, variation ** 0.25, albedo, patch_id,
                   np.array([site.spec.ti_gts for site in sites], float))

    def field(self, site_values: np.ndarray) -> np.ndarray:
        """The fine TI with each site patch's sand at ``site_values`` (one per site)."""
        ti = self.ti_base.copy()
        m = self.patch_id > 0
        ti[m] = site_values[self.patch_id[m] - 1] * self.unit[m]
        return ti


# ---------------------------------------------------------------------------- poses
@dataclasses.dataclass(frozen=True)
class _Poses:
    """Rover poses in the local CRS, and the DTM gradient their attitude came from."""

    sol: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    yaw: np.ndarray
    pitch: np.ndarray
    roll: np.ndarray
    gx: np.ndarray    # DTM gradient east and north, (nrow, ncol)
    gy: np.ndarray


def _poses(path: _Path, grid: _Grid, sites: list[_Site], dtm: np.ndarray, config: SampleConfig) -> _Poses:
    """Drive ends of the real path away from the sites, plus parking poses inside each site.

    A site's own parking poses observe it (the rover stops in sand to study it). Yaw from the
    path, pitch and roll from the DTM.
    """
    pose_s, pose_sol = _pose_stations(path, sites, config)
    px, py = path.xy_at(pose_s)
    ahead_x, ahead_y = path.xy_at(pose_s + 3.0)
    behind_x, behind_y = path.xy_at(pose_s - 3.0)
    yaw = np.degrees(np.arctan2(ahead_x - behind_x, ahead_y - behind_y)) % 360.0
    gy, gx = np.gradient(ndimage.gaussian_filter(dtm, 1.5 / grid.res), grid.res)
    gy = -gy  # rows run south
    rr, cc = grid.row_col(px, py)
    yr = np.radians(yaw)
    along = gx[rr, cc] * np.sin(yr) + gy[rr, cc] * np.cos(yr)
    right = gx[rr, cc] * np.cos(yr) - gy[rr, cc] * np.sin(yr)
    return _Poses(pose_sol, px, py, dtm[rr, cc], yaw, np.degrees(np.arctan(along)), -np.degrees(np.arctan(right)),
                  gx, gy)


def _drive_end_stations(path: _Path) -> np.ndarray:
    """Path distance of the end of each drive of the real path."""
    end_xyz = np.array([shapely.get_coordinates(g, include_z=True)[-1] for g in path.seg_local.geometry.values])
    return np.interp(np.arange(len(end_xyz)), np.arange(len(end_xyz)),
                     [path.s[np.argmin(np.hypot(*(path.pts[:, :2] - p[:2]).T))] for p in end_xyz])


def _pose_stations(path: _Path, sites: list[_Site], config: SampleConfig) -> tuple[np.ndarray, np.ndarray]:
    """Path distance and sol of every pose, in sol order."""
    end_s = _drive_end_stations(path)
    end_sol = path.seg["sol"].to_numpy()
    near_site = np.zeros(len(end_s), bool)
    for site in sites[:-1]:
        near_site |= np.abs(end_s - site.s) < 2.5 * site.spec.patch_radius_m
    pose_s = list(end_s[~near_site][:: config.footprint_every])
    pose_sol = list(end_sol[~near_site][:: config.footprint_every])
    for site in sites[:-1]:  # Moonlight Valley gets no parking poses
        for k, ds in enumerate(np.linspace(-0.7, 0.7, 6) * site.spec.patch_radius_m):
            pose_s.append(site.s + ds)
            pose_sol.append(site.spec.sol - 2 + k)
    s_arr, sol_arr = np.asarray(pose_s), np.asarray(pose_sol)
    order = np.argsort(sol_arr, kind="stable")
    return s_arr[order], sol_arr[order]


# ---------------------------------------------------------------------------- GTS footprints
class _Zonal:
    """Grid cells under each footprint, for footprint means of grid fields."""

    def __init__(self, grid: _Grid, footprints: Any) -> None:
        from gisslip.layer_raster import cells_in_polygons

        self.n = len(footprints)
        self.poly_i, self.rows, self.cols = cells_in_polygons(grid.transform, grid.shape, footprints.geometry.values)
        self.counts = np.bincount(self.poly_i, minlength=self.n).astype(float)

    def sums(self, values: np.ndarray) -> np.ndarray:
        """Per footprint: the sum of ``values`` (per cell, already gathered) over its cells."""
        return np.bincount(self.poly_i, weights=values, minlength=self.n)

    def mean(self, field: np.ndarray) -> np.ndarray:
        return self.sums(field[self.rows, self.cols]) / np.maximum(self.counts, 1)


def _footprints(poses: _Poses, dtm_path: Path, grid: _Grid, classes: np.ndarray,
                sites: list[_Site]) -> tuple[Any, _Zonal]:
    """GTS footprints of every pose cast on the DTM, with their class and sand fraction.

    The rover observes a sand site from inside it: near a site, only observations that see
    mostly one kind of ground are kept (the synthetic mission plans its GTS looks well).
    """
    import geopandas as gpd

    from gisslip.footprint import gts_footprints

    frame = gpd.GeoDataFrame({"pose_id": np.arange(len(poses.x)), "sol": poses.sol, "x": poses.x, "y": poses.y,
                              "z": poses.z, "yaw_deg": poses.yaw, "pitch_deg": poses.pitch, "roll_deg": poses.roll},
                             geometry=shapely.points(poses.x, poses.y), crs=grid.crs)
    fp = gts_footprints(frame, ground=dtm_path)
    fp.insert(0, "footprint_id", np.arange(len(fp)))
    zonal = _Zonal(grid, fp)
    cell_class = classes[zonal.rows, zonal.cols]
    class_counts = np.stack([zonal.sums(cell_class == c) for c in range(1, 7)], 1)
    fp["terrain_class"] = 1 + np.argmax(class_counts, 1)
    fp["sand_fraction"] = class_counts[:, 0] / np.maximum(zonal.counts, 1)
    cxy = _centroids(fp)
    near = np.zeros(len(fp), bool)
    for site in sites[:-1]:
        near |= np.hypot(cxy[:, 0] - site.x, cxy[:, 1] - site.y) < 2.5 * site.spec.patch_radius_m
    ambiguous = near & (fp["sand_fraction"].to_numpy() > 0.2) & (fp["sand_fraction"].to_numpy() < 0.95)
    fp = fp[~ambiguous].reset_index(drop=True)
    fp["footprint_id"] = np.arange(len(fp))
    return fp, _Zonal(grid, fp)


def _centroids(frame: Any) -> np.ndarray:
    c = frame.geometry.centroid.values
    return np.c_[shapely.get_x(c), shapely.get_y(c)]


# ---------------------------------------------------------------------------- drives
class _DriveRows:
    """The drives of the sample, as rows, each a straight line along the path."""

    def __init__(self, path: _Path) -> None:
        self.path = path
        self.rows: list[dict[str, Any]] = []

    def add(self, s_mid: float, length: float, site: str, sol: int, slope: float, slip: float, wheels: int,
            kind: str) -> None:
        xa, ya = self.path.xy_at(s_mid - length / 2)
        xb, yb = self.path.xy_at(s_mid + length / 2)
        self.rows.append({"site": site, "sol": int(sol), "slope_deg": round(float(slope), 2),
                          "slip_pct": round(float(np.clip(slip, -100, 100)), 2), "length_m": round(float(length), 3),
                          "heading_deg": round(math.degrees(math.atan2(xb - xa, yb - ya)) % 360.0, 2),
                          "wheels_on_sand": int(wheels), "kind": kind,
                          "geometry": shapely.LineString([(xa, ya), (xb, yb)])})


def _site_drive_draws(drives: _DriveRows, sites: list[_Site], config: SampleConfig) -> None:
    """Each site's sand drives (slope, place, length, noise: kept on the site) and its filtered drives.

    The filtered ones are what the paper's filters remove: short, or fewer than four wheels
    on sand.
    """
    for k, site in enumerate(sites):
        spec = site.spec
        r = np.random.default_rng(config.seed + 100 + k)
        slopes = r.uniform(-0.25 * spec.slope_max_deg, spec.slope_max_deg, spec.n)
        slopes[np.argmax(slopes)] = spec.slope_max_deg
        site.slopes = slopes
        site.s_mid = site.s + r.uniform(-0.8, 0.8, spec.n) * spec.patch_radius_m * 1.2
        site.length = r.uniform(0.5, 1.0, spec.n)
        site.noise = r.normal(0.0, 5.0, spec.n)
        for _ in range(2):
            drives.add(site.s + r.uniform(-0.5, 0.5) * spec.patch_radius_m, r.uniform(0.1, 0.45), spec.key,
                       spec.sol, r.uniform(0, spec.slope_max_deg), r.uniform(0, 30), 6, "filtered_short")
            drives.add(site.s + r.uniform(-0.5, 0.5) * spec.patch_radius_m, r.uniform(0.5, 1.0), spec.key,
                       spec.sol, r.uniform(0, spec.slope_max_deg), r.uniform(0, 30), int(r.integers(1, 4)),
                       "filtered_wheels")


def _matched_footprints(site: _Site, fp: Any, sand_fp: np.ndarray, path: _Path,
                        config: SampleConfig) -> tuple[np.ndarray, np.ndarray]:
    """The nearest sand footprint of each of a site's drives, and whether it is within the match distance."""
    xm, ym = path.xy_at(site.s_mid)
    pts = shapely.points(xm, ym)
    cand = np.flatnonzero(sand_fp)
    d = shapely.distance(pts[:, None], np.asarray(fp.geometry.values)[cand][None, :])
    best = np.argmin(d, 1)
    ok = d[np.arange(len(pts)), best] <= config.match_distance_m
    return cand[best], ok


def _calibrate_site_ti(fp: Any, zonal: _Zonal, fine: _FineTI, path: _Path, sites: list[_Site],
                       patch_id: np.ndarray, config: SampleConfig) -> np.ndarray:
    """Each site's sand TI, so that the footprints its drives match average Table I's TI_GTS.

    Footprint TI = A + B * t_s over the footprints a site's drives match (A: cells outside
    the site's patch, B: the site's patch cells per unit sand TI), so t_s is one linear solve.
    """
    sand_fp = fp["terrain_class"].to_numpy() == SAND
    site_ti = fine.site_ti.copy()
    # each cell's kind of sand: 1 loose, 0 compact, -1 outside every site patch
    cell_kind = np.array([-1] + [int(s.spec.ti_gts < config.ti_threshold) for s in sites])[
        patch_id[zonal.rows, zonal.cols]]
    for k, site in enumerate(sites[:-1]):
        idx, ok = _matched_footprints(site, fp, sand_fp, path, config)
        # the footprints a site's drives match must see sand of the site's own kind (loose or
        # compact), else its calibration (and the demo's threshold) would be meaningless
        loose = site.spec.ti_gts < config.ti_threshold
        same_kind = zonal.sums(cell_kind == int(loose)) / np.maximum(zonal.counts, 1) > 0.9
        if not ok.any() or not same_kind[idx[ok]].all():
            raise InputError(f"site {site.spec.key}: its drives match GTS footprints that do not see its own "
                             "kind of sand; widen its patch", source="sample generator", field="patch_radius_m")
        others = site_ti.copy()
        others[k] = 0.0
        a = zonal.mean(fine.field(others))[idx[ok]].mean()
        b = zonal.mean(np.where(patch_id == k + 1, fine.unit, 0.0))[idx[ok]].mean()
        solved = (site.spec.ti_gts - a) / b if b > 0.05 else site.spec.ti_gts
        # stay on the site's own side of the threshold (its kind of sand decides its slip)
        lo, hi = (0.5 * site.spec.ti_gts, 0.9 * config.ti_threshold) if loose else \
            (1.1 * config.ti_threshold, 1.5 * site.spec.ti_gts)
        site_ti[k] = float(np.clip(solved, lo, hi))
    return site_ti


def _drives_frame(drives: _DriveRows, sites: list[_Site], path: _Path, grid: _Grid, classes: np.ndarray,
                  config: SampleConfig) -> Any:
    """Every drive as a GeoDataFrame, in sol order: the sites' sand drives, then drives on other ground."""
    import geopandas as gpd

    from gisslip.match import drive_midpoints

    _sand_drives(drives, sites, config)
    _other_drives(drives, path, grid, classes, config)
    frame = gpd.GeoDataFrame(drives.rows, geometry="geometry", crs=grid.crs)
    frame.insert(0, "drive_id", np.arange(len(frame)))
    mids = drive_midpoints(frame)
    mr = ((grid.y1 - shapely.get_y(mids)) / grid.res).astype(int)
    mc = ((shapely.get_x(mids) - grid.x0) / grid.res).astype(int)
    frame["terrain_class"] = classes[mr, mc].astype(int)
    frame.loc[frame["kind"] != "other", "terrain_class"] = SAND
    frame = frame.sort_values(["sol", "drive_id"]).reset_index(drop=True)
    frame["drive_id"] = np.arange(len(frame))
    return frame


def _sand_drives(drives: _DriveRows, sites: list[_Site], config: SampleConfig) -> None:
    """Slip of each site's drives from the true curves, with a site effect hitting Table I's maximum."""
    for site in sites:
        spec = site.spec
        loose = spec.ti_gts < config.ti_threshold  # Table I's side of the threshold
        curve = loose_slip_pct(site.slopes) if loose else compact_slip_pct(site.slopes)
        raw = curve + site.noise
        effect = spec.slip_max_pct - raw.max()
        site.loose, site.site_effect = bool(loose), float(effect)
        for j in range(spec.n):
            drives.add(site.s_mid[j], site.length[j], spec.key, spec.sol + j // 10, site.slopes[j],
                       raw[j] + effect, 6, "sand")


def _other_drives(drives: _DriveRows, path: _Path, grid: _Grid, classes: np.ndarray, config: SampleConfig) -> None:
    """Drives on other terrain every 25 m of path: low slip, a mild slope dependence."""
    r = np.random.default_rng(config.seed + 999)
    end_s = _drive_end_stations(path)
    for s_mid in np.arange(20.0, path.s[-1] - 20.0, 25.0):
        xm, ym = path.xy_at(s_mid)
        c = classes[int((grid.y1 - ym) / grid.res), int((xm - grid.x0) / grid.res)]
        if c == SAND:
            continue
        slope = r.uniform(-8, 12)
        sol = int(np.interp(s_mid, end_s, path.seg["sol"].to_numpy()))
        drives.add(s_mid, r.uniform(0.5, 1.0), "", sol, slope, 0.8 * max(slope, 0) + r.normal(0, 2), 0, "other")


# ---------------------------------------------------------------------------- orbital TI, GTS series, ortho
def _themis_ti(ti_fine: np.ndarray, grid: _Grid, drives: Any, sites: list[_Site], config: SampleConfig) -> np.ndarray:
    """THEMIS-like TI: 100 m area mean, retrieval bias, and a regional term calibrated on the sites' drives."""
    from gisslip.match import drive_midpoints

    k_px = int(round(config.themis_res_m / grid.res))
    blocks = ti_fine.reshape(grid.nrow // k_px, k_px, grid.ncol // k_px, k_px).mean(axis=(1, 3))
    orbital = config.orbital_offset + config.orbital_gain * blocks
    tx = grid.x0 + (np.arange(blocks.shape[1]) + 0.5) * config.themis_res_m
    ty = grid.y1 - (np.arange(blocks.shape[0]) + 0.5) * config.themis_res_m
    TX, TY = np.meshgrid(tx, ty)
    regional = np.zeros_like(orbital)
    sand_drives = drives[drives["kind"] == "sand"]
    for _ in range(15):
        themis = orbital + regional
        corr_num, corr_den = np.zeros_like(orbital), np.full_like(orbital, 1e-9)
        for site in sites:
            d = sand_drives[sand_drives["site"] == site.spec.key]
            m = drive_midpoints(d)
            ri = ((grid.y1 - shapely.get_y(m)) / config.themis_res_m).astype(int)
            ci = ((shapely.get_x(m) - grid.x0) / config.themis_res_m).astype(int)
            err = site.spec.ti_themis - themis[ri, ci].mean()
            w = np.exp(-0.5 * (np.hypot(TX - site.x, TY - site.y) / 60.0) ** 2)
            corr_num += w * err
            corr_den += w
        regional += corr_num / np.maximum(corr_den, 1.0)
    return (orbital + regional).astype(np.float32)


def _gts_series(fp: Any, zonal: _Zonal, dtm: np.ndarray, grid: _Grid, config: SampleConfig) -> Any:
    """A full diurnal GTS series per footprint from the thermal model (adds the footprints' observing columns)."""
    from gisslip.thermal.orbit import ls_from_msl_sol
    from gisslip.thermal.simulate import simulate_gts_series

    fp_xy = _centroids(fp)
    fp_elev = zonal.mean(dtm)
    ls = ls_from_msl_sol(fp["sol"].to_numpy())
    fp["lat_deg"] = to_lonlat(fp_xy[:, 0], fp_xy[:, 1], grid.crs)[1]
    fp["ls_deg"] = np.round(ls, 2)
    fp["tau"] = config.tau
    fp["elevation_m"] = np.round(fp_elev, 1)
    series = simulate_gts_series(fp["ti_true"].to_numpy(), fp["albedo_true"].to_numpy(),
                                 lat_deg=fp["lat_deg"].to_numpy(), ls_deg=fp["ls_deg"].to_numpy(), tau=config.tau,
                                 elevation_m=fp["elevation_m"].to_numpy(), rng=np.random.default_rng(config.seed + 7),
                                 footprint_id=fp["footprint_id"].to_numpy(), sol=fp["sol"].to_numpy(),
                                 rate_hz=config.series_rate_hz)
    series = series[["footprint_id", "sol", "ltst_h", "brightness_temp_k", "uncertainty_k", "confidence"]]
    return series.assign(ltst_h=series["ltst_h"].round(5), brightness_temp_k=series["brightness_temp_k"].round(2),
                         uncertainty_k=series["uncertainty_k"].round(2))


def _ortho(classes: np.ndarray, gx: np.ndarray, gy: np.ndarray, rng: np.random.Generator, grid: _Grid) -> np.ndarray:
    """Hillshade times class brightness, with noise (uint8)."""
    az, alt = np.radians(315.0), np.radians(35.0)
    slope_r = np.arctan(np.hypot(gx, gy))
    aspect = np.arctan2(-gx, -gy)
    shade = np.sin(alt) * np.cos(slope_r) + np.cos(alt) * np.sin(slope_r) * np.cos(az - aspect)
    lut_b = np.zeros(7)
    for c, v in CLASS_BRIGHTNESS.items():
        lut_b[c] = v
    return np.clip(lut_b[classes] * (0.55 + 0.75 * shade) + 6 * rng.standard_normal(grid.shape), 1,
                   255).astype(np.uint8)
