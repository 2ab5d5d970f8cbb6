"""Keeping a loader's resident memory close to what it keeps.

Loaders that read many full-resolution episodes and keep only small copies (AVD's 48x80 frames
from 180x320 ones) free a few-MB array per episode. glibc's malloc raises its mmap threshold to
the size of each freed mmapped block (up to 32 MiB), so after the first episode those arrays come
from the heap, the small kept copies land between them, and the heap never shrinks: measured on
600 LangTable episodes, 2.1 GB resident for 0.17 GB of kept frames, against 0.7 GB with a fixed
1 MiB threshold (about 1.4x the load time).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

M_MMAP_THRESHOLD = -3  # glibc's mallopt parameter number
THRESHOLD_BYTES = 1 << 20


@functools.lru_cache(maxsize=1)
def fix_mmap_threshold(threshold: int = THRESHOLD_BYTES) -> bool:
    """Make glibc serve allocations of ``threshold`` bytes or more by mmap for the rest of the process
    (their memory goes back to the system when freed). False where the C library is not glibc."""
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, int(threshold)))
