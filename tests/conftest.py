"""Shared fixtures: the ../shared folder beside the checkout, and small synthetic layers."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"

os.environ.setdefault("GISSLIP_PROGRESS", "0")


@pytest.fixture(scope="session")
def shared() -> Path:
    if not SHARED.exists():
        pytest.skip(f"{SHARED} (the project's shared data beside the checkout) is not present")
    return SHARED


@pytest.fixture(scope="session")
def traverse_file(shared: Path) -> Path:
    return shared / "data" / "msl_traverse" / "MSL_traverse.geojson"
