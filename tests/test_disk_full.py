"""A full disk: every writer fails with one line naming its output, leaves every earlier
output byte-identical and no temporary. Real tmpfs file systems of a few tens of MB
(mounted by the test: it runs as root, as CI does)."""

from __future__ import annotations

import contextlib
import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gisslip.errors import DiskFullError
from gisslip.slip import MixtureOfExperts
from gisslip.testing import plane_dtm

REPO = Path(__file__).resolve().parents[1]
GISSLIP = [sys.executable, "-m", "gisslip.cli"]
pytestmark = pytest.mark.xdist_group("disk_full")


@contextlib.contextmanager
def small_fs(path: Path, size_mb: int):
    """A tmpfs of ``size_mb`` MB mounted at ``path``."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root (CI runs as root)")
    path.mkdir(parents=True)
    subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_mb}m", "tmpfs", str(path)], check=True)
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def fill(fs: Path, leave_bytes: int) -> None:
    """Fill ``fs`` until ``leave_bytes`` are free (a filler file of zeros)."""
    st = os.statvfs(fs)
    free = st.f_bavail * st.f_frsize
    with open(fs / "filler", "ab") as fh:
        fh.write(b"\0" * max(0, free - leave_bytes))


def snapshot(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` (the filler aside, hidden files included) by its hash."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name != "filler"}


def one_line_disk_full(done: subprocess.CompletedProcess, output: Path) -> None:
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 1, done.stderr
    assert len(lines) == 1 and "disk full" in lines[0] and str(output) in lines[0], done.stderr


@pytest.fixture(scope="module")
def slope_model(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("model")
    rng = np.random.default_rng(1)
    slope = rng.uniform(-6, 16, 200)
    MixtureOfExperts(n_experts=1, degree=2).fit(slope, 1 + 0.5 * slope + rng.normal(0, 1, 200)).save(d / "m.json")
    plane_dtm(d / "dtm.tif", size=1500, dzdx=0.05, dzdy=0.1)
    return d


@pytest.mark.parametrize("leave", [0.0, 0.05, 1.3])
def test_riskmap_on_a_full_disk(slope_model, tmp_path, leave):
    """Room for nothing, for a twentieth of a map, for more than one of the two maps asked."""
    with small_fs(tmp_path / "fs", 40) as fs:
        args = [*GISSLIP, "riskmap", "--model", str(slope_model / "m.json"), "--dtm", str(slope_model / "dtm.tif")]
        first = subprocess.run([*args, "--heading", "90", "-o", str(fs / "map.tif")], capture_output=True, text=True)
        assert first.returncode == 0, first.stderr
        before = snapshot(fs)
        fill(fs, int(leave * (fs / "map.tif").stat().st_size))
        done = subprocess.run([*args, "--heading", "0", "--heading", "180", "-o", str(fs / "map.tif")],
                              capture_output=True, text=True)
        one_line_disk_full(done, fs / "map")
        assert snapshot(fs) == before  # the earlier map byte-identical, no temporary left


def test_the_chain_on_a_full_disk_fails_cleanly_at_every_step(tmp_path):
    """The sample's chain into a small file system, at free spaces that stop it at its first
    write, in its middle and at its GeoPackage: one line naming the output; that output and
    every later one byte-identical (the steps before it completed and replaced theirs, as a
    step does); no temporary, nothing removed."""
    env = {**os.environ, "GISSLIP_PROGRESS": "lines", "GISSLIP_CACHE": str(tmp_path / "cache")}
    with small_fs(tmp_path / "fs", 320) as fs:
        run_dir = fs / "run"
        made = subprocess.run([*GISSLIP, "run", str(REPO / "sample_data"), "-o", str(run_dir)],
                              capture_output=True, text=True, env=env)
        assert made.returncode == 0, made.stderr
        files = sorted((p for p in run_dir.rglob("*") if p.is_file()), key=lambda p: p.stat().st_mtime)
        written_order = [str(p.relative_to(fs)) for p in files if p.name != "run.json"]
        sizes = {p.name: p.stat().st_size for p in files}
        before = snapshot(fs)
        themis_maps = sum(n for name, n in sizes.items() if name.startswith("riskmap_") and "gts" not in name)
        # room for nothing (run.json, written first); for the risk maps but not the
        # GeoPackage (the largest file). Each writer alone: test_each_writer_on_a_full_disk
        assert sizes["gisslip_run.gpkg"] > 1.1 * themis_maps
        failed_at = []
        for leave in (16 * 1024, int(themis_maps * 1.1)):
            with contextlib.suppress(FileNotFoundError):
                (fs / "filler").unlink()
            fill(fs, leave)
            done = subprocess.run([*GISSLIP, "run", str(REPO / "sample_data"), "-o", str(run_dir), "--from",
                                   "footprints"], capture_output=True, text=True, env=env)
            line = done.stderr.strip().splitlines()[-1] if done.stderr.strip() else ""
            assert done.returncode == 1 and line.startswith(f"gisslip: error: {run_dir}/") and "disk full" in line, \
                done.stderr[-2000:]
            output = line.removeprefix("gisslip: error: ").split(":")[0].split(" (and ")[0]
            rel = str(Path(output).relative_to(fs))
            now = snapshot(fs)
            assert sorted(now) == sorted(before)  # no temporary left, nothing removed
            # run.json is written first (and after each step): failing there, nothing changed
            later = list(before) if rel == "run/run.json" else written_order[written_order.index(rel):]
            assert {k: now[k] for k in later} == {k: before[k] for k in later}, line
            failed_at.append(rel)
        assert failed_at[0] != failed_at[-1], failed_at  # the free spaces stopped it at different outputs


def _write_footprints(out: Path) -> Path:
    import geopandas as gpd
    import shapely

    from gisslip.testing import SCENE_CRS
    from gisslip.vector_io import write_vector

    geoms = [shapely.Point(x, 0).buffer(2, quad_segs=16) for x in range(20000)]
    return write_vector(gpd.GeoDataFrame({"ti": np.arange(20000.0)}, geometry=geoms, crs=SCENE_CRS),
                        out / "footprints.gpkg", layer="gts_footprints")


def _write_fits(out: Path) -> Path:
    from gisslip._atomic import write_text_atomic

    return write_text_atomic(out / "gts_fits.csv", "footprint_id,ti\n" + "1,55.0\n" * 400_000)


def _write_dtm(out: Path) -> Path:
    from rasterio.transform import from_origin

    from gisslip.raster_io import write_raster
    from gisslip.testing import SCENE_CRS

    noise = np.random.default_rng(0).normal(-4500, 10, (2500, 2500)).astype(np.float32)  # incompressible
    return write_raster(out / "dtm.tif", noise, transform=from_origin(0, 0, 1, 1), crs=SCENE_CRS)


def _write_pyramid(out: Path) -> Path:
    from gisslip.layer import open_layer
    from gisslip.viewer.tiles import TilePyramid

    dtm = open_layer(REPO / "sample_data" / "dtm.tif", plugin="hirise_dtm")
    return TilePyramid.open(dtm, out / "viewer_tiles").folder


@pytest.mark.parametrize("writer", [_write_footprints, _write_fits, _write_dtm, _write_pyramid],
                         ids=["footprints", "fits", "raster", "viewer-pyramid"])
def test_each_writer_on_a_full_disk(tmp_path, writer):
    """Each writer in a file system with 200 KB left: DiskFullError naming its output; an
    earlier file (written with room) byte-identical; no temporary."""
    with small_fs(tmp_path / "fs", 60) as fs:
        first = writer(fs)
        if first.is_dir():  # the pyramid's cache folder: a build of a new one
            import shutil

            shutil.rmtree(first)
        before = snapshot(fs)
        fill(fs, 200 * 1024)
        with pytest.raises(DiskFullError) as err:
            writer(fs)
        assert str(err.value).startswith(str(first)) and "disk full" in str(err.value)
        assert snapshot(fs) == before


def test_disk_full_error_names_the_output():
    err = DiskFullError("/data/run/map.tif")
    assert str(err).startswith("/data/run/map.tif: disk full") and isinstance(err, OSError)
