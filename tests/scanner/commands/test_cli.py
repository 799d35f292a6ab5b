"""The command line: bad input gets one clear line and a non-zero exit, never a traceback."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.paths import ROOT


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "scanner.cli", *args], capture_output=True, text=True,
                          env=env, cwd=cwd or ROOT, timeout=300, check=False)


def assert_one_line_error(r: subprocess.CompletedProcess, *needles: str) -> None:
    assert r.returncode != 0
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("scanner: error:")
    for n in needles:
        assert n in lines[0], lines[0]


@pytest.fixture
def out(tmp_path):
    return tmp_path / "out"


def test_missing_object(out, tmp_path):
    r = run_cli("demo", "--out", str(out), "--object", str(tmp_path / "nope.ply"))
    assert_one_line_error(r, "nope.ply", "does not exist")


def test_empty_object_file(out, tmp_path):
    p = tmp_path / "empty.ply"
    p.write_bytes(b"")
    r = run_cli("demo", "--out", str(out), "--object", str(p), "--camera-width", "160")
    assert_one_line_error(r, "empty.ply")


def test_corrupt_object_file(out, tmp_path):
    p = tmp_path / "corrupt.stl"
    p.write_bytes(np.random.default_rng(0).bytes(3000))
    r = run_cli("demo", "--out", str(out), "--object", str(p), "--camera-width", "160")
    assert_one_line_error(r, "corrupt.stl")


def test_point_cloud_is_not_a_mesh(out, tmp_path):
    p = tmp_path / "cloud.ply"
    pts = np.random.default_rng(0).random((50, 3)) * 0.1
    header = f"ply\nformat ascii 1.0\nelement vertex {len(pts)}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    p.write_text(header + "\n".join(" ".join(f"{v:.5f}" for v in row) for row in pts) + "\n")
    r = run_cli("demo", "--out", str(out), "--object", str(p), "--camera-width", "160")
    assert_one_line_error(r, "cloud.ply")


def test_not_a_mesh_format(out, tmp_path):
    p = tmp_path / "notes.txt"
    p.write_text("hello")
    r = run_cli("demo", "--out", str(out), "--object", str(p), "--camera-width", "160")
    assert_one_line_error(r, "notes.txt")


def test_object_too_large(out, tmp_path):
    # A 20 cm cube written in millimetres: 200 m across.
    p = tmp_path / "cube_mm.ply"
    import open3d as o3d
    mesh = o3d.geometry.TriangleMesh.create_box(200.0, 200.0, 200.0)
    o3d.io.write_triangle_mesh(str(p), mesh)
    r = run_cli("demo", "--out", str(out), "--object", str(p), "--camera-width", "160")
    assert_one_line_error(r, "cube_mm.ply", "millimetres")


@pytest.mark.parametrize("args, needle", [
    (["--views", "2"], "--views"),
    (["--views", "-4"], "--views"),
    (["--views", "many"], "--views"),
    (["--seed", "-1"], "--seed"),
    (["--up", "x"], "--up"),
    (["--voxel-mm", "0"], "--voxel-mm"),
])
def test_bad_option_values(out, args, needle):
    r = run_cli("demo", "--out", str(out), *args)
    assert_one_line_error(r, needle)


def test_out_is_a_file(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    r = run_cli("demo", "--out", str(f))
    assert_one_line_error(r, "not a folder")


def test_missing_required_out():
    r = run_cli("demo")
    assert_one_line_error(r, "--out")


def test_laser_demo_with_too_few_views_is_a_clear_error_before_anything_runs(out):
    r = run_cli("demo", "--out", str(out), "--method", "laser", "--views", "8", "--camera-width", "160")
    assert_one_line_error(r, "too sparse", "--views 180")
    assert not out.exists()
