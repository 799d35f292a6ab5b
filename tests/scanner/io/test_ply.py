"""PLY output: binary layout, header, round trip and readability by Open3D."""

import numpy as np
import open3d as o3d
import pytest

from calibration.errors import ScannerError
from scanner.io.ply import read_ply, write_ply


@pytest.fixture
def mesh():
    m = o3d.geometry.TriangleMesh.create_sphere(0.05, resolution=12)
    m.compute_vertex_normals()
    return np.asarray(m.vertices), np.asarray(m.triangles).astype(np.int64), np.asarray(m.vertex_normals)


def _header(path) -> list[str]:
    data = path.read_bytes()
    return data[: data.index(b"end_header\n")].decode("ascii").splitlines() + ["end_header"]


def test_header_fields_are_exact(tmp_path, mesh):
    v, t, n = mesh
    path = tmp_path / "m.ply"
    write_ply(path, v, t, n, comments=["scanner 0.1.0", "object: sphere"])
    assert _header(path) == [
        "ply",
        "format binary_little_endian 1.0",
        "comment units: metres",
        "comment frame: turntable (origin on the rotation axis at the platform surface, +z up the axis)",
        "comment scanner 0.1.0",
        "comment object: sphere",
        f"element vertex {len(v)}",
        "property float x", "property float y", "property float z",
        "property float nx", "property float ny", "property float nz",
        f"element face {len(t)}",
        "property list uchar int vertex_indices",
        "end_header",
    ]
    header_bytes = len("\n".join(_header(path))) + 1
    assert path.stat().st_size == header_bytes + len(v) * 24 + len(t) * 13
    assert [p.name for p in tmp_path.iterdir()] == ["m.ply"]  # no temporary left behind


def test_round_trip(tmp_path, mesh):
    v, t, n = mesh
    write_ply(tmp_path / "m.ply", v, t, n, comments=["hello"])
    back = read_ply(tmp_path / "m.ply")
    np.testing.assert_allclose(back.vertices, v, atol=1e-7)  # float32 on disk
    np.testing.assert_array_equal(back.triangles, t)
    np.testing.assert_allclose(back.normals, n, atol=1e-7)
    assert back.comments[-1] == "hello"

    write_ply(tmp_path / "bare.ply", v, t)
    bare = read_ply(tmp_path / "bare.ply")
    assert bare.normals is None
    assert "property float nx" not in _header(tmp_path / "bare.ply")


def test_open3d_reads_the_file(tmp_path, mesh):
    v, t, n = mesh
    write_ply(tmp_path / "m.ply", v, t, n)
    m = o3d.io.read_triangle_mesh(str(tmp_path / "m.ply"))
    np.testing.assert_allclose(np.asarray(m.vertices), v, atol=1e-7)
    np.testing.assert_array_equal(np.asarray(m.triangles), t)
    assert m.has_vertex_normals()


def test_other_plys_are_read_through_open3d(tmp_path, mesh):
    v, t, _ = mesh
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(t))
    o3d.io.write_triangle_mesh(str(tmp_path / "ascii.ply"), m, write_ascii=True)
    back = read_ply(tmp_path / "ascii.ply")
    np.testing.assert_allclose(back.vertices, v, atol=1e-6)
    np.testing.assert_array_equal(back.triangles, t)


def test_bad_input_is_refused(tmp_path, mesh):
    v, t, _ = mesh
    with pytest.raises(ValueError):
        write_ply(tmp_path / "x.ply", v, t + len(v))
    with pytest.raises(ValueError):
        write_ply(tmp_path / "x.ply", v, t, comments=["two\nlines"])
    (tmp_path / "junk.ply").write_bytes(b"not a ply\n")
    with pytest.raises(ScannerError):
        read_ply(tmp_path / "junk.ply")
