"""How much memory the machine has free, and sizes as people read them."""

from __future__ import annotations

import ctypes
import functools
import os

# glibc's mallopt parameters (malloc.h), and fsurf's values for them: see keep_freed_pages
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
MMAP_THRESHOLD = 64 * 2**20  # blocks up to this size come from the heap, where freed ones are reused
TRIM_THRESHOLD = 256 * 2**20  # free heap kept for the next allocations before any goes back to the system


def free_memory() -> int | None:
    """Bytes of memory available to a new allocation, where the system says."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def gib(n: float) -> str:
    """A byte count as '3.1 GiB', '540 MiB' or '820 KiB'."""
    if n >= 2**30:
        return f"{n / 2**30:.1f} GiB"
    return f"{n / 2**20:.0f} MiB" if n >= 2**20 else f"{n / 2**10:.0f} KiB"


@functools.cache
def keep_freed_pages() -> bool:
    """Let glibc's malloc reuse the memory of freed arrays of up to 64 MiB (256 MiB kept in all), once a process.

    A render allocates its rays, depths, gradients and image anew, tens of
    MB at 512², and glibc serves blocks that size with fresh pages from the
    system, then returns them when freed: every render then pays a page
    fault and a page cleared per 4 KiB written (the system's time was a
    tenth of a render's samples, and the eggcrate's 500² march took 0.079 s
    against 0.065 s with the pages kept; bench/RESULTS.md §8). Kept in the
    heap, the next render's arrays reuse them. A process-wide setting of the
    C library's allocator: FSURF_MALLOC_TUNING=0 leaves it as it was, and
    where the C library is not glibc (mallopt missing) nothing changes.
    Returns whether it was set.
    """
    if os.environ.get("FSURF_MALLOC_TUNING") == "0":
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
