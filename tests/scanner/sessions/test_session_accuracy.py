"""A session scan is as accurate as ``scanner demo`` on the same simulated object.

Accuracy is measured against the simulator's ground truth (``ground_truth/object_placed.ply``),
which the reconstruction never reads.
"""

from pathlib import Path

import numpy as np
import pytest

from scanner.demo.evaluation import evaluate_mesh
from scanner.demo.run import DemoOptions, run_demo
from scanner.io.ply import read_ply
from scanner.sessions.reconstruct import reconstruct_session
from scanner.sessions.start import start_scan
from tests.paths import EXAMPLES

pytestmark = pytest.mark.slow
VIEWS, WIDTH, SEED = 6, 96, 3


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    report = run_demo(DemoOptions(out_dir=out, views=VIEWS, camera_width=WIDTH, seed=SEED, progress=False,
                                  true_calibration=True,    # the calibration a sim rig file uses too
                                  rig_profile="ideal"))     # and the rig (the example names no profile)
    return out, report


def small_example(name: str, tmp_path: Path) -> Path:
    text = (EXAMPLES / name).read_text()
    text = text.replace("camera_width = 640", f"camera_width = {WIDTH}").replace("seed = 0", f"seed = {SEED}")
    path = tmp_path / name
    path.write_text(text.replace("views = 16", f"views = {VIEWS}"))
    return path


def accuracy(session_path: Path, vertices, triangles):
    truth = read_ply(session_path / "ground_truth" / "object_placed.ply")
    return evaluate_mesh(vertices, triangles, truth.vertices, truth.triangles).to_dict()


def sorted_rows(v):
    return v[np.lexsort(v.T)]


def test_the_sim_example_gives_the_demo_mesh(demo, tmp_path):
    out, report = demo
    session = start_scan(small_example("sim.toml", tmp_path), tmp_path / "S", progress=False).session
    result = reconstruct_session(session, progress=False)
    # Same frames, same stages: the very same surface (vertex order aside).
    assert np.array_equal(sorted_rows(read_ply(session.path / "mesh.ply").vertices),
                          sorted_rows(read_ply(out / "mesh.ply").vertices))
    acc = accuracy(session.path, result.vertices, result.triangles)
    assert acc["accuracy_median_m"] == pytest.approx(report["accuracy"]["accuracy_median_m"], rel=0.02)  # sampling


def test_the_sim_horus_example_is_as_accurate_as_the_demo(demo, tmp_path):
    _, report = demo
    session = start_scan(small_example("sim-horus.toml", tmp_path), tmp_path / "S", progress=False).session
    result = reconstruct_session(session, progress=False)
    acc = accuracy(session.path, result.vertices, result.triangles)
    ref = report["accuracy"]
    # The emulated board's moves err differently from the sim turntable's: as accurate, not identical.
    assert acc["accuracy_median_m"] <= 1.25 * ref["accuracy_median_m"]
    assert acc["completeness"] >= 0.95 * ref["completeness"]
