"""Process-wide runtime settings for inference processes.

:func:`retain_freed_memory` tunes glibc's allocator so that a loop of forward passes reuses the
memory of its freed feature maps; ``zoo predict`` and ``zoo simulate`` call it once at start-up.
"""
from __future__ import annotations

from typing import List

__all__ = ["retain_freed_memory"]

_RETAINED: List[bool] = []


def retain_freed_memory(mmap_threshold: int = 32 << 20, trim_threshold: int = 1 << 30) -> bool:
    """Keep the memory of freed feature maps in the process for the next call (glibc only).

    By default glibc's ``malloc`` gives every block above its (adaptive) mmap threshold back to the
    operating system when it is freed, and trims the heap top beyond 128 KiB, so each forward pass
    of a planar network maps its megabyte-sized feature maps afresh and pays a page fault per 4 KiB
    page. Raising the mmap threshold to ``mmap_threshold`` (glibc's maximum, 32 MiB) and the trim
    threshold to ``trim_threshold`` lets a closed loop reuse them: GG-CNN's ``predict_grasps`` on
    300×300 depth images, called again and again (``benchmarks/planar_loop.py``, 2-core CPU, two
    runs), took 17.7-20.6 ms per call at best with glibc's defaults and 11.1-12.1 ms retained. The
    price is a process that keeps its peak heap (up to ``trim_threshold`` of it free) rather than
    returning it.

    Process-wide, so it is not done behind the user's back: ``zoo predict`` and ``zoo simulate``
    call it, and so should an inference loop of one's own (once, at start-up). Returns whether the
    settings were applied (False off glibc, e.g. macOS or musl); calling it again is harmless.
    """
    if _RETAINED:
        return _RETAINED[0]
    ok = False
    try:
        import ctypes
        import ctypes.util

        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        m_trim_threshold, m_mmap_threshold = -1, -3          # glibc's <malloc.h> parameter numbers
        if hasattr(libc, "gnu_get_libc_version"):
            ok = bool(libc.mallopt(m_mmap_threshold, int(mmap_threshold))) and \
                bool(libc.mallopt(m_trim_threshold, int(trim_threshold)))
    except (OSError, AttributeError):
        ok = False
    _RETAINED.append(ok)
    return ok
