"""The docs are true: every Python block of README.md and docs/*.md runs as written against the
sample run, and every figure they quote is the run's (docs/figures.py)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys

import pytest
from conftest import REPO

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("demo")]

DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
FENCE = re.compile(r"^```python(?P<info>[^\n]*)\n(?P<code>.*?)^```", re.S | re.M)


def _blocks():
    for path in DOCS:
        for i, m in enumerate(FENCE.finditer(path.read_text())):
            # ```python signature: a listing of signatures; ```python qgis-console: typed in QGIS's
            # own Python console (tests/test_export_clients.py opens the project in real QGIS)
            if not {"signature", "qgis-console"} & set(m.group("info").split()):
                yield pytest.param(path, m.group("code"), id=f"{path.relative_to(REPO)}#{i + 1}")


def test_every_doc_has_its_python_blocks_found():
    found = {p.id.split("#")[0] for p in _blocks()}
    assert {"README.md", "docs/riskmap.md", "docs/slip.md", "docs/thermal.md", "docs/viewer.md",
            "docs/export.md"} <= found


@pytest.fixture()
def workdir(sample_run, tmp_path):
    """A folder with ``sample_data/`` and ``out/`` (the sample run, hard-linked: a block's writes
    replace files by rename, so the shared run is never changed)."""
    out, _ = sample_run
    shutil.copytree(out, tmp_path / "out", copy_function=os.link)
    (tmp_path / "sample_data").symlink_to(REPO / "sample_data")
    return tmp_path


@pytest.mark.parametrize("path, code", list(_blocks()))
def test_python_block_runs_as_written(workdir, path, code):
    env = {**os.environ, "GISSLIP_PROGRESS": "0", "GISSLIP_CACHE": str(workdir / "cache")}
    proc = subprocess.run([sys.executable, "-W", "ignore", "-c", code], cwd=workdir, capture_output=True, text=True,
                          env=env, timeout=600)
    assert proc.returncode == 0, f"{path.name}:\n{proc.stderr[-3000:]}"


def test_quoted_figures_are_the_runs(sample_run):
    out, _ = sample_run
    proc = subprocess.run([sys.executable, str(REPO / "docs" / "figures.py"), str(out), "--check"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
