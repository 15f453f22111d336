"""The package root loads lazily: thermal, slip and crs can be used alone; a wheel carries its data files."""

from __future__ import annotations

import fnmatch
import subprocess
import sys
from pathlib import Path

import pytest
import tomllib

REPO = Path(__file__).resolve().parents[1]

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


def test_every_data_file_of_a_package_is_in_its_package_data():
    """A wheel (a non-editable install) carries a package's files other than modules only
    through ``package-data``: the quantile table, the viewer's page."""
    tool = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    dirs, data = tool["package-dir"], tool["package-data"]
    missing = []
    for package in tool["packages"]:
        base = max((p for p in dirs if package == p or package.startswith(p + ".")), key=len)
        folder = REPO / dirs[base] / Path(*package.split(".")[len(base.split(".")):])
        for f in folder.iterdir():
            if f.is_file() and f.suffix not in (".py", ".pyc"):
                if not any(fnmatch.fnmatch(f.name, g) for g in data.get(package, [])):
                    missing.append(str(f.relative_to(REPO)))
    assert not missing, f"not in pyproject.toml's package-data: {missing}"
