"""The block writer: tiled, compressed GeoTIFFs written block by block, then Cloud Optimized GeoTIFFs."""

from __future__ import annotations

import contextlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gisslip._atomic import atomic_path, clean_stale_temporaries, temporary_stem
from gisslip.errors import InputError
from gisslip.riskmap.bands import GDAL_CACHE_BYTES, N_FLAG_VALUES, TILE, Heading
from gisslip.riskmap.grid import Grid

COMPRESS = {"zstd": {"compress": "zstd", "zstd_level": 1}, "deflate": {"compress": "deflate", "zlevel": 1},
             "lzw": {"compress": "lzw"}}


def output_paths(output: Path, headings: Sequence[Heading]) -> list[Path]:
    """The file of each heading: ``output`` for one, ``OUT_h90.tif``, ``OUT_worst.tif``, ... for several."""
    if len(headings) == 1:
        return [output]
    names = []
    for h in headings:
        tag = "worst" if h == "worst" else f"h{float(h):05.1f}".replace(".", "p").replace("p0", "")
        names.append(output.with_name(f"{output.stem}_{tag}{output.suffix}"))
    if len(set(names)) != len(names):  # file names carry headings to 0.1 deg
        raise InputError(f"headings {list(headings)} name the same file; give headings at least 0.1 deg apart",
                         source="heading")
    return names


