"""Run the gisslip command line as a child process: progress and cancel through QGIS's feedback.

The child gets ``GISSLIP_PROGRESS=lines`` (a line on stderr when work passes each tenth) and
its own process group; the chain's step lines on stdout advance the progress bar step by step.
A cancel sends SIGTERM to the group (gisslip unwinds on it like on Ctrl-C: its temporaries are
removed, no partial output is left), then SIGKILL after a grace period. A failure raises
``QgsProcessingException`` with gisslip's one-line message (the last line of its stderr).
"""

import os
import queue
import re
import shutil
import signal
import subprocess
import threading
import time

from qgis.core import QgsProcessingException

#: Processing setting (and environment variable) naming the gisslip executable.
EXECUTABLE_SETTING = "GISSLIP_EXECUTABLE"
_PERCENT = re.compile(r":\s+(\d+)% \(")
_STEP = re.compile(r"^\s{2}(\w+)\s+[\d.]+ s\b")
#: Seconds a cancelled child has to unwind before SIGKILL.
GRACE_S = 30.0


def gisslip_executable():
    """The configured gisslip executable: the setting, else ``$GISSLIP_EXECUTABLE``, else PATH's."""
    configured = ""
    try:
        from processing.core.ProcessingConfig import ProcessingConfig

        configured = ProcessingConfig.getSetting(EXECUTABLE_SETTING) or ""
    except Exception:  # noqa: BLE001 - Processing not initialised (a bare script)
        configured = ""
    exe = configured or os.environ.get(EXECUTABLE_SETTING, "") or shutil.which("gisslip") or ""
    if not exe or not os.access(exe, os.X_OK):
        raise QgsProcessingException(
            f"gisslip executable not found ({exe or 'not on PATH'}); set it in Settings > Options > "
            "Processing > Providers > gisslip")
    return exe


def _child_env():
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "QGIS_PREFIX"))}
    env["GISSLIP_PROGRESS"] = "lines"
    return env


def _reader(stream, tag, out):
    for line in iter(stream.readline, ""):
        out.put((tag, line.rstrip("\n")))
    out.put((tag, None))


def run_gisslip(args, feedback, *, steps=1):
    """Run ``gisslip ARGS``; return its stdout. ``steps``: how many step lines the command prints
    (the chain's), to spread the progress bar over."""
    exe = gisslip_executable()
    cmd = [exe, *[str(a) for a in args]]
    feedback.pushCommandInfo(" ".join(cmd))
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_child_env(),
                            start_new_session=True)
    try:
        feedback.gisslip_pid = proc.pid  # for whoever watches the run (the plugin's tests)
    except AttributeError:
        pass
    lines = queue.Queue()
    readers = [threading.Thread(target=_reader, args=(proc.stdout, "out", lines), daemon=True),
               threading.Thread(target=_reader, args=(proc.stderr, "err", lines), daemon=True)]
    for t in readers:
        t.start()
    stdout, stderr, done, open_streams = [], [], 0, 2
    cancelled_at = None
    while open_streams:
        if feedback.isCanceled() and cancelled_at is None:
            cancelled_at = time.monotonic()
            _signal(proc, signal.SIGTERM)
        if cancelled_at is not None and time.monotonic() - cancelled_at > GRACE_S:
            _signal(proc, signal.SIGKILL)
        try:
            tag, line = lines.get(timeout=0.1)
        except queue.Empty:
            continue
        if line is None:
            open_streams -= 1
            continue
        if tag == "out":
            stdout.append(line)
            feedback.pushConsoleInfo(line)
            if _STEP.match(line):
                done += 1
                feedback.setProgress(min(100.0, 100.0 * done / max(steps, 1)))
        else:
            stderr.append(line)
            feedback.pushConsoleInfo(line)
            m = _PERCENT.search(line)
            if m:
                feedback.setProgress(min(100.0, 100.0 * (done + int(m.group(1)) / 100.0) / max(steps, 1)))
    proc.wait()
    proc.stdout.close()
    proc.stderr.close()
    if cancelled_at is not None:
        raise QgsProcessingException("gisslip: cancelled")
    if proc.returncode != 0:
        message = next((s for s in reversed(stderr) if s.strip()), f"exit code {proc.returncode}")
        raise QgsProcessingException(message)
    feedback.setProgress(100.0)
    return "\n".join(stdout)


def _signal(proc, sig):
    try:
        os.killpg(proc.pid, sig)
    except ProcessLookupError:
        pass
