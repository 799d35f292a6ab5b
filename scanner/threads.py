"""How many threads this process's own thread pools use: the TSDF update, the Gray-code decoder, pairwise ICP.

The kernels split their work in parts that give the same results in any number
of threads, and run the parts in a small pool: up to 2 threads by default (the
machine this project targets has 2 cores). ``SCANNER_THREADS=N`` sets the
figure. A ``scanner batch`` worker runs one task per core, so its tasks call
:func:`use_one_thread` (OpenCV's own pool too): N worker processes then use N
cores, not 2N, which is what lets 2 workers on 2 cores go nearly twice as fast as 1.
"""

from __future__ import annotations

import os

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
