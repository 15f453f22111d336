"""The run folder's STAC 1.0 catalog: written by ``gisslip run`` (the demo) and ``gisslip export --stac``,
valid against the STAC schemas kept in the repository (offline, pystac), its values those of the files."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rasterio
from pyproj import CRS
from stac_validation import offline_validator, validate_catalog

from gisslip.crs import is_mars

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("demo")]


def _items(catalog: Path) -> dict[str, dict]:
    cat = json.loads(catalog.read_text())
    return {link["title"]: json.loads((catalog.parent / link["href"]).read_text())
            for link in cat["links"] if link["rel"] == "item"}


@pytest.fixture(scope="module")
def demo_stac(sample_run):
    out, _ = sample_run
    return out, out / "stac" / "catalog.json"


def test_the_run_writes_a_catalog_valid_against_the_stac_schemas_offline(demo_stac):
    out, catalog = demo_stac
    checked = validate_catalog(catalog)
    assert set(checked) == {
        "https://schemas.stacspec.org/v1.0.0/catalog-spec/json-schema/catalog.json",
        "https://schemas.stacspec.org/v1.0.0/item-spec/json-schema/item.json",
        "https://stac-extensions.github.io/projection/v1.1.0/schema.json",
        "https://stac-extensions.github.io/raster/v1.1.0/schema.json",
        "https://stac-extensions.github.io/file/v2.1.0/schema.json",
        "https://stac-extensions.github.io/ssys/v1.0.0/schema.json",
    }
    items = _items(catalog)
    # an item per product: risk maps, GeoPackages, tables, figures
    assert {"riskmap_worst.tif", "riskmap_h090.tif", "riskmap_gts_worst.tif", "gisslip_run.gpkg",
            "training_table.csv", "gts_fits.csv", "table2.json", "fig7_slip_vs_slope.png"} <= set(items)
    assert any(t.startswith("figures/") for t in items)
    assert "run.json" not in items
    index = json.loads((out / "run.json").read_text())
    assert index["files"]["stac_catalog"] == "stac/catalog.json"


def test_items_say_what_the_files_hold(demo_stac):
    out, catalog = demo_stac
    items = _items(catalog)
    for title, item in items.items():
        path = out / title
        asset = item["assets"]["data"]
        assert (catalog.parent / item["id"] / asset["href"]).resolve() == path.resolve()
        assert asset["file:size"] == path.stat().st_size
        assert asset["file:checksum"] == "1220" + hashlib.sha256(path.read_bytes()).hexdigest()
        props = item["properties"]
        assert props["ssys:targets"] == ["Mars"] and props["proj:epsg"] is None
        crs = CRS.from_wkt(props["proj:wkt2"])
        assert is_mars(crs) and crs.to_epsg() is None
    risk = items["riskmap_worst.tif"]
    bands = risk["assets"]["data"]["raster:bands"]
    assert risk["assets"]["data"]["type"] == "image/tiff; application=geotiff; profile=cloud-optimized"
    with rasterio.open(out / "riskmap_worst.tif") as ds:
        assert CRS.from_wkt(risk["properties"]["proj:wkt2"]) == CRS.from_wkt(ds.crs.to_wkt())
        assert risk["properties"]["proj:shape"] == [ds.height, ds.width]
        assert risk["properties"]["proj:transform"] == list(ds.transform)[:6]
        assert len(bands) == ds.count
        for i, band in enumerate(bands, start=1):
            v = ds.read(i, masked=True).astype(np.float64).compressed()
            v = v[np.isfinite(v)]
            assert band["data_type"] == ds.dtypes[i - 1] and band["nodata"] == "nan"
            assert band["unit"] == ds.units[i - 1]
            st = band["statistics"]
            assert st["minimum"] == pytest.approx(v.min(), rel=1e-6, abs=1e-9)
            assert st["maximum"] == pytest.approx(v.max(), rel=1e-6, abs=1e-9)
            assert st["mean"] == pytest.approx(v.mean(), rel=1e-5, abs=1e-9)
            assert st["stddev"] == pytest.approx(v.std(), rel=1e-4, abs=1e-9)
    # lon/lat footprint of the risk map on Mars, around Gale
    x0, y0, x1, y1 = risk["bbox"]
    assert 137.2 < x0 < x1 < 137.6 and -4.8 < y0 < y1 < -4.5


def test_the_run_keeps_each_products_digest_for_the_next_one(demo_stac):
    """The chain's step keys, the export's provenance and the catalog share one digest per file,
    kept in the run for the next one: every map's is there, and is the catalog's. (Whether a
    later process reads the maps again depends on their identity, which other tests' hard links
    of this shared run change: tests/test_digest.py tests that.)"""
    from gisslip.digest import RUN_STORE

    out, catalog = demo_stac
    items = _items(catalog)
    kept = {Path(k).name: v[1] for k, v in json.loads((out / RUN_STORE).read_text())["files"].items()
            if Path(k).parent.resolve() == out.resolve()}
    maps = sorted(out.glob("riskmap_*.tif"))
    assert len(maps) >= 6
    for path in maps:
        assert "1220" + kept[path.name] == items[path.name]["assets"]["data"]["file:checksum"]


def test_datetimes_are_those_of_the_sols(demo_stac, sample_run):
    import geopandas as gpd

    from gisslip.thermal.orbit import utc_jd_from_msl_sol

    out, catalog = demo_stac
    sols = gpd.read_file(out / "drives_matched.gpkg")["sol"]
    props = _items(catalog)["training_table.csv"]["properties"]
    assert props["datetime"] is None
    start, end = props["start_datetime"], props["end_datetime"]
    # the sample's data span sols 500-1000 (Curiosity, 2014-01 to 2015-05)
    assert start[:7] == "2014-01" and end[:7] == "2015-05", (start, end)
    first = float(utc_jd_from_msl_sol(float(sols.min()), 0.0))
    unix = (first - 2440587.5) * 86400.0
    import datetime as dt

    assert dt.datetime.fromtimestamp(unix, tz=dt.timezone.utc).strftime("%Y-%m-%d") >= start[:10]


@pytest.mark.parametrize("edit, field", [
    (lambda d: d["properties"].update({"proj:epsg": "Mars"}), "proj:epsg"),
    (lambda d: d["properties"].pop("ssys:targets"), "ssys:targets"),
    (lambda d: d["assets"]["data"].update({"file:checksum": "not hex"}), "file:checksum"),
    (lambda d: d["assets"]["data"]["raster:bands"][0].update({"data_type": "float33"}), "data_type"),
    (lambda d: d["properties"].update({"start_datetime": "sol 500"}), "start_datetime"),
], ids=["epsg", "ssys", "checksum", "raster", "datetime"])
def test_the_offline_validation_finds_a_broken_item(demo_stac, edit, field):
    from pystac.errors import STACValidationError
    from pystac.validation import validate_dict

    _, catalog = demo_stac
    item = _items(catalog)["riskmap_worst.tif"]
    validate_dict(json.loads(json.dumps(item)), validator=offline_validator())
    edit(item)
    with pytest.raises(STACValidationError):
        validate_dict(item, validator=offline_validator())


def test_export_stac_writes_the_catalog_of_a_run_folder(sample_run, tmp_path):
    out, _ = sample_run
    run = tmp_path / "run"
    shutil.copytree(out, run, ignore=shutil.ignore_patterns("stac", "gisslip_run.gpkg"))
    env = {**os.environ, "GISSLIP_PROGRESS": "0"}
    proc = subprocess.run([sys.executable, "-m", "gisslip.cli", "export", str(run), "--no-overviews", "--stac"],
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert f"stac: {run / 'stac' / 'catalog.json'}" in proc.stdout
    items = _items(run / "stac" / "catalog.json")
    assert "gisslip_run.gpkg" in items and "riskmap_worst.tif" in items
    validate_catalog(run / "stac" / "catalog.json")
