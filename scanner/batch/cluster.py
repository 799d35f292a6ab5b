"""The Dask cluster a batch runs on: a local one with N worker processes, or an existing scheduler.

Local: :class:`distributed.LocalCluster` with one thread per worker process
(a reconstruction task keeps a core busy, and Open3D and numpy are safest one
task to a process), bound to 127.0.0.1. Dask's nanny starts each worker with
``OMP_NUM_THREADS=1`` (and the same for the BLAS libraries), so N workers use
N cores. Meshes do not depend on that: one task and the same session give the
same mesh (within 1e-9 m, see :mod:`scanner.batch.compare`) with one thread or
several.

An existing scheduler (``tcp://host:8786``): its workers must have this
package installed (the same version) and see the sessions' paths; start
them with ``dask worker ADDRESS --nthreads 1 --nworkers N`` on each machine.

Either way every worker is warmed before the graph is submitted
(:mod:`scanner.batch.warm`: imports and Numba's compiler loaded once per
worker process, counted as start-up).

The scheduler of a local cluster sends every ready task to a worker at once
(``distributed.scheduler.worker-saturation: inf``) rather than holding the
view tasks back in its queue, 1.1 per worker thread at a time (Dask's
default, which protects memory from graphs whose first tasks make large
results; a batch's tasks return a few hundred bytes). Held back, a view
task waits on the scheduler while a session's fusion, ready and already on
the worker, runs before it whatever the priorities say: the batch then ended
with the last session's fusion running alone (10% of a 2-worker run's wall
time idle on one worker, measured here; 3.5-7% with every task sent).
Start a scheduler for batches the same way:
``DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION=inf dask scheduler``
(:func:`dask_processes` does).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from calibration.errors import ScannerError
from scanner.batch.warm import warm_workers

log = logging.getLogger(__name__)

#: Seconds to wait for a scheduler to answer, and for its first worker.
CONNECT_TIMEOUT_S = 20.0


@dataclass(frozen=True)
class ClusterInfo:
    """What the batch ran on."""

    kind: str                   # "local" or "scheduler"
    address: str                # the scheduler's address
    workers: int                # worker processes when the batch started
    threads: int                # their threads, all told
    dashboard: str | None       # the Dask dashboard's address


def _scanner_version() -> str:
    """Runs on each worker: proves it can import this package (and says which version it has)."""
    from scanner import __version__
    return __version__


def describe(client, kind: str) -> ClusterInfo:
    info = client.scheduler_info()
    workers = info.get("workers", {})
    return ClusterInfo(kind, str(info.get("address", client.scheduler.address)), len(workers),
                       int(sum(w.get("nthreads", 1) for w in workers.values())), client.dashboard_link or None)


def check_workers(client, *, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """Wait for a worker; refuse workers that cannot import scanner or run another version of it."""
    from scanner import __version__

    try:
        client.wait_for_workers(1, timeout=timeout_s)
    except TimeoutError:
        raise ScannerError(f"the Dask scheduler at {client.scheduler.address} has no workers after "
                           f"{timeout_s:.0f} s; start some with 'dask worker {client.scheduler.address} "
                           f"--nthreads 1'") from None
    try:
        versions = client.run(_scanner_version)
    except Exception as e:  # noqa: BLE001  (whatever the worker's import raised, pickled back)
        raise ScannerError(f"a Dask worker cannot run scanner's tasks ({type(e).__name__}: {e}); install "
                           f"scanner {__version__} in the workers' Python environment") from None
    other = {w: v for w, v in versions.items() if v != __version__}
    if other:
        raise ScannerError(f"Dask workers run another scanner version ({', '.join(sorted(set(other.values())))}, "
                           f"this is {__version__}): install the same version on every worker")


@contextlib.contextmanager
def dask_client(*, scheduler: str | None = None, workers: int | None = None,
                dashboard_address: str = "127.0.0.1:8787") -> Iterator[tuple[object, ClusterInfo]]:
    """A :class:`distributed.Client` on the scheduler at ``scheduler``, or on a new local cluster of
    ``workers`` processes (default: one per core), and what it is."""
    import dask
    from distributed import Client, LocalCluster

    # Dask logs every connection at INFO; below the CLI's -vv only its warnings matter here.
    if not log.isEnabledFor(logging.DEBUG):
        logging.getLogger("distributed").setLevel(logging.WARNING)
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
        except (OSError, TimeoutError) as e:
            raise ScannerError(f"no Dask scheduler answers at {scheduler} ({e}); start one with "
                               f"'dask scheduler' and give its address (tcp://HOST:8786)") from None
        with client:
            check_workers(client)
            warm_workers(client)
            yield client, describe(client, "scheduler")
        return
    n = workers or os.cpu_count() or 1
    with dask.config.set(SCHEDULER_CONFIG), \
            LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                         dashboard_address=dashboard_address, silence_logs=logging.ERROR) as cluster, \
            Client(cluster, set_as_default=False) as client:
        check_workers(client)
        warm_workers(client)
        yield client, describe(client, "local")


@dataclass
class DaskProcesses:
    """A scheduler and workers running as separate processes (see :func:`dask_processes`)."""

    address: str
    dashboard: str | None
    scheduler: subprocess.Popen
    workers: list[subprocess.Popen]
    log_dir: Path


#: The scheduler settings a batch wants (see the module's docstring): every ready task sent to a worker
#: at once, so the workers run them in the batch's priority order.
SCHEDULER_CONFIG = {"distributed.scheduler.worker-saturation": "inf"}
#: The same, for a scheduler started as a process (``dask scheduler``).
SCHEDULER_ENV = {"DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION": "inf"}

#: What Dask's nanny sets in the workers it starts: one thread per worker process for OpenMP and BLAS.
ONE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


@contextlib.contextmanager
def dask_processes(workers: int, *, nanny: bool = True, dashboard: bool = False, timeout_s: float = 120.0,
                   log_dir: Path | None = None) -> Iterator[DaskProcesses]:
    """Start ``dask scheduler`` and ``workers`` times ``dask worker --nthreads 1`` on 127.0.0.1 as
    separate processes (what a cluster runs, on this machine), and stop them afterwards.

    For benchmarks and tests of the ``--scheduler`` path; ``nanny=False`` makes each worker a single
    process, so that killing it loses the worker for good. Their output goes to ``log_dir``
    (default: a temporary folder, removed afterwards).
    """
    from distributed import Client

    dask = [sys.executable, "-m", "dask"]
    keep = log_dir is not None
    log_dir = Path(log_dir) if keep else Path(tempfile.mkdtemp(prefix="scanner-dask-"))
    log_dir.mkdir(parents=True, exist_ok=True)
    scheduler_file = log_dir / "scheduler.json"
    env = {**os.environ, **ONE_THREAD_ENV}
    started: list[subprocess.Popen] = []

    def start(name: str, argv: list[str]) -> subprocess.Popen:
        with open(log_dir / f"{name}.log", "wb") as out:
            proc = subprocess.Popen(dask + argv, stdout=out, stderr=subprocess.STDOUT,
                                    env={**env, **SCHEDULER_ENV} if name == "scheduler" else env,
                                    stdin=subprocess.DEVNULL)
        started.append(proc)
        return proc

    try:
        scheduler = start("scheduler", ["scheduler", "--host", "127.0.0.1", "--port", "0",
                                        "--scheduler-file", str(scheduler_file)]
                          + (["--dashboard-address", "127.0.0.1:0"] if dashboard else ["--no-dashboard"]))
        deadline = time.monotonic() + timeout_s
        while not scheduler_file.exists():
            if scheduler.poll() is not None or time.monotonic() > deadline:
                raise ScannerError(f"dask scheduler did not start (see {log_dir / 'scheduler.log'})")
            time.sleep(0.1)
        time.sleep(0.1)             # the file is written in one go, but give it that moment
        address = json.loads(scheduler_file.read_text())["address"]
        procs = [start(f"worker{i}", ["worker", address, "--nthreads", "1", "--no-dashboard", "--name", f"w{i}",
                                      "--local-directory", str(log_dir / f"worker{i}"),
                                      "--nanny" if nanny else "--no-nanny"]) for i in range(workers)]
        with Client(address, set_as_default=False, timeout=timeout_s) as client:
            client.wait_for_workers(workers, timeout=timeout_s)
            link = client.dashboard_link if dashboard else None
        yield DaskProcesses(address, link, scheduler, procs, log_dir)
    finally:
        for proc in reversed(started):          # workers first, then the scheduler
            if proc.poll() is None:
                proc.terminate()
        for proc in reversed(started):
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if not keep:
            shutil.rmtree(log_dir, ignore_errors=True)
