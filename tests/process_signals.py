"""Signals sent to a real child process at a chosen moment (the kill tests of the safety and export suites)."""

from __future__ import annotations

import signal
import subprocess
import time
from collections.abc import Callable


def wait_for(pred: Callable[[], object], proc: subprocess.Popen, timeout: float = 120.0, what: str = "") -> None:
    """Poll ``pred()`` until it holds; fail if ``proc`` ends first or ``timeout`` s pass."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        if proc.poll() is not None:
            stderr = proc.stderr.read() if proc.stderr else ""
            raise AssertionError(f"the process ended (exit {proc.returncode}) before {what}: {stderr}")
        time.sleep(0.005)
    raise AssertionError(f"timed out waiting for {what}")


def signal_when(proc: subprocess.Popen, ready: Callable[[], object], sig: int, *, what: str, delay_s: float = 0.0,
                timeout: float = 120.0) -> None:
    """Send ``sig`` to ``proc`` once ``ready()`` holds (and ``delay_s`` more), wait for it to end."""
    try:
        wait_for(ready, proc, timeout, what=what)
        time.sleep(delay_s)
        assert proc.poll() is None, f"the process finished before the signal ({what})"
        proc.send_signal(sig)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def as_from_a_terminal() -> None:
    """``preexec_fn`` of a child that must stop on Ctrl-C: SIGINT at its default, as a
    terminal's foreground job has it. A suite run as a background job (``cmd &`` in a
    script, ``nohup``) has SIGINT ignored, and an ignored signal stays ignored across exec
    (Python then installs no KeyboardInterrupt handler), as POSIX asks of background jobs."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
