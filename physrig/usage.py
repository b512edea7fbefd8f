"""What this process has used: its peak resident memory and its CPU time."""

from __future__ import annotations

import resource


def peak_rss_mb() -> float:
    """This process's peak resident memory, MB: the kernel's high-water mark of its own
    address space (``VmHWM``). ``getrusage``'s ``ru_maxrss`` is not used where ``VmHWM``
    exists: it survives ``exec``, so a process started by a large one (a test runner, the
    parent of animate's render process) reports its parent's size at the fork."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def usage() -> dict:
    """``{"peak_mb": ..., "cpu_s": ...}`` of this process (CPU: user and system, all threads)."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return {"peak_mb": peak_rss_mb(), "cpu_s": r.ru_utime + r.ru_stime}
