"""``scanner demo --quick`` from the command line, on the multi-coloured vase with a colour camera.

The figures are pinned within about 2x of those measured for the README (320x256 camera, 8 stops,
seed 0): median error 0.32 mm over the whole mesh (0.36 mm, 79.9% complete over the observed surface), colour error CIE76 delta E*ab 4.2 after one
exposure gain (1.18) and 7.8 as stored; the folder keeps 15 MB (``--keep-frames decoded``).
"""

import json

import numpy as np
import pytest

from scanner.cli import main
from scanner.fusion.meshing import mesh_stats
from scanner.io.mesh import read_mesh

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("quick") / "demo"
    code = main(["demo", "--quick", "--out", str(out), "--rig-option", "object_colour=patches",
                 "--rig-option", "camera_colour=true"])
    return out, code, json.loads((out / "report.json").read_text())


def test_quick_demo_scans_calibrated_with_colour(quick):
    out, code, report = quick
    assert code == 0
    assert report["options"]["quick"] and report["views"] == 8 and report["methods"]["gray"]["camera"] == [320, 256]
    assert report["calibration_source"] == "estimated" and report["accuracy_true_calibration"] is None
    acc, colour = report["accuracy"], report["colour"]
    assert acc["accuracy_median_m"] < 0.0008 and acc["completeness"] > 0.4 and report["mesh"]["watertight"]
    # The README's quick demo (the grey vase: 0.370 mm = 0.157% of the diagonal over the observed surface,
    # 79.8% complete, F-score 0.76, watertight, genus 0); this run of the same geometry in colour measured
    # 0.153%, 79.9%, 0.755. Pinned within 2x (completeness and F-score: what is missing within 2x).
    seen = report["observed"]
    assert seen["relative_to_diagonal"]["accuracy_median"] < 2 * 0.00157
    assert seen["completeness"] > 1 - 2 * (1 - 0.798) and seen["f_score"] > 1 - 2 * (1 - 0.76)
    assert report["genus"] == {"mesh": 0, "truth": 0}
    assert colour["delta_e_median"] < 8.2 and colour["delta_e_median_as_stored"] < 16
    assert 0.6 < colour["exposure_gain"] < 2.4 and colour["vertices"] > 2000
    mesh = read_mesh(out / "mesh.ply")
    assert mesh.colours is not None and len(np.unique(mesh.colours // 32, axis=0)) > 10   # many colours
    assert (out / "scan_gray" / "previews" / "mesh_colour.png").exists()


def test_quick_demo_keeps_what_resumes_and_reprocesses(quick):
    out, _, _ = quick
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    assert size < 30e6                                        # 15 MB measured
    pose_frames = {p.name[4:] for p in (out / "calibration" / "poses").rglob("*.png")}
    assert pose_frames == {"white.png"}
    station = {p.name[4:] for p in (out / "scan_gray" / "frames").rglob("0*_*")}     # Zstandard TIFF
    assert station == {"white.tif", "black.tif"}
    assert (out / "scan_gray" / "scans" / "index.json").exists()


def test_the_quick_mesh_exports_for_a_slicer_and_the_web(quick, tmp_path, capsys):
    out, _, _ = quick
    assert main(["export", str(out / "mesh.ply"), "--out", str(tmp_path / "vase.stl"), "--scale", "mm"]) == 0
    assert "watertight: yes" in capsys.readouterr().out
    stl = read_mesh(tmp_path / "vase.stl")
    assert mesh_stats(stl.vertices, stl.triangles).watertight
    assert main(["export", str(out / "mesh.ply"), "--out", str(tmp_path / "vase.glb")]) == 0
    glb = read_mesh(tmp_path / "vase.glb")
    ply = read_mesh(out / "mesh.ply")
    assert len(glb.vertices) == len(ply.vertices) == len(stl.vertices)
    assert np.abs(glb.vertices - ply.vertices).max() < 1e-6
