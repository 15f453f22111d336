"""The README's Python tour runs as written (after the demo has made out/)."""

import os
import re
import subprocess
import sys

import pytest

from conftest import REPO

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("demo")]


def test_readme_python_tour_runs(tmp_path):
    text = (REPO / "README.md").read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    env = {**os.environ, "GISSLIP_PROGRESS": "0", "GISSLIP_CACHE": str(tmp_path / "cache")}
    work = tmp_path / "work"
    work.mkdir()
    (work / "sample_data").symlink_to(REPO / "sample_data")
    demo = subprocess.run([sys.executable, "-m", "gisslip.cli", "demo", "--no-viewer", "--no-riskmaps", "--no-export",
                           "--out", "out"], cwd=work, capture_output=True, text=True, env=env, timeout=600)
    assert demo.returncode == 0, demo.stderr[-2000:]
    tour = subprocess.run([sys.executable, "-W", "ignore", "-c", code], cwd=work, capture_output=True, text=True,
                          env=env, timeout=600)
    assert tour.returncode == 0, tour.stderr[-3000:]
