"""How long this process has run: start-up is measured from the moment the command started."""

from __future__ import annotations

import contextlib
import os
import time


def process_age_s() -> float | None:
    """Seconds since this process started, or None where that is unknown (not Linux).

    The start is the process's ``starttime`` in ``/proc/self/stat`` (clock ticks since boot, so
    10 ms resolution), compared with ``CLOCK_BOOTTIME``: it includes the interpreter's own
    start and every import.
    """
    with contextlib.suppress(OSError, ValueError, IndexError, AttributeError):
        with open("/proc/self/stat", encoding="ascii") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        started = int(fields[19]) / os.sysconf("SC_CLK_TCK")  # field 22 of stat(5); 2 fields precede this split
        return time.clock_gettime(time.CLOCK_BOOTTIME) - started
    return None