class BlockWriter:
    """Tiled, compressed GeoTIFFs (one per heading) written block by block, then COGs.

    Use :meth:`open`, :meth:`write` per block, then :meth:`finish` (or :meth:`abort`):
    nothing appears at a target path until its file is complete. For a COG the overview
    levels are decimated from each block as it is written (nearest: the cell under each
    overview cell's centre), into one GeoTIFF per level, so the COG step only copies.
    """

    def __init__(self, targets: Sequence[Path], grid: Grid, tags: Sequence[Mapping[str, str]], *,
                 bands: Sequence[tuple[str, str, str]], compress: str, cog: bool):
        self.targets = [Path(t) for t in targets]
        self.grid, self.tags, self.bands, self.compress, self.cog = grid, tags, tuple(bands), compress, cog
        self.stack = contextlib.ExitStack()
        self.flag_counts = np.zeros((len(targets), N_FLAG_VALUES), np.int64)
        self.datasets: list = []
        self.overviews: list[list] = []  # per target: datasets of each overview level
        self.tmp: list[Path] = []
        self.factors = overview_factors(grid.width, grid.height) if cog else []

    def _create(self, path: Path, width: int, height: int, transform, tags: Mapping[str, str]):
        import rasterio

        opts: dict[str, Any] = dict(COMPRESS[self.compress], interleave="band", bigtiff="if_safer")
        if width >= TILE and height >= TILE:
            opts.update(tiled=True, blockxsize=TILE, blockysize=TILE)
        ds = rasterio.open(path, "w", driver="GTiff", width=width, height=height, count=len(self.bands),
                           dtype="float32", crs=self.grid.crs_wkt, transform=transform, nodata=np.nan, **opts)
        for i, (name, desc, unit) in enumerate(self.bands):
            ds.set_band_description(i + 1, desc)
            ds.set_band_unit(i + 1, unit)
            ds.update_tags(i + 1, NAME=name)
        ds.update_tags(**tags)
        return ds

    def open(self) -> BlockWriter:
        import rasterio
        from affine import Affine

        g = self.grid
        try:
            self.stack.enter_context(rasterio.Env(GDAL_CACHEMAX=GDAL_CACHE_BYTES))
            for target, tags in zip(self.targets, self.tags):
                if self.cog:
                    # intermediates beside the target, named so that a later run removes what a
                    # kill leaves (gisslip._atomic); the COG copy onto the target is atomic
                    target.parent.mkdir(parents=True, exist_ok=True)
                    clean_stale_temporaries(target)
                    base = temporary_stem(target).name
                    tmp = target.with_name(base + ".blocks.tif")
                    self.stack.callback(tmp.unlink, missing_ok=True)
                else:
                    tmp = self.stack.enter_context(atomic_path(target))
                self.tmp.append(tmp)
                self.datasets.append(self._create(tmp, g.width, g.height, g.transform, tags))
                levels = []
                for f in self.factors:
                    path = target.with_name(base + f".ov{f}.tif")
                    self.stack.callback(path.unlink, missing_ok=True)
                    levels.append(self._create(path, -(-g.width // f), -(-g.height // f),
                                               g.transform @ Affine.scale(f), tags))
                self.overviews.append(levels)
        except BaseException as exc:
            self.abort(exc)
            raise
        return self

    def write(self, window: tuple[int, int, int, int], result: tuple[np.ndarray, np.ndarray]) -> None:
        from rasterio.windows import Window

        block, counts = result
        col, row, width, height = window
        for k, ds in enumerate(self.datasets):
            ds.write(block[k], window=Window(col, row, width, height))
            for f, ov in zip(self.factors, self.overviews[k]):
                ov.write(decimate(block[k], f), window=Window(col // f, row // f, -(-width // f), -(-height // f)))
        self.flag_counts += counts

    def close_blocks(self) -> None:
        for ds in self.datasets + [o for levels in self.overviews for o in levels]:
            ds.close()
        self.datasets, self.overviews = [], []

    def finish(self) -> None:
        """Close the block files and copy each, with its overview files, to a COG (atomically)."""
        import xml.etree.ElementTree as ET

        import rasterio
        from rasterio.shutil import copy as rio_copy

        self.close_blocks()
        try:
            if self.cog:
                level = {} if self.compress == "lzw" else {"level": 1}
                for tmp, target in zip(self.tmp, self.targets):
                    vrt = tmp.with_name(tmp.name[:-len(".blocks.tif")] + ".vrt")
                    self.stack.callback(vrt.unlink, missing_ok=True)
                    with rasterio.Env(GDAL_CACHEMAX=GDAL_CACHE_BYTES):
                        # a VRT of the block file that lists the overview files as its overviews
                        rio_copy(tmp, vrt, driver="VRT")
                        tree = ET.parse(vrt)
                        for band in tree.getroot().iter("VRTRasterBand"):
                            for f in self.factors:
                                ov = ET.SubElement(band, "Overview")
                                src = ET.SubElement(ov, "SourceFilename", relativeToVRT="0")
                                src.text = str(tmp.with_name(tmp.name[:-len(".blocks.tif")] + f".ov{f}.tif"))
                                ET.SubElement(ov, "SourceBand").text = band.get("band")
                        tree.write(vrt)
                        with atomic_path(target) as cog_tmp:
                            rio_copy(vrt, cog_tmp, driver="COG", compress=self.compress.upper(), blocksize=TILE,
                                     overviews="FORCE_USE_EXISTING" if self.factors else "NONE",
                                     num_threads="ALL_CPUS", bigtiff="IF_SAFER", **level)
        except BaseException as exc:
            self.abort(exc)
            raise
        self.stack.close()

    def abort(self, exc: BaseException) -> None:
        for ds in self.datasets + [o for levels in self.overviews for o in levels]:
            with contextlib.suppress(Exception):
                ds.close()
        self.datasets, self.overviews = [], []
        self.stack.__exit__(type(exc), exc, exc.__traceback__)


def decimate(bands: np.ndarray, f: int) -> np.ndarray:
    """Overview of a block by ``f``: the cell under each overview cell's centre (nearest).

    Blocks start on multiples of every factor; in the last, partial one a centre beyond the
    block takes its last row or column.
    """
    _, height, width = bands.shape
    ri = np.minimum(np.arange(-(-height // f)) * f + f // 2, height - 1)
    ci = np.minimum(np.arange(-(-width // f)) * f + f // 2, width - 1)
    if ri[-1] == (len(ri) - 1) * f + f // 2 and ci[-1] == (len(ci) - 1) * f + f // 2:
        return np.ascontiguousarray(bands[:, f // 2::f, f // 2::f])  # one strided copy
    return bands[:, ri[:, None], ci[None, :]]


def overview_factors(width: int, height: int) -> list[int]:
    """Overview factors 2, 4, ... down to about half a tile."""
    factors, f = [], 2
    while max(width, height) / f >= TILE / 2 and min(width, height) / f >= 1:
        factors.append(f)
        f *= 2
    return factors
