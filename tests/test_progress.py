"""Progress without a terminal: lines a log can keep."""

from __future__ import annotations

import io
import os
import subprocess
import sys
import time

from gisslip.progress import LineProgress, progress_mode


def test_line_progress_prints_each_tenth_once_after_the_quiet_time_and_a_final_line():
    out = io.StringIO()
    p = LineProgress(desc="slip risk", total=1000, unit="cell", min_interval_s=0.0, quiet_s=0.05, stream=out)
    p.update(100)  # inside the quiet time: nothing
    time.sleep(0.1)
    for _ in range(9):
        p.update(100)
    time.sleep(1.0)
    p.close()
    p.close()
    lines = out.getvalue().splitlines()
    assert lines[0] == "slip risk: 20% (200 of 1,000 cell), 0 s"
    assert [ln.split(":")[1].split("%")[0].strip() for ln in lines[:-1]] == [str(10 * k) for k in range(2, 11)]
    assert lines[-1].startswith("slip risk: done, 1,000 cell in 1.")
    assert len(lines) == 10


def test_line_progress_waits_between_lines():
    out = io.StringIO()
    p = LineProgress(desc="fits", total=None, unit="fit", min_interval_s=60.0, quiet_s=0.0, stream=out)
    for _ in range(50):
        p.update()
    assert out.getvalue() == ""  # the first line waits min_interval_s after the start too


def test_mode_follows_the_environment(monkeypatch):
    for value, mode in (("0", "off"), ("lines", "lines"), ("1", "bar")):
        monkeypatch.setenv("GISSLIP_PROGRESS", value)
        assert progress_mode() == mode


def test_without_a_terminal_the_default_is_lines():
    env = {k: v for k, v in os.environ.items() if k != "GISSLIP_PROGRESS"}
    proc = subprocess.run([sys.executable, "-c", "from gisslip.progress import progress_mode; print(progress_mode())"],
                          capture_output=True, text=True, env=env, stdin=subprocess.DEVNULL, timeout=60)
    assert proc.stdout.strip() == "lines"
