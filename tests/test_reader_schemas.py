"""Readers follow their documented schemas: each documented variant of a file is read."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from conftest import REPO

import gisslip
from gisslip.errors import SchemaError
from gisslip.layer import get_plugin

SAMPLE = REPO / "sample_data"


def _hhmmss(hours: np.ndarray) -> list[str]:
    s = np.round(hours * 3600.0, 2)
    return [f"{int(v // 3600):02d}:{int(v % 3600 // 60):02d}:{v % 60:05.2f}" for v in s]


def test_gts_series_with_ltst_text_reads_as_hours(tmp_path):
    series = pd.read_csv(SAMPLE / "gts_series.csv.gz").head(2000)
    hours = series.pop("ltst_h").to_numpy()
    series["ltst"] = _hhmmss(hours)
    series.to_csv(tmp_path / "gts_series.csv", index=False)
    layer = gisslip.open_layer(tmp_path / "gts_series.csv")
    assert np.abs(layer.data["ltst_h"].to_numpy() - hours).max() < 1e-5  # 0.01 s written


def test_gts_series_with_bad_ltst_text_names_the_row(tmp_path):
    series = pd.read_csv(SAMPLE / "gts_series.csv.gz").head(20)
    series["ltst"] = _hhmmss(series.pop("ltst_h").to_numpy())
    series.loc[4, "ltst"] = "25:10:00"
    series.to_csv(tmp_path / "gts_series.csv", index=False)
    with pytest.raises(SchemaError, match=r"gts_series.csv: field 'ltst'.*'25:10:00' in row 5"):
        gisslip.open_layer(tmp_path / "gts_series.csv")


def test_msl_waypoint_table_as_published(tmp_path):
    """Every column the MSL waypoint products carry (sample_data/source/SOURCE.md)."""
    poses = pd.read_csv(SAMPLE / "poses.csv")
    published = poses.assign(dist_m=1.5, dist_total_m=np.arange(len(poses)) * 1.5, drive_type="VO")
    published.to_csv(tmp_path / "waypoints.csv", index=False)
    layer = get_plugin("poses").open(tmp_path / "waypoints.csv", crs="IAU_2015:49910")
    frame = layer.data
    assert len(frame) == len(poses)
    assert np.allclose(frame["x"], poses["easting"]) and np.allclose(frame["yaw_deg"], poses["yaw"])
    assert {"dist_m", "dist_total_m", "drive_type", "RMC".lower()} <= {c.lower() for c in frame.columns}


def test_an_empty_gts_series_with_ltst_text_is_read_as_empty_or_refused_clearly(tmp_path):
    from gisslip.solar_time import parse_ltst

    assert parse_ltst([]).shape == (0,)
    with pytest.raises(SchemaError, match=r"'x' in row 2"):
        parse_ltst(["06:00:00", "x"])
