"""``scanner batch --scheduler``: a scheduler and two workers as separate processes, one worker killed
mid-run; the scheduler runs its task again on the other and both meshes come out, identical to a
single reconstruction. And the local cluster ``scanner batch --workers N`` starts: its workers warmed,
its scheduler sending every ready task at once."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from scanner.batch.cluster import dask_client, dask_processes
from scanner.batch.compare import mesh_files_difference
from tests.scanner.batch.conftest import copy_session

pytestmark = pytest.mark.slow


def test_cli_on_a_separate_scheduler_survives_a_killed_worker(captured, reference_mesh, tmp_path):
    distributed = pytest.importorskip("distributed")
    sessions = [copy_session(captured, tmp_path / name) for name in ("a", "b")]
    with dask_processes(2, nanny=False, dashboard=True, log_dir=tmp_path / "dask") as cluster, \
            distributed.Client(cluster.address, set_as_default=False) as observer:
        pids = observer.run(os.getpid)
        assert sorted(pids.values()) == sorted(p.pid for p in cluster.workers)
        batch = subprocess.Popen([sys.executable, "-m", "scanner.cli", "batch", *map(str, sessions),
                                  "--scheduler", cluster.address, "--no-progress", "--no-evaluate",
                                  "--summary", str(tmp_path / "batch.json")],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 120
        busy = {}
        while not busy and batch.poll() is None and time.monotonic() < deadline:
            busy = {w: keys for w, keys in observer.processing().items() if keys}
            time.sleep(0.02)
        assert busy, "no task ever ran"
        victim, lost = next(iter(busy.items()))
        os.kill(pids[victim], signal.SIGKILL)                 # the worker dies in the middle of a task
        out, err = batch.communicate(timeout=300)
        survivors = observer.nthreads()
    assert batch.returncode == 0, err[-2000:]
    assert victim not in survivors and len(survivors) == 1
    assert f"the scheduler at {cluster.address} (2 worker(s)" in out and "dashboard: http://127.0.0.1:" in out
    summary = json.loads((tmp_path / "batch.json").read_text())
    assert (summary["reconstructed"], summary["failed"], summary["tasks"]) == (2, 0, 2 * (6 + 1))
    assert any(key.startswith(("scan-", "fuse-")) for key in lost)          # the lost task was one of the batch's
    for session in sessions:
        assert mesh_files_difference(reference_mesh, session / "mesh.ply").identical(1e-9)


def test_a_local_cluster_warms_its_workers_and_sends_every_ready_task():
    pytest.importorskip("distributed")

    def warmed(dask_worker):
        return "scanner-warm-up" in dask_worker.plugins and "scanner.batch.tasks" in sys.modules \
            and os.environ.get("SCANNER_THREADS") == "1"

    def threads_a_hash_map_adds(dask_worker):
        # Open3D's TBB pool, started by the warm-up on one core, stays one thread (unwarmed: +1 on 2 cores).
        import numpy as np
        import open3d as o3d

        before = len(os.listdir(f"/proc/{os.getpid()}/task"))
        table = o3d.core.HashMap(400_000, o3d.core.int32, (3,), o3d.core.float32, (1,), device=o3d.core.Device("CPU:0"))
        table.insert(o3d.core.Tensor(np.arange(600_000, dtype=np.int32).reshape(-1, 3)),
                     o3d.core.Tensor(np.zeros((200_000, 1), np.float32)))
        return len(os.listdir(f"/proc/{os.getpid()}/task")) - before

    with dask_client(workers=1, dashboard_address="127.0.0.1:0") as (client, info):
        assert info.kind == "local" and info.workers == 1
        assert list(client.run(warmed).values()) == [True]
        if sys.platform.startswith("linux"):
            assert list(client.run(threads_a_hash_map_adds).values()) == [0]
        assert client.run_on_scheduler(lambda dask_scheduler: dask_scheduler.WORKER_SATURATION) == float("inf")
