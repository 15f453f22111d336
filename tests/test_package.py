"""The package root loads lazily: thermal, slip and crs can be used alone."""

from __future__ import annotations

import subprocess
import sys

import pytest

HEAVY = ("rasterio", "geopandas", "gisslip.scene")


@pytest.mark.parametrize("module", ["gisslip.thermal", "gisslip.slip", "gisslip.crs"])
def test_a_part_loads_neither_rasterio_geopandas_nor_the_scene(module):
    code = f"import sys, {module}; print([m for m in {HEAVY!r} if m in sys.modules])"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_the_root_still_exports_its_names_and_one_version():
    from importlib.metadata import version

    import gisslip

    assert gisslip.__version__ == version("gisslip")
    for name in gisslip.__all__:
        assert getattr(gisslip, name) is not None
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        gisslip.nope  # noqa: B018
