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


@pytest.fixture(scope="session")
def sample_run(tmp_path_factory):
    """``gisslip demo --no-viewer`` on the sample scene, once per test process: (run folder, stdout).

    Tests that use it belong to ``xdist_group("demo")``, so one worker makes it once.
    """
    import subprocess
    import sys

    out = tmp_path_factory.mktemp("demo") / "out"
    env = {**os.environ, "GISSLIP_PROGRESS": "0", "GISSLIP_CACHE": str(out.parent / "cache")}
    proc = subprocess.run([sys.executable, "-m", "gisslip.cli", "demo", "--no-viewer", "--out", str(out)],
                          capture_output=True, text=True, env=env, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, proc.stdout


def pytest_sessionfinish(session, exitstatus):
    """With ``GISSLIP_NO_SKIPS=1`` (``make test``), a skipped test fails the run: everything a test
    needs (data, Chromium, QGIS) is in the repository or installed by ``make test``."""
    if os.environ.get("GISSLIP_NO_SKIPS") != "1":
        return
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    skipped = reporter.stats.get("skipped", []) if reporter is not None else []
    if skipped:
        reporter.write_line(f"GISSLIP_NO_SKIPS=1: {len(skipped)} test(s) skipped:", red=True)
        for rep in skipped:
            reporter.write_line(f"  {rep.nodeid}: {rep.longrepr[-1] if isinstance(rep.longrepr, tuple) else ''}")
        session.exitstatus = 1
