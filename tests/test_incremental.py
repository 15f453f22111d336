"""Incremental runs (issue 27): a run updated with new sols equals a fresh run of the same scene.

The sample is cut before sol 983 (:func:`gisslip.scene_sols.cut_scene`) and run; the cut's
tables then get the sols from 983 on, as a new day's products would bring them, and the
same run folder is updated; a fresh run of the whole scene is the reference: fits, the
training table, Table II, every model and every map's pixels and tags must be equal.
"""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import geopandas as gpd
import numpy as np
import pandas as pd
import pytest
import rasterio

from gisslip.pipeline import run_chain
from gisslip.run import read_index
from gisslip.scene_sols import cut_scene, scene_sols

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data"
# three chain runs on the sample in the module's fixture: minutes on a loaded machine
pytestmark = [pytest.mark.xdist_group("incremental"), pytest.mark.timeout(1800)]


def _quiet(_line: str) -> None:
    pass


def _cut(scene: Path, before_sol: int) -> None:
    """The sample cut before ``before_sol``, its chain without the run's GeoPackage and Fig. 2
    plots (outputs no test here reads; the GeoPackage's update is tests/test_export_update.py's)."""
    cut_scene(SAMPLE, scene, before_sol)
    manifest = scene / "scene.toml"
    text = manifest.read_text()
    if "[chain]" not in text:  # a cut into an existing cut keeps its manifest
        manifest.unlink()  # a file of the cut's own, never the sample's through a link
        manifest.write_text(text + "\n[chain]\nexport = false\nfig2_examples = 0\n")
    assert "[chain]" not in (SAMPLE / "scene.toml").read_text()


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """(updated run, fresh run, the first run's index, the update's index)."""
    root = tmp_path_factory.mktemp("incremental")
    scene, fresh_scene = root / "scene", root / "fresh_scene"
    _cut(scene, 983)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run_chain(scene, root / "run", log=_quiet)
        first = read_index(root / "run")
        _cut(scene, 10**6)  # the sols from 983 on arrive
        run_chain(scene, root / "run", log=_quiet)
        shutil.copytree(scene, fresh_scene, symlinks=True)
        run_chain(fresh_scene, root / "fresh", log=_quiet)
    return root / "run", root / "fresh", first, read_index(root / "run")


def _frames_equal(a: Path, b: Path) -> None:
    x, y = gpd.read_file(a), gpd.read_file(b)
    pd.testing.assert_frame_equal(pd.DataFrame(x.drop(columns="geometry")), pd.DataFrame(y.drop(columns="geometry")))
    assert x.geometry.geom_equals_exact(y.geometry, 0).all()


def test_cut_scene_holds_only_the_sols_before_the_cut(tmp_path):
    cut = cut_scene(SAMPLE, tmp_path / "cut", 983)
    sols = scene_sols(cut)
    assert max(sols) == 982 and set(sols) == {s for s in scene_sols(SAMPLE) if s < 983}
    series = pd.read_csv(cut / "gts_series.csv.gz")
    assert set(series["footprint_id"]) <= set(gpd.read_file(cut / "gts_footprints.gpkg")["footprint_id"])


def test_update_equals_a_fresh_run(runs):
    run, fresh, _, _ = runs
    for name in ("footprints.gpkg", "footprints_ti.gpkg", "drives_matched.gpkg"):
        _frames_equal(run / name, fresh / name)
    for name in ("training_table.csv", "gts_fits.csv"):
        assert (run / name).read_bytes() == (fresh / name).read_bytes(), name
    for model in sorted((fresh / "models").glob("*.json")):
        assert (run / "models" / model.name).read_bytes() == model.read_bytes(), model.name
    a, b = json.loads((run / "table2.json").read_text()), json.loads((fresh / "table2.json").read_text())
    for d in (a, b):
        d["info"].pop("seconds"), d["info"].pop("plot_seconds", None)
    assert a == b
    maps = sorted(fresh.glob("riskmap*.tif"))
    assert len(maps) == 6
    for path in maps:
        with rasterio.open(run / path.name) as x, rasterio.open(path) as y:
            np.testing.assert_array_equal(x.read(), y.read())
            tags = [{k: v.replace(str(r.parent / "fresh_scene"), "SCENE").replace(str(r.parent / "scene"), "SCENE")
                     .replace(str(r), "RUN") for k, v in d.tags().items()} for d, r in ((x, run), (y, fresh))]
            assert tags[0] == tags[1]


def test_update_keeps_the_unchanged_footprints_and_records_itself(runs):
    run, _, first, index = runs
    steps = index["steps"]
    new = gpd.read_file(SAMPLE / "gts_footprints.gpkg")
    n_new = int((new["sol"] >= 983).sum())
    assert steps["footprints"]["summary"]["done"] == n_new == steps["ti_fits"]["summary"]["done"]
    assert steps["ti_fits"]["summary"]["kept"] == len(new) - n_new
    assert first["generation"] == 1 and index["generation"] == 2
    entry = index["last_update"]
    assert entry["update"] == 2 and entry["sols_added"] == [s for s in scene_sols(SAMPLE) if s >= 983]
    assert entry["footprints_added"] == n_new and entry["model_refitted"] is True
    assert entry["steps"]["footprints"] == "updated" and entry["steps"]["other_terrain"] == "rerun"
    assert set(entry["riskmaps"]) == {p.stem.replace("riskmap", "slip_risk") for p in run.glob("riskmap*.tif")}
    assert all(m["cells_changed"] > 0 for m in entry["riskmaps"].values())
    assert entry["summary"].startswith(f"{len(entry['sols_added'])} sols added: {n_new} footprints, model refitted")
    assert not list(run.glob(".*.old"))  # the old maps' links are gone


