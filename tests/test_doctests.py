"""The Examples in docstrings run as written."""

import doctest
import importlib

import pytest

MODULES = ["gisslip.crs", "gisslip.pose", "gisslip.footprint", "gisslip.windows", "gisslip._atomic",
           "gisslip.export", "gisslip.layer", "gisslip.thermal.table", "gisslip.thermal.simulate",
           "gisslip.thermal.model", "gisslip.thermal.orbit", "gisslip.thermal.atmosphere", "gisslip.geoinput",
           "gisslip.overwrite", "gisslip.net", "gisslip.limits", "gisslip.solar_time", "gisslip.viewer.server",
           "gisslip.thermal.frost"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
