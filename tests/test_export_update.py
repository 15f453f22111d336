"""A run's GeoPackage updated table by table (issue 27): only the changed tables replaced, in
one SQLite transaction, or (most cells changed) the file rebuilt with the kept tables copied;
the result equal to a fresh export table by table; a killed or failed update (a full disk)
leaves the earlier content."""

from __future__ import annotations

import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import geopandas as gpd
import numpy as np
import pytest
import rasterio
from test_disk_full import fill, small_fs
from test_export import make_run

from gisslip.errors import DiskFullError, GisslipError
from gisslip.export import export_run
from gisslip.export.update import update_run_export
from gisslip.testing import geopackage_differences, geopackage_digests, geopackage_rows
from gisslip.vector_io import write_vector

pytestmark = pytest.mark.xdist_group("export_update")


@pytest.fixture(scope="module")
def exported_run(tmp_path_factory) -> Path:
    """A small run (tests/test_export.py's), exported once by the update (whole, keys recorded)."""
    run = make_run(tmp_path_factory.mktemp("export_update"), size=200, n_footprints=10)
    assert update_run_export(run).mode == "full"
    return run


def _changed_run(exported_run: Path, root: Path, *, footprints: bool = True) -> Path:
    """A copy of the exported run (file times kept: its keys hold) with two of its layers
    changed: the footprints' TI (unless ``footprints`` is False) and the risk map's first band."""
    scene = root / "scene"
    shutil.copytree(exported_run.parent / "scene", scene)
    run = root / "run"
    shutil.copytree(exported_run, run)
    index = json.loads((run / "run.json").read_text())
    index["scene"] = str(scene.resolve())
    (run / "run.json").write_text(json.dumps(index))
    if footprints:
        fp = gpd.read_file(run / "footprints.gpkg")
        write_vector(fp.assign(ti=fp["ti"] * 1.5), run / "footprints.gpkg", layer="gts_footprints")
    with rasterio.open(run / "riskmap_worst.tif", "r+") as ds:
        ds.write((ds.read(1) * 0.5).astype(ds.dtypes[0]), 1)
    return run


def test_update_replaces_only_the_changed_tables_and_equals_a_fresh_export(exported_run, tmp_path):
    run = _changed_run(exported_run, tmp_path)
    gpkg = run / "gisslip_run.gpkg"
    with sqlite3.connect(gpkg) as con:
        dtm_root = con.execute("SELECT rootpage FROM sqlite_master WHERE name = 'dtm'").fetchone()
    done = update_run_export(run, whole_above=1.0)  # the risk map is 54 % of the cells: by default a whole export
    assert done.mode == "updated"
    assert set(done.replaced) == {"gts_footprints"} | {t for t in done.replaced if t.startswith("riskmap_")}
    assert len([t for t in done.replaced if t.startswith("riskmap_")]) == 5
    assert {"dtm", "themis_ti", "drives", "traverse"} <= set(done.kept)
    with sqlite3.connect(gpkg) as con:  # a kept table stays where it was in the file
        assert con.execute("SELECT rootpage FROM sqlite_master WHERE name = 'dtm'").fetchone() == dtm_root
        assert con.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
        assert con.execute("PRAGMA foreign_key_check").fetchall() == []
    export_run(run, tmp_path / "fresh.gpkg", record=False)
    assert geopackage_rows(gpkg) == geopackage_rows(tmp_path / "fresh.gpkg")
    assert geopackage_differences(gpkg, tmp_path / "fresh.gpkg") == []  # the streamed comparison agrees
    fp = gpd.read_file(gpkg, layer="gts_footprints")  # GDAL reads the replaced tables
    np.testing.assert_allclose(fp["ti"], gpd.read_file(run / "footprints.gpkg")["ti"])
    with rasterio.open(f"GPKG:{gpkg}:riskmap_expected_slip_pct") as a, \
            rasterio.open(f"GPKG:{tmp_path / 'fresh.gpkg'}:riskmap_expected_slip_pct") as b:
        np.testing.assert_array_equal(a.read(), b.read())
    again = update_run_export(run)  # nothing changed: no table replaced
    assert again.mode == "updated" and again.replaced == ()


def _raw_rows(gpkg: Path, table: str) -> list[tuple]:
    with sqlite3.connect(gpkg) as con:
        return con.execute(f'SELECT * FROM "{table}" ORDER BY 1').fetchall()


