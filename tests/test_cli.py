"""The command line: subcommands, outputs, one-line errors and exit codes."""

import subprocess
import sys

import geopandas as gpd
import pandas as pd
import pytest
from conftest import REPO

from gisslip.cli import main
from gisslip.crs import same_crs

SAMPLE = REPO / "sample_data"


def gisslip(*args, **kw):
    return subprocess.run([sys.executable, "-m", "gisslip.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=300, **kw)


def test_help_lists_the_subcommands():
    proc = gisslip("--help")
    assert proc.returncode == 0
    for cmd in ("footprints", "info", "demo", "rems-ti", "slip-report", "export", "view", "make-sample"):
        assert cmd in proc.stdout


def test_footprints_for_the_sample_waypoints_are_written_as_a_geopackage(tmp_path):
    out = tmp_path / "fp.gpkg"
    proc = gisslip("footprints", SAMPLE / "poses.csv", "-o", out)
    assert proc.returncode == 0, proc.stderr
    fp = gpd.read_file(out)
    poses = pd.read_csv(SAMPLE / "poses.csv")
    assert len(fp) == len(poses)
    assert same_crs(fp.crs, "IAU_2015:49910")  # the waypoint table's own CRS
    import warnings

    from gisslip import gts_footprints, open_layer

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        expected = gts_footprints(open_layer(SAMPLE / "poses.csv").data)
    assert fp["area_m2"].to_numpy() == pytest.approx(expected["area_m2"].to_numpy())
    assert f"footprints: {len(fp)} written" in proc.stdout


def test_info_describes_the_sample_scene(capsys):
    assert main(["info", str(SAMPLE)]) == 0
    text = capsys.readouterr().out
    for layer in ("dtm", "themis_ti", "traverse", "drives", "gts_series"):
        assert layer in text


def test_bad_input_is_one_line_naming_the_file_and_exit_1(tmp_path):
    bad = tmp_path / "poses.csv"
    bad.write_text("easting,northing\n1,2\n")
    proc = gisslip("footprints", bad, "-o", tmp_path / "out.gpkg")
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gisslip: error: ") and "poses.csv" in lines[0]
    assert "'z'" in lines[0]
    assert not (tmp_path / "out.gpkg").exists()


def test_failed_write_leaves_the_earlier_output_intact(tmp_path):
    out = tmp_path / "fp.gpkg"
    assert gisslip("footprints", SAMPLE / "poses.csv", "-o", out).returncode == 0
    before = out.read_bytes()
    bad = tmp_path / "bad_poses.csv"
    bad.write_text("easting,northing,elev_geoid,yaw,pitch,roll\n1,2,3,nan,0,0\n")
    proc = gisslip("footprints", bad, "-o", out)
    assert proc.returncode == 1 and "yaw_deg" in proc.stderr
    assert out.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_usage_error_exits_2():
    assert gisslip("footprints").returncode == 2


def test_the_process_command_line_keeps_its_objects_from_the_collector_at_exit_but_a_call_does_not(tmp_path):
    import gc

    probe = ("import atexit, gc, sys; atexit.register(lambda: print('frozen', gc.get_freeze_count() > 0)); "
             "sys.argv = ['gisslip', 'run', sys.argv[1], '-o', sys.argv[2]]; from gisslip.cli import main; "
             "sys.exit(main())")
    proc = subprocess.run([sys.executable, "-c", probe, str(tmp_path / "no_scene"), str(tmp_path / "run")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1 and "error" in proc.stderr  # a failed command too
    assert proc.stdout.strip().endswith("frozen True")
    before = gc.get_freeze_count()
    assert main(["run", str(tmp_path / "no_scene"), "-o", str(tmp_path / "run")]) == 1
    assert gc.get_freeze_count() == before