def test_gts_map_update_renders_only_the_blocks_near_changed_footprints(runs, tmp_path):
    """One footprint's TI changes: the blocks within reach of it are computed, the others'
    tiles copied from the map as it was; the file's pixels equal a fresh render's."""
    from gisslip import riskmap
    from gisslip.incremental import changed_bounds, footprint_state

    run, _, _, _ = runs
    before, after = tmp_path / "before.gpkg", tmp_path / "after.gpkg"
    fits = gpd.read_file(run / "footprints_ti.gpkg")
    fits.to_file(before, layer="gts_footprints")
    sand = np.flatnonzero((fits["terrain_class"] == 1).to_numpy() & np.isfinite(fits["ti"].to_numpy()))
    fits.loc[sand[0], "ti"] = float(fits.loc[sand[0], "ti"]) * 1.5
    fits.to_file(after, layer="gts_footprints")
    common = dict(classes=SAMPLE / "terrain_classes.tif", footprint_max_distance_m=50.0, block_size=512,
                  threads=1)
    model = run / "models" / "two_expert_gts_resampling.json"
    old = riskmap.render(model, SAMPLE / "dtm.tif", before, tmp_path / "map.tif", **common)
    fresh = riskmap.render(model, SAMPLE / "dtm.tif", after, tmp_path / "fresh.tif", **common)
    with rasterio.open(tmp_path / "map.tif") as x, rasterio.open(tmp_path / "fresh.tif") as y:
        assert not np.array_equal(x.read(1), y.read(1), equal_nan=True)  # the change shows in the map
    update = riskmap.Update((tmp_path / "map.tif",), changed_bounds(footprint_state(before), footprint_state(after),
                                                                    52.0))
    new = riskmap.render(model, SAMPLE / "dtm.tif", after, tmp_path / "map.tif", update=update, **common)
    assert old.seconds["reused_blocks"] == 0 and fresh.seconds["reused_blocks"] == 0
    assert 0 < new.seconds["reused_blocks"] < 12  # 3 x 4 blocks of 512 cells: most copied
    assert new.flag_counts == fresh.flag_counts
    with rasterio.open(tmp_path / "map.tif") as x, rasterio.open(tmp_path / "fresh.tif") as y:
        np.testing.assert_array_equal(x.read(), y.read())
        assert x.tags() == y.tags()
    # the whole file, header, overviews and tiles, is the fresh render's byte for byte
    assert (tmp_path / "map.tif").read_bytes() == (tmp_path / "fresh.tif").read_bytes()


def test_a_run_with_nothing_new_is_no_update(runs):
    run, _, _, index = runs
    scene = Path(index["scene"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        summary = run_chain(scene, run, log=_quiet)
    again = read_index(run)
    assert summary["update"] == {} and again["generation"] == index["generation"] == 2
    assert len(again["history"]) == 2 and again["last_update"] == index["last_update"]


def test_a_new_themis_raster_rerenders_the_themis_maps(runs, tmp_path):
    """The THEMIS-gated maps' cache key holds the THEMIS raster (it once held only the model, the
    DTM and the classes): a new mosaic that differs only away from the drives leaves the model
    as it was, and the maps must still be rendered from the new TI."""
    from rasterio.features import geometry_mask

    _, fresh, _, _ = runs
    scene, run = tmp_path / "scene", tmp_path / "run"
    shutil.copytree(read_index(fresh)["scene"], scene, symlinks=True)
    shutil.copytree(fresh, run, symlinks=True)
    themis = scene / "themis_ti.tif"
    with rasterio.open(themis) as src:  # a copy, never the input: the scene's file may be a link
        profile, ti = src.profile, src.read()
        near = gpd.read_file(scene / "drives.gpkg").to_crs(src.crs).buffer(500.0)
        far = geometry_mask(near, out_shape=ti.shape[1:], transform=src.transform)
    assert 0.2 < far.mean() < 0.95
    themis.unlink()
    with rasterio.open(themis, "w", **profile) as dst:
        dst.write(np.where(far & np.isfinite(ti) & (ti > 0), ti * 1.05, ti).astype(ti.dtype))
    model = (run / "models").glob("*themis*.json")
    models_before = {p.name: p.read_bytes() for p in model}
    with rasterio.open(run / "riskmap_worst.tif") as src:
        before = src.read(1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run_chain(scene, run, log=_quiet)  # the whole chain: --only would force the step
    assert {p.name: p.read_bytes() for p in (run / "models").glob("*themis*.json")} == models_before
    with rasterio.open(run / "riskmap_worst.tif") as src:
        assert not np.array_equal(src.read(1), before, equal_nan=True)
