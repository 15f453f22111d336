"""Every chain setting is a ChainConfig field and part of the cache key of the step that uses it.

The fast test checks the table the keys are built from (:data:`gisslip.pipeline.STEP_SETTINGS`);
the whole-chain test runs the chain on a small cut of the sample (its first sols, its rasters
cropped around them), then changes each setting in turn and sees the step that uses it run
again while the steps before it are reused. ``run_chain(only=...)`` forces the steps it selects,
so the whole chain runs each time.
"""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import pytest

from gisslip.pipeline import STEP_SETTINGS, STEP_SWITCHES, ChainConfig, run_chain, step_settings
from gisslip.run import read_index

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data"

#: A changed value of every setting, each valid for the small scene (a new field needs one here).
CHANGED = {
    "match_distance_m": 90.0,
    "headings_deg": (0.0, 180.0),
    "slip_limit_pct": 25.0,
    "default_model": "two_expert_gts_no_resampling",
    "models": ("single", "two_expert_gts", "two_expert_themis"),
    "riskmaps": False,
    "export": True,
    "fig2_examples": 1,
    "fit_grid": (24, 10),
    "fit_ls_rounding_deg": 3.0,
    "tau": 0.4,
    "tau_table": "tau.csv",
    "pressure_pa": 700.0,
    "mission": "none",
    "thermal_spinup": "seasonal",
    "footprint_max_distance_m": 40.0,
    "uncertainty": True,
    "dtm_vertical_precision_m": 0.3,
    "themis_ti_error": 0.15,
}
#: The chain's steps in order, as run.json names them.
ORDER = ("footprints", "ti_fits", "match", "slip_report", "other_terrain", "riskmap_gts", "riskmaps_themis", "export")


def test_every_setting_is_in_a_step_key_or_a_switch():
    fields = {f.name for f in dataclasses.fields(ChainConfig)}
    assert set(CHANGED) == fields
    keyed = {name for names in STEP_SETTINGS.values() for name in names}
    assert keyed | set(STEP_SWITCHES) == fields and not keyed & set(STEP_SWITCHES)
    assert set(STEP_SETTINGS) <= set(ORDER)
    base = ChainConfig()
    for step, names in STEP_SETTINGS.items():
        for name in names:
            changed = dataclasses.replace(base, **{name: CHANGED[name]})
            assert step_settings(changed, step) != step_settings(base, step), (step, name)
        others = [n for n in CHANGED if n not in names]
        untouched = dataclasses.replace(base, **{n: CHANGED[n] for n in others})
        assert step_settings(untouched, step) == step_settings(base, step), step


def test_a_dust_table_enters_the_key_by_name_not_by_where_the_scene_is():
    a, b = ChainConfig(tau_table="/one/scene/tau.csv"), ChainConfig(tau_table="/another/scene/tau.csv")
    assert step_settings(a, "footprints") == step_settings(b, "footprints")


def small_scene(folder: Path, before_sol: int = 700, margin_m: float = 60.0) -> Path:
    """The sample's sols before ``before_sol``, its rasters cropped to their footprints and drives."""
    import geopandas as gpd
    import numpy as np
    import rasterio
    from rasterio.windows import Window, from_bounds

    from gisslip.scene_sols import cut_scene

    scene = cut_scene(SAMPLE, folder, before_sol)
    shapes = [*gpd.read_file(scene / "gts_footprints.gpkg").geometry, *gpd.read_file(scene / "drives.gpkg").geometry]
    x0, y0, x1, y1 = gpd.GeoSeries(shapes).total_bounds
    for name in ("dtm.tif", "terrain_classes.tif", "ortho.tif", "themis_ti.tif"):
        path = scene / name
        with rasterio.open(path) as ds:
            win = from_bounds(x0 - margin_m, y0 - margin_m, x1 + margin_m, y1 + margin_m, ds.transform)
            win = win.round_offsets().round_lengths().intersection(Window(0, 0, ds.width, ds.height))
            data, profile, tags, units = ds.read(window=win), ds.profile, ds.tags(), ds.units
            profile.update(width=win.width, height=win.height, transform=ds.window_transform(win))
        path.unlink()  # a link to the sample's file
        with rasterio.open(path, "w", **profile) as out:
            out.write(data)
            out.update_tags(**tags)
            for band, unit in enumerate(units, 1):
                out.set_band_unit(band, unit or "")
    sols = np.arange(400, 1200, 50)
    (scene / "tau.csv").write_text("sol,tau\n" + "".join(f"{s},{0.45 + 0.001 * (s % 7)}\n" for s in sols))
    return scene


@pytest.mark.chain_full
@pytest.mark.xdist_group("chain_settings")
def test_each_setting_reruns_the_step_that_uses_it(tmp_path):
    """Each setting changed alone, from the last run's settings: the steps keyed on it run again,
    those before the first of them are reused."""
    scene, out = small_scene(tmp_path / "scene"), tmp_path / "run"
    config = ChainConfig(export=False, fig2_examples=2)
    outcomes: dict[str, dict[str, str]] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run_chain(scene, out, config=config, log=lambda _: None)
        generation = read_index(out)["generation"]
        for name in [n for names in STEP_SETTINGS.values() for n in names]:
            if name in outcomes:
                continue
            config = dataclasses.replace(config, **{name: CHANGED[name]})
            run_chain(scene, out, config=config, log=lambda _: None)
            index = read_index(out)
            # a run that changed nothing records no update: every step reused
            outcomes[name] = index["last_update"]["steps"] if index["generation"] > generation else {}
            generation = index["generation"]
    for name, seen in outcomes.items():
        steps = [s for s, names in STEP_SETTINGS.items() if name in names]
        first = min(ORDER.index(s) for s in steps)
        assert all(seen.get(s) in ("rerun", "updated") for s in steps), (name, seen)
        assert all(seen.get(s) == "reused" for s in ORDER[:first] if s in seen), (name, seen)
