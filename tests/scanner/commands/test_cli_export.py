"""``scanner export``: a mesh to STL in millimetres for a slicer, OBJ, GLB; watertightness reported."""

import numpy as np
import open3d as o3d
import pytest

from scanner.cli import main
from scanner.io.mesh import Mesh, read_mesh, write_mesh


@pytest.fixture
def closed_ply(tmp_path):
    box = o3d.geometry.TriangleMesh.create_box(0.04, 0.03, 0.02)
    path = tmp_path / "box.ply"
    write_mesh(path, Mesh(np.asarray(box.vertices), np.asarray(box.triangles)))
    return path


def test_export_to_millimetre_stl_reports_watertight(closed_ply, tmp_path, capsys):
    out = tmp_path / "box.stl"
    assert main(["export", str(closed_ply), "--out", str(out), "--scale", "mm"]) == 0
    text = capsys.readouterr().out
    assert "40 x 30 x 20 mm" in text and "watertight: yes" in text
    back = read_mesh(out)
    assert back.unit == "mm" and np.allclose(back.vertices.max(axis=0), [0.04, 0.03, 0.02], atol=1e-6)


def test_an_open_mesh_is_reported_as_not_watertight(closed_ply, tmp_path, capsys):
    mesh = read_mesh(closed_ply)
    open_path = tmp_path / "open.ply"
    write_mesh(open_path, Mesh(mesh.vertices, mesh.triangles[:-1]))
    assert main(["export", str(open_path), "--out", str(tmp_path / "open.stl")]) == 0
    assert "watertight: no (3 open edges" in capsys.readouterr().out


@pytest.mark.parametrize("args,needle", [
    (["--out", "x.step"], "unknown mesh format '.step'"),
    (["--out", "x.glb", "--scale", "mm"], "metres by definition"),
])
def test_bad_exports_are_one_line_errors(closed_ply, tmp_path, capsys, args, needle):
    args = [a if not a.startswith("x.") else str(tmp_path / a) for a in args]
    assert main(["export", str(closed_ply), *args]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1
