"""Shared fixtures: the real Curiosity data in the repository, and small synthetic layers."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: Real mission data shipped with the repository (sample_data/source/SOURCE.md).
REAL_DATA = REPO / "sample_data" / "source"
TRAVERSE = REAL_DATA / "MSL_traverse.geojson.gz"
REMS_DAILY = REAL_DATA / "REMS_daily_weather.csv.gz"

os.environ.setdefault("GISSLIP_PROGRESS", "0")


@pytest.fixture(scope="session")
def traverse_file() -> Path:
    return TRAVERSE
