"""A worker warmed before it takes tasks: the stages imported, Numba's compiler loaded, one thread.

A fresh worker process pays 1-1.7 s of CPU before its first task can do
any work (measured here at 320x256 at a load average of 13-17: 1.2 s
importing the stages, Open3D, SciPy and Numba when the first task's function
is unpickled, then 0.35 s inside the first task loading Numba's CPU target,
the cached kernels and a few codecs; :func:`warm_up` alone took 0.9 s at a
load of 4). Every worker pays it at the same moment, so it does not shrink
with more workers: in a 2-worker batch of 8 small sessions (7-13 s of CPU a
worker) it is a fixed 10-16% that a 1-worker batch pays once too. :class:`WarmUp` is a Dask worker plugin that pays it
when the worker joins, before the graph is submitted: a batch then counts it
in its cluster start-up (``startup_s`` in the summary), not in the
reconstruction's wall time, and a worker the scheduler starts later (to
replace one that died) warms itself the same way before taking a task.

Numba's target is loaded through a tiny cached function of this module (a
public-API way to load it); each kernel's own cached machine code then loads
in a few milliseconds on its first call. Warming changes no result: it
only imports and loads what the tasks would.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import sys
import time

log = logging.getLogger(__name__)


def warm_up() -> float:
    """Import and load what the batch tasks use, in this process; returns the CPU seconds it took."""
    cpu = time.process_time()
    if multiprocessing.parent_process() is not None:     # a worker process of its own (not a test's)
        _open3d_on_one_thread()
    import numba

    from scanner.batch import tasks  # noqa: F401  (the stages, Open3D, SciPy, Numba, OpenCV)
    from scanner.io import glb, obj, ply, stl  # noqa: F401  (the mesh writers fusion imports on first use)
    from scanner.threads import use_one_thread

    use_one_thread()
    try:
        import imagecodecs

        imagecodecs.zstd_decode(imagecodecs.zstd_encode(b"scanner"))    # the frames' codec, loaded
    except (ImportError, AttributeError):       # frames in another format: their codec loads on first use
        pass
    _one = numba.njit(cache=True, nogil=True)(_plus_one)
    _one(1.0)
    spent = time.process_time() - cpu
    log.debug("worker warmed in %.2f s CPU", spent)
    return spent


def _open3d_on_one_thread() -> None:
    """Start Open3D's TBB pool with one thread in this process (before any other Open3D work).

    Open3D runs its hash map (the TSDF's block grid) and its parallel loops in a TBB pool that
    ``OMP_NUM_THREADS=1`` does not limit and no Open3D call sizes, so a batch worker used about
    1.4 cores and two workers fought over two (measured at 320 px: one worker's tasks took 13.6 s
    of CPU in 10 s of wall time). TBB sizes its pool once, from the affinity of the thread that
    starts it, which importing Open3D does: so this thread is bound to one core while Open3D is
    imported and a tiny hash map runs, then unbound again. N workers then use N cores, as Dask's own one-thread settings for OpenMP and
    BLAS intend; ``scanner reconstruct`` of one session, outside a batch, keeps every core.
    """
    if not hasattr(os, "sched_setaffinity"):
        return
    if "open3d" in sys.modules:         # TBB sized its pool when Open3D was imported: too late
        log.debug("open3d already imported: its TBB pool keeps its size")
        return
    mask = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(mask)})
    try:
        import numpy as np
        import open3d as o3d

        table = o3d.core.HashMap(8, o3d.core.int32, (3,), o3d.core.float32, (1,), device=o3d.core.Device("CPU:0"))
        table.insert(o3d.core.Tensor(np.zeros((1, 3), np.int32)), o3d.core.Tensor(np.zeros((1, 1), np.float32)))
    finally:
        os.sched_setaffinity(0, mask)


def _plus_one(x):
    return x + 1.0


try:
    from distributed.diagnostics.plugin import WorkerPlugin
except ImportError:             # Dask-free use of this module (warm_up alone)
    WorkerPlugin = object


class WarmUp(WorkerPlugin):
    """Dask worker plugin: :func:`warm_up` on every worker, now and when one joins later."""

    name = "scanner-warm-up"

    def setup(self, worker) -> None:
        warm_up()


def warm_workers(client) -> None:
    """Register :class:`WarmUp` with ``client``'s scheduler (returns once every current worker is warm)."""
    client.register_plugin(WarmUp(), name=WarmUp.name)