def test_a_change_of_most_cells_rebuilds_the_file_with_the_kept_tables_copied(exported_run, tmp_path):
    """A change of most cells (a refitted model's maps): the file is written anew and renamed,
    the changed tables by the fresh export's writers, the kept ones copied as they were stored."""
    run = _changed_run(exported_run, tmp_path)
    gpkg = run / "gisslip_run.gpkg"
    earlier = tmp_path / "earlier.gpkg"
    shutil.copy2(gpkg, earlier)
    inode = gpkg.stat().st_ino
    done = update_run_export(run)
    assert done.mode == "rebuilt"
    assert set(done.replaced) == {"gts_footprints"} | {t for t in done.replaced if t.startswith("riskmap_")}
    assert len([t for t in done.replaced if t.startswith("riskmap_")]) == 5
    assert {"dtm", "themis_ti", "drives", "traverse"} <= set(done.kept)
    assert gpkg.stat().st_ino != inode  # renamed onto the target: a reader holding the earlier file keeps it whole
    assert not list(run.glob(".gisslip_run.gpkg.*"))
    with sqlite3.connect(gpkg) as con:
        assert con.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
        assert con.execute("PRAGMA foreign_key_check").fetchall() == []
    export_run(run, tmp_path / "fresh.gpkg", record=False)
    assert geopackage_rows(gpkg) == geopackage_rows(tmp_path / "fresh.gpkg")
    assert geopackage_differences(gpkg, tmp_path / "fresh.gpkg") == []
    # the kept tables byte for byte the earlier file's and a fresh one's
    for kept in ("dtm", "themis_ti", "drives", "rtree_drives_geom_node"):
        assert _raw_rows(gpkg, kept) == _raw_rows(earlier, kept) == _raw_rows(tmp_path / "fresh.gpkg", kept), kept
    changed = "riskmap_expected_slip_pct"  # a changed input's table is written again, not copied
    assert _raw_rows(gpkg, changed) == _raw_rows(tmp_path / "fresh.gpkg", changed) != _raw_rows(earlier, changed)
    fp = gpd.read_file(gpkg, layer="gts_footprints")  # GDAL reads the written and the copied tables
    np.testing.assert_allclose(fp["ti"], gpd.read_file(run / "footprints.gpkg")["ti"])
    assert len(gpd.read_file(gpkg, layer="drives")) == len(gpd.read_file(earlier, layer="drives"))
    with rasterio.open(f"GPKG:{gpkg}:dtm") as a, rasterio.open(f"GPKG:{earlier}:dtm") as b:
        np.testing.assert_array_equal(a.read(), b.read())
    again = update_run_export(run)  # the keys describe the rebuilt file: nothing replaced
    assert again.mode == "updated" and again.replaced == ()


def test_a_rebuild_that_keeps_every_vector_table_copies_the_gpkg_tables_they_need(exported_run, tmp_path):
    """Only the risk map changed (a model refitted on the same drives): the new file's own
    tables are coverages, and the feature tables come from the earlier file with their
    R-trees, triggers and ``gpkg_*`` rows (feature counts, extensions)."""
    run = _changed_run(exported_run, tmp_path, footprints=False)
    gpkg = run / "gisslip_run.gpkg"
    done = update_run_export(run)
    assert done.mode == "rebuilt" and all(t.startswith("riskmap_") for t in done.replaced), done.replaced
    assert {"gts_footprints", "drives", "traverse", "dtm"} <= set(done.kept)
    export_run(run, tmp_path / "fresh.gpkg", record=False)
    assert geopackage_rows(gpkg) == geopackage_rows(tmp_path / "fresh.gpkg")
    with sqlite3.connect(gpkg) as con:
        count = con.execute("SELECT feature_count FROM gpkg_ogr_contents WHERE table_name = 'drives'").fetchone()
        assert count == (len(gpd.read_file(gpkg, layer="drives")),) and count[0] > 0
        assert con.execute("PRAGMA integrity_check").fetchall() == [("ok",)]


_REBUILD = "import sys; from gisslip.export.update import update_run_export; update_run_export(sys.argv[1])"


