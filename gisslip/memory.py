"""The process's peak memory, per step: what a run records beside each step's time."""

from __future__ import annotations

import contextlib
import resource


def peak_rss_mib() -> float:
    """This process's peak resident memory (VmHWM; ``ru_maxrss`` where /proc is absent), MiB."""
    with contextlib.suppress(OSError), open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def reset_peak_rss() -> bool:
    """Start the peak afresh from the present resident memory (Linux: ``5`` written to
    ``/proc/self/clear_refs``), so that :func:`peak_rss_mib` then gives the peak of what
    follows; False where the system cannot, and the peak stays the process's."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
    except OSError:
        return False
    return True
