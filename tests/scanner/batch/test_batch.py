"""scanner batch on an in-process Dask cluster: meshes identical to a single reconstruction, fsspec
sessions, a damaged session failing alone, and finished sessions skipped on a rerun."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from types import SimpleNamespace

import fsspec
import pytest

from scanner.batch import tasks
from scanner.batch.compare import mesh_files_difference
from scanner.batch.plan import ReconstructionSettings, find_sessions, plan_sessions
from scanner.batch.run import BatchOptions, run_batch
from scanner.batch.storage import Location
from scanner.sessions.folder import Session
from tests.scanner.batch.conftest import copy_session

REMOTE = "memory://batch-test/remote"


@pytest.fixture(scope="module")
def client():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) \
            as cluster, distributed.Client(cluster, set_as_default=False) as c:
        yield c


@pytest.fixture(scope="module")
def first_run(captured, tmp_path_factory, client):
    """A batch of a local session, a damaged one (a file:// URL) and one on a filesystem without a
    shared disk (fsspec's memory://)."""
    tmp = tmp_path_factory.mktemp("batch")
    local = copy_session(captured, tmp / "local")
    damaged = copy_session(captured, tmp / "damaged")
    frame = Session(damaged).station_dir(2) / Session(damaged).read_record(2).frames[7].file
    frame.write_bytes(frame.read_bytes()[:-100])                      # a truncated frame
    fs, path = fsspec.core.url_to_fs(REMOTE)
    fs.put(str(captured) + "/", path + "/", recursive=True)
    options = BatchOptions(sessions=(str(local), f"file://{damaged}", REMOTE), progress=False,
                           summary=str(tmp / "summary.json"))
    return SimpleNamespace(tmp=tmp, local=local, options=options, summary=run_batch(options, client=client))


def test_meshes_are_those_of_a_single_reconstruction_and_a_damaged_session_fails_alone(first_run, reference_mesh):
    summary, local = first_run.summary, first_run.local
    rows = {r.name: r for r in summary.rows}
    assert [r.status for r in summary.rows] == ["reconstructed", "failed", "reconstructed"]
    assert rows["damaged"].reason.startswith("scans of station 2: frame ") and "checksum" in rows["damaged"].reason
    assert mesh_files_difference(reference_mesh, local / "mesh.ply").identical(1e-9)
    with fsspec.open(f"{REMOTE}/mesh.ply", "rb") as f:
        (first_run.tmp / "remote.ply").write_bytes(f.read())
    assert mesh_files_difference(reference_mesh, first_run.tmp / "remote.ply").identical(1e-9)
    with fsspec.open(f"{REMOTE}/reconstruction.json", "rt") as f:
        record = json.load(f)
    assert record["mesh"] == f"{REMOTE}/mesh.ply" and record["stations"] == list(range(6))
    for name in ("local", "remote"):
        r = rows[name]
        assert r.views == 6 and r.points > 10000 and r.watertight
        assert 0 < r.median_error_m < 1e-3 and set(r.stage_cpu_s) == {"scans", "register_fuse", "evaluate"}
    # 3 sessions: a task per view, registration and fusion, the evaluation against the ground truth.
    saved = json.loads((first_run.tmp / "summary.json").read_text())
    assert (saved["reconstructed"], saved["failed"], saved["tasks"]) == (2, 1, 3 * (6 + 1 + 1))


def test_every_worker_is_warmed_and_its_tasks_are_accounted(first_run, client):
    """The warm-up plugin (imports and Numba loaded before the graph) is on every worker and stays
    registered for workers that join later; each task's worker and times are in the summary."""
    from scanner.batch.warm import WarmUp

    assert all(WarmUp.name in plugins for plugins in client.run(lambda dask_worker: list(dask_worker.plugins))
               .values())
    assert WarmUp.name in client.run_on_scheduler(lambda dask_scheduler: list(dask_scheduler.worker_plugins))
    summary = first_run.summary
    done = [r for r in summary.rows if r.status == "reconstructed"]
    assert all(len(r.tasks) == 6 + 1 + 1 for r in done)
    assert {t["kind"] for r in done for t in r.tasks} == {"scans", "register_fuse", "evaluate"}
    busy = summary.worker_busy_s()
    assert 1 <= len(busy) <= 2 and all(0 < b <= summary.wall_s for b in busy.values())
    assert sum(t["cpu_s"] for r in done for t in r.tasks) == pytest.approx(sum(r.cpu_s for r in done))


def test_a_rerun_skips_the_finished_sessions(first_run, client):
    local = first_run.local
    before = (local / "mesh.ply").stat().st_mtime_ns
    again = run_batch(first_run.options, client=client)
    assert [r.status for r in again.rows] == ["skipped", "failed", "skipped"]
    assert again.tasks == 6 + 1 + 1 and (local / "mesh.ply").stat().st_mtime_ns == before      # the damaged one's
    first = first_run.summary.rows[0]
    assert (again.rows[0].median_error_m, again.rows[0].triangles) == (first.median_error_m, first.triangles)


def test_other_settings_or_a_changed_mesh_are_not_finished(first_run, tmp_path):
    done = tmp_path / "s"
    shutil.copytree(first_run.local, done)
    sessions = find_sessions([str(done)])
    assert plan_sessions(sessions, ReconstructionSettings())[0].finished
    assert not plan_sessions(sessions, ReconstructionSettings(voxel_m=0.005))[0].finished
    assert not plan_sessions(sessions, ReconstructionSettings(register_views=False))[0].finished
    assert not plan_sessions(sessions, ReconstructionSettings(method_options={"subpixel": "false"}))[0].finished
    assert not plan_sessions(sessions, ReconstructionSettings(), force=True)[0].finished
    mesh = done / "mesh.ply"
    mesh.write_bytes(mesh.read_bytes()[:-12])                               # not the recorded mesh any more
    assert not plan_sessions(sessions, ReconstructionSettings())[0].finished
    bad = plan_sessions(sessions, ReconstructionSettings(method_options={"rows": "false"}))[0]
    assert bad.job is None and "decides what was captured" in bad.error


def test_a_method_that_combines_stations_runs_as_one_scan_task(captured, reference_mesh, tmp_path):
    """Tasks are plain functions: one scan task for the whole session (as for a laser sweep's sectors),
    then registration and fusion, give the single reconstruction's mesh too."""
    plan = plan_sessions([Location.of(captured)], ReconstructionSettings(), out_root=Location.of(tmp_path))[0]
    job = replace(plan.job, independent_stations=False)
    assert job.station_groups() == [None] and job.work == Location.of(tmp_path / "vase")
    done = tasks.register_and_fuse(job, [tasks.scan_stations(job, None)])
    assert done.views == 6 and not (captured / "mesh.ply").exists()
    assert mesh_files_difference(reference_mesh, tmp_path / "vase" / "mesh.ply").identical(1e-9)