def test_a_killed_rebuild_leaves_the_earlier_file_and_its_temporary_is_removed(exported_run, tmp_path):
    run = _changed_run(exported_run, tmp_path)
    gpkg = run / "gisslip_run.gpkg"
    before, raw = geopackage_rows(gpkg), gpkg.read_bytes()
    proc = subprocess.Popen([sys.executable, "-c", _REBUILD, str(run)], stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while not list(run.glob(".gisslip_run.gpkg.*")) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""  # killed while it writes the new file
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert gpkg.read_bytes() == raw and geopackage_rows(gpkg) == before
    assert update_run_export(run).mode == "rebuilt"
    assert not list(run.glob(".gisslip_run.gpkg.*"))  # the killed rebuild's temporary removed
    export_run(run, tmp_path / "fresh.gpkg", record=False)
    assert geopackage_rows(gpkg) == geopackage_rows(tmp_path / "fresh.gpkg")


def test_a_file_changed_by_another_program_is_exported_whole(exported_run, tmp_path):
    run = _changed_run(exported_run, tmp_path)
    gpkg = run / "gisslip_run.gpkg"
    with sqlite3.connect(gpkg) as con:  # QGIS saved a style, say
        con.execute("UPDATE layer_styles SET description = 'edited' WHERE id = 1")
    assert update_run_export(run).mode == "full"
    with sqlite3.connect(gpkg) as con:
        assert con.execute("SELECT count(*) FROM layer_styles WHERE description = 'edited'").fetchone() == (0,)


def test_the_streamed_comparison_finds_a_changed_tile_or_row_whatever_the_row_order(exported_run, tmp_path):
    a, b = tmp_path / "a.gpkg", tmp_path / "b.gpkg"
    shutil.copy(exported_run / "gisslip_run.gpkg", a)
    with sqlite3.connect(a) as con:  # b: the tables' rows written in the reverse order, time stamps moved on
        # (not the tables GDAL's R-tree triggers guard: they call GDAL's functions)
        tables = [r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table' AND "
                                            "name NOT LIKE 'sqlite_%' AND name NOT LIKE 'rtree_%' AND sql NOT LIKE "
                                            "'CREATE VIRTUAL%' AND name NOT IN (SELECT tbl_name FROM sqlite_master "
                                            "WHERE type = 'trigger' AND instr(sql, 'ST_'))")]
    assert {"dtm", "gpkg_contents", "layer_styles"} <= set(tables)
    shutil.copy(a, b)
    with sqlite3.connect(b) as con:
        for t in tables:
            con.execute(f'CREATE TEMP TABLE x AS SELECT * FROM "{t}" ORDER BY rowid DESC')
            con.execute(f'DELETE FROM "{t}"')
            con.execute(f'INSERT INTO "{t}" SELECT * FROM x')
            con.execute("DROP TABLE x")
        con.execute("UPDATE gpkg_contents SET last_change = '2030-01-01T00:00:00.000Z'")
        assert con.execute('SELECT count(*) FROM "dtm"').fetchone()[0] > 1
    assert geopackage_differences(a, b) == [] and geopackage_rows(a) == geopackage_rows(b)
    with sqlite3.connect(b) as con:  # one byte of one tile, one slip of the training table
        tile_id, blob = con.execute("SELECT id, tile_data FROM dtm ORDER BY id DESC LIMIT 1").fetchone()
        con.execute("UPDATE dtm SET tile_data = ? WHERE id = ?", (blob[:-1] + bytes([blob[-1] ^ 1]), tile_id))
        con.execute("UPDATE training_table SET slip_pct = slip_pct + 1e-9 WHERE rowid = 3")
    assert geopackage_differences(a, b) == ["dtm", "training_table"]
    with sqlite3.connect(b) as con:  # a table only one file holds
        con.execute("CREATE TABLE extra (v BLOB)")
    assert geopackage_differences(a, b, ignore=("dtm",)) == ["extra", "training_table"]
    assert geopackage_digests(a)["dtm"][0] == geopackage_digests(b)["dtm"][0]  # as many tiles, one changed


def test_the_streamed_comparison_holds_a_batch_of_rows_not_a_table(exported_run, tmp_path):
    import tracemalloc

    a = tmp_path / "big.gpkg"
    shutil.copy(exported_run / "gisslip_run.gpkg", a)
    rng = np.random.default_rng(0)
    with sqlite3.connect(a) as con:  # 24 MB of tiles
        con.execute("CREATE TABLE big (id INTEGER PRIMARY KEY, tile_data BLOB)")
        con.executemany("INSERT INTO big (tile_data) VALUES (?)", ((rng.bytes(1 << 16),) for _ in range(384)))
    tracemalloc.start()
    try:
        digests = geopackage_digests(a, batch=8)
        streamed = tracemalloc.get_traced_memory()[1]
        tracemalloc.reset_peak()
        whole = geopackage_rows(a)
        held = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert digests["big"][0] == len(whole["big"]) == 384
    assert streamed < 4 << 20 < 24 << 20 < held, (streamed, held)


