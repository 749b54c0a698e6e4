"""Python's cyclic garbage collector, paused around work that allocates many short-lived objects."""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def cyclic_gc_paused() -> Iterator[None]:
    """Python's cyclic garbage collector off for the duration (as it was before, after).

    Feature extraction and a correction allocate tens of thousands of small objects (records, tuples,
    arrays) that reference counting frees as soon as the work is done. Each 700 of them set off a
    collection, and every hundredth of those a collection of the whole heap: in a process that has
    also loaded the kernel and open3d, a few hundred thousand objects, 100 to 400 ms each time, for
    nothing. That was about a tenth of the extraction of the larger NIST files, and of a correction in
    such a process. What the work leaves in cycles is collected after it, as usual.

    The switch is the process's: in threads, a call that finds the collector paused (by another call
    still running) leaves it as it is, so it is on again once the last call that paused it is done."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()
