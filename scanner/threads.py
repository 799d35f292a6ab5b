"""How many threads this process's own thread pools use: the TSDF update, the Gray-code decoder, pairwise ICP.

The kernels split their work in parts that give the same results in any number
of threads, and run the parts in one pool kept for the process (:func:`kernel_map`):
up to 2 threads by default (the
machine this project targets has 2 cores). ``SCANNER_THREADS=N`` sets the
figure. A ``scanner batch`` worker runs one task per core, so its tasks call
:func:`use_one_thread` (OpenCV's own pool too): N worker processes then use N
cores, not 2N, which is what lets 2 workers on 2 cores go nearly twice as fast as 1.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor

#: The environment variable that sets :func:`kernel_threads`.
ENV = "SCANNER_THREADS"


def kernel_threads() -> int:
    """Threads for the kernels' pools: ``$SCANNER_THREADS`` if a positive integer, else up to 2."""
    value = os.environ.get(ENV, "").strip()
    if value.isdigit() and int(value) >= 1:
        return int(value)
    return min(2, os.cpu_count() or 1)


def use_one_thread() -> None:
    """Run this process's kernels and OpenCV on one thread each (a batch worker's task)."""
    os.environ[ENV] = "1"
    import cv2

    cv2.setNumThreads(1)


_POOLS: dict[int, ThreadPoolExecutor] = {}
_POOLS_LOCK = threading.Lock()
_IN_POOL = threading.local()


def _mark_pool_thread() -> None:
    _IN_POOL.active = True


def kernel_map(fn: Callable, items: Iterable) -> list:
    """``[fn(x) for x in items]``, the calls shared between :func:`kernel_threads` threads.

    The pool is kept for the process (starting threads for every call cost about as much as a
    small view's TSDF update). A call made from one of its own threads runs in that thread, so
    a kernel that maps inside another never waits on the pool it occupies.
    """
    items = list(items)
    threads = kernel_threads()
    if threads <= 1 or len(items) <= 1 or getattr(_IN_POOL, "active", False):
        return [fn(x) for x in items]
    with _POOLS_LOCK:
        pool = _POOLS.get(threads)
        if pool is None:
            pool = _POOLS[threads] = ThreadPoolExecutor(threads, thread_name_prefix="scanner-kernels",
                                                        initializer=_mark_pool_thread)
    return list(pool.map(fn, items))