_UPDATE = ("import sys; from gisslip.export.update import update_run_export; "
           "update_run_export(sys.argv[1], whole_above=1.0)")


def test_a_killed_update_leaves_the_earlier_content_and_readers_see_it_whole(exported_run, tmp_path):
    """A reader holds the file while an update runs: the update writes its journal and waits
    to commit; the reader sees the earlier tables throughout; the update is killed there; the
    file has its earlier content, and the next update makes it equal to a fresh export."""
    run = _changed_run(exported_run, tmp_path)
    gpkg = run / "gisslip_run.gpkg"
    before = geopackage_rows(gpkg)
    reader = sqlite3.connect(gpkg, isolation_level=None)
    reader.execute("BEGIN")
    seen = reader.execute("SELECT ti FROM gts_footprints ORDER BY fid").fetchall()  # a shared lock, as QGIS holds
    proc = subprocess.Popen([sys.executable, "-c", _UPDATE, str(run)], stderr=subprocess.PIPE)
    journal = gpkg.with_name(gpkg.name + "-journal")
    deadline = time.monotonic() + 120
    while not journal.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    assert journal.exists(), proc.stderr.read() if proc.stderr else ""
    time.sleep(0.2)
    assert proc.poll() is None  # waiting for the reader to let go
    assert reader.execute("SELECT ti FROM gts_footprints ORDER BY fid").fetchall() == seen
    assert [tuple(r) for r in reader.execute("SELECT count(*) FROM riskmap_expected_slip_pct")] == \
        [(len(before["riskmap_expected_slip_pct"]),)]
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    reader.execute("COMMIT")
    reader.close()
    assert geopackage_rows(gpkg) == before  # what the killed update began is not in the file
    again = update_run_export(run, whole_above=1.0)  # the file is as its keys say: the changed tables replaced
    assert again.mode == "updated" and "gts_footprints" in again.replaced and "dtm" in again.kept
    assert not journal.exists()
    export_run(run, tmp_path / "fresh.gpkg", record=False)
    assert geopackage_rows(gpkg) == geopackage_rows(tmp_path / "fresh.gpkg")
    assert not list(run.glob(".gisslip_run.gpkg.*"))  # the killed update's scratch file removed


@pytest.mark.parametrize("whole_above, mode", [(None, "rebuilt"), (1.0, "updated")], ids=["rebuilt", "in_place"])
def test_an_update_on_a_full_disk_fails_cleanly(exported_run, tmp_path, whole_above, mode):
    kwargs = {} if whole_above is None else {"whole_above": whole_above}
    with small_fs(tmp_path / "fs", 40) as fs:
        run = _changed_run(exported_run, fs / "r")
        gpkg = run / "gisslip_run.gpkg"
        before, raw = geopackage_rows(gpkg), gpkg.read_bytes()
        fill(fs, 16 * 1024)
        with pytest.raises(DiskFullError, match="disk full") as err:
            update_run_export(run, **kwargs)
        assert str(gpkg) in str(err.value)
        assert gpkg.read_bytes() == raw and geopackage_rows(gpkg) == before
        assert not list(run.glob(".gisslip_run.gpkg.*")) and not gpkg.with_name(gpkg.name + "-journal").exists()
        (fs / "filler").unlink()
        assert update_run_export(run, **kwargs).mode == mode  # the keys still describe the earlier file
        shutil.rmtree(run.parent)


def test_a_writer_holding_the_file_is_named_not_waited_on_forever(exported_run, tmp_path, monkeypatch):
    import gisslip.export.update as update

    run = _changed_run(exported_run, tmp_path)
    gpkg = run / "gisslip_run.gpkg"
    before = geopackage_rows(gpkg)
    holder = sqlite3.connect(gpkg, isolation_level=None)  # QGIS in an edit session, say
    holder.execute("BEGIN IMMEDIATE")
    monkeypatch.setattr(update, "BUSY_TIMEOUT_S", 0.5)
    try:
        with pytest.raises(GisslipError, match="another program kept the GeoPackage locked") as err:
            update.update_run_export(run, whole_above=1.0)
        assert str(gpkg) in str(err.value)
    finally:
        holder.execute("ROLLBACK")
        holder.close()
    assert geopackage_rows(gpkg) == before
