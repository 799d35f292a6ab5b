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
import time

log = logging.getLogger(__name__)


def warm_up() -> float:
    """Import and load what the batch tasks use, in this process; returns the CPU seconds it took."""
    cpu = time.process_time()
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
