"""One writer per run folder: real processes, a kill, nested calls of the holder, waiting readers."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from process_signals import as_from_a_terminal, wait_for

from gisslip.run import Run, record
from gisslip.runlock import LOCK_NAME, RunFolderBusy, holder, reader_lock, writer_lock

REPO = Path(__file__).resolve().parents[1]
GISSLIP = [sys.executable, "-m", "gisslip.cli"]


def _holding(run_dir: Path, seconds: float) -> subprocess.Popen:
    """A child process that holds the run folder's writer lock for ``seconds``."""
    code = textwrap.dedent(f"""
        import sys, time
        from gisslip.runlock import writer_lock
        sys.argv = ["gisslip", "run"]
        with writer_lock({str(run_dir)!r}):
            print("locked", flush=True)
            time.sleep({seconds})
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "locked"
    return proc


def test_a_second_writer_refuses_naming_the_holder_and_a_killed_holder_frees_the_folder(tmp_path):
    run_dir = tmp_path / "run"
    record(run_dir, scene=str(REPO / "sample_data"))
    proc = _holding(run_dir, 60)
    try:
        with pytest.raises(RunFolderBusy, match=rf"gisslip process {proc.pid} \(gisslip run, since "):
            with writer_lock(run_dir):
                pass
        # every writer command refuses in one line, exit 1, and writes nothing
        before = sorted(p.name for p in run_dir.iterdir())
        for args in (["run", str(REPO / "sample_data"), "-o", str(run_dir)],
                     ["export", str(run_dir)],
                     ["riskmap", "--model", "m.json", "--dtm", str(REPO / "sample_data" / "dtm.tif"),
                      "-o", str(run_dir / "riskmap_x.tif")]):
            done = subprocess.run([*GISSLIP, *args], capture_output=True, text=True, timeout=120)
            assert done.returncode == 1, done.stderr
            lines = done.stderr.strip().splitlines()
            assert len(lines) == 1 and f"gisslip process {proc.pid}" in lines[0] and str(run_dir) in lines[0]
        assert sorted(p.name for p in run_dir.iterdir()) == before
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    # the kernel let go of the killed holder's lock: no stale lock, whatever the file says
    assert holder(run_dir) is not None and holder(run_dir)["pid"] == str(proc.pid)
    with writer_lock(run_dir):
        assert holder(run_dir)["pid"] == str(os.getpid())
    assert holder(run_dir) is None  # emptied on leaving


def test_the_holder_passes_its_own_nested_locks_and_reads(tmp_path):
    run_dir = tmp_path / "run"
    record(run_dir, scene=None)
    with writer_lock(run_dir):
        with writer_lock(run_dir):  # the chain's export step inside the chain
            pass
        assert Run.open(run_dir).root == run_dir  # the chain reading its own run
    with reader_lock(tmp_path / "never_written"):  # a folder without a lock file: nothing is created
        pass
    assert not (tmp_path / "never_written").exists()


def test_a_reader_waits_for_the_writer_to_finish(tmp_path):
    run_dir = tmp_path / "run"
    record(run_dir, scene=None)
    proc = _holding(run_dir, 2.0)
    try:
        t0 = time.monotonic()
        Run.open(run_dir)
        waited = time.monotonic() - t0
        assert proc.wait(timeout=30) == 0
        assert waited > 1.0  # it waited for the holder (which held the lock ~2 s after saying so)
        with pytest.raises(RunFolderBusy, match="try again when it has finished"):
            other = _holding(run_dir, 30)
            try:
                with reader_lock(run_dir, wait_s=0.3):
                    pass
            finally:
                other.kill()
                other.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_two_real_runs_into_one_folder(tmp_path):
    """`gisslip run` twice into one folder, the second while the first works: the second
    refuses at once naming the first; the first, stopped by SIGTERM, leaves no temporaries
    and frees the folder."""
    run_dir = tmp_path / "run"
    env = {**os.environ, "GISSLIP_PROGRESS": "lines", "GISSLIP_CACHE": str(tmp_path / "cache")}
    first = subprocess.Popen([*GISSLIP, "run", str(REPO / "sample_data"), "-o", str(run_dir)],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env,
                             preexec_fn=as_from_a_terminal)
    try:
        wait_for(lambda: holder(run_dir) is not None, first, what="the first run to take the folder")
        second = subprocess.run([*GISSLIP, "run", str(REPO / "sample_data"), "-o", str(run_dir)],
                                capture_output=True, text=True, timeout=120, env=env)
        assert second.returncode == 1
        assert f"gisslip process {first.pid} (gisslip run" in second.stderr
        assert first.poll() is None  # the first goes on
        first.send_signal(signal.SIGTERM)
        first.wait(timeout=120)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    leftovers = [p.name for p in run_dir.rglob(".*") if p.name != LOCK_NAME]
    assert leftovers == []
    with writer_lock(run_dir):
        pass
