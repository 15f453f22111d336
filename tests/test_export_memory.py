"""Memory as a tested property: a risk map of 10^8 cells rendered, a raster of 10^8 cells exported,
each within a resident-memory bound that does not grow with the raster.

Both stages stream: the render holds a few blocks, the export a few strips, a tile row per
overview level and a bounded sample of each coverage's valid cells (copies: a view of a strip's
array would keep every valid cell alive until the export ends, 381 MiB here). The child process
(``tests/export_memory_child.py``) measures each stage's peak ``VmHWM`` from its start.

Measured (load average 13-14 on 2 cores, a 10^8-cell benchmark beside it once): render 18.7 s,
growth 305 MiB; export 19.0 s, growth 300 MiB; the child 40-50 s of wall time in all, its own
xdist group. With the samples kept as views the export's growth was 611 MiB: the test fails.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

#: 10^8 cells.
SIDE = 10_000
#: Growth of the resident memory over a stage's start, MiB: a constant. The five Float32 bands
#: of the risk map are 1,907 MiB, the exported raster 381 MiB.
BOUND_MIB = 512

pytestmark = [pytest.mark.xdist_group("export_memory"), pytest.mark.skipif(
    not Path("/proc/self/clear_refs").exists(), reason="needs Linux's /proc/self/clear_refs to reset the peak")]


@pytest.fixture(scope="module")
def figures(tmp_path_factory) -> dict:
    folder = tmp_path_factory.mktemp("export_memory")
    child = Path(__file__).with_name("export_memory_child.py")
    proc = subprocess.run([sys.executable, str(child), str(folder), str(SIDE)], capture_output=True, text=True,
                          env={**os.environ, "GISSLIP_PROGRESS": "0"}, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_a_risk_map_of_1e8_cells_renders_in_bounded_memory(figures):
    assert figures["risk_map"] == [5, SIDE, SIDE]
    render = figures["render"]
    assert render["peak_mib"] - render["rss_start_mib"] < BOUND_MIB, figures


def test_a_raster_of_1e8_cells_exports_in_bounded_memory(figures):
    n_tiles = math.ceil(SIDE / 256) ** 2
    assert figures["tiles"][0][1] == n_tiles and len(figures["tiles"]) == 6  # every tile, and 5 overview levels
    export = figures["export"]
    assert export["peak_mib"] - export["rss_start_mib"] < BOUND_MIB, figures
