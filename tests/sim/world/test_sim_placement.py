"""Loading and placing object meshes: rigid placement and a useful error for every bad input."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest
from scipy.spatial.distance import pdist

from calibration import frames
from sim.errors import SimObjectError
from sim.world.placement import load_object_mesh, place_object

LIMITS = dict(working_radius_m=0.12, working_height_m=0.26)  # explicit limits, independent of the rig default


def _box(extent, centre=(0, 0, 0)):
    m = o3d.geometry.TriangleMesh.create_box(*extent)
    m.translate(np.asarray(centre) - np.asarray(extent) / 2)
    return np.asarray(m.vertices).copy(), np.asarray(m.triangles).astype(np.int32)


def test_placement_is_rigid_keeps_order_and_stands_on_axis():
    rng = np.random.default_rng(3)
    v = rng.normal(size=(200, 3)) * [0.015, 0.01, 0.02] + [0.5, -0.2, 0.3]
    f = rng.integers(0, 200, size=(100, 3)).astype(np.int32)
    placed, f2, object_from_input = place_object(v, f, **LIMITS)
    np.testing.assert_allclose(pdist(placed), pdist(v), atol=1e-12)
    np.testing.assert_allclose(placed, frames.apply(object_from_input, v), atol=1e-12)
    assert np.array_equal(f2, f)
    assert placed[:, 2].min() == pytest.approx(0.0, abs=1e-15)
    lo, hi = placed.min(axis=0), placed.max(axis=0)
    np.testing.assert_allclose((lo[:2] + hi[:2]) / 2, 0.0, atol=1e-12)
    r = object_from_input[:3, :3]
    np.testing.assert_allclose(r, np.eye(3))


def test_y_up_rotates_y_to_z_without_mirroring():
    v, f = _box((0.02, 0.10, 0.04), centre=(0.0, 0.05, 0.0))
    v = np.vstack([v, [[0.0, 0.1, 0.0]]])   # a marker at the top in y
    placed, _, object_from_input = place_object(v, f, up="y", **LIMITS)
    r = object_from_input[:3, :3]
    np.testing.assert_allclose(r @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_allclose(np.ptp(placed, axis=0), [0.02, 0.04, 0.10], atol=1e-12)
    assert placed[-1, 2] == pytest.approx(0.10)
    np.testing.assert_allclose(pdist(placed), pdist(v), atol=1e-12)


def test_millimetre_mesh_is_rejected_with_a_scale_hint():
    v, f = _box((100.0, 80.0, 150.0), centre=(0, 0, 75.0))   # a 10 x 8 x 15 cm object in mm
    with pytest.raises(SimObjectError) as e:
        place_object(v, f, **LIMITS)
    msg = str(e.value)
    assert "100000.0 x 80000.0 x 150000.0 mm" in msg
    assert "radius 120 mm, height 260 mm" in msg
    assert "millimetres" in msg and "0.001" in msg and "even then" not in msg


def test_millimetre_mesh_that_is_too_large_even_in_metres_names_both_problems():
    v, f = _box((200.0, 200.0, 200.0), centre=(0, 0, 100.0))
    with pytest.raises(SimObjectError) as e:
        place_object(v, f, source="cube_mm.ply", **LIMITS)
    msg = str(e.value)
    assert msg.startswith("object mesh cube_mm.ply is 200000.0 x")
    assert "is the mesh in millimetres? scale it by 0.001" in msg
    assert "even then it is 200 x 200 x 200 mm" in msg


def test_too_large_in_metres_suggests_scaling_down():
    v, f = _box((0.1, 0.1, 0.4))
    with pytest.raises(SimObjectError, match="height 400.0 mm") as e:
        place_object(v, f, **LIMITS)
    assert "millimetres" not in str(e.value) and "scale the mesh down" in str(e.value)


def test_unknown_up_axis():
    v, f = _box((0.01, 0.01, 0.01))
    with pytest.raises(SimObjectError, match="up='z' or up='y'"):
        place_object(v, f, up="x", **LIMITS)


def _write_ascii_ply(path, vertices, faces=None):
    lines = ["ply", "format ascii 1.0", f"element vertex {len(vertices)}",
             "property float x", "property float y", "property float z"]
    if faces is not None:
        lines += [f"element face {len(faces)}", "property list uchar int vertex_indices"]
    lines.append("end_header")
    lines += [" ".join(str(c) for c in v) for v in vertices]
    if faces is not None:
        lines += ["3 " + " ".join(str(i) for i in t) for t in faces]
    path.write_text("\n".join(lines) + "\n")


def test_loads_a_good_mesh(tmp_path):
    v, f = _box((0.05, 0.06, 0.07))
    path = tmp_path / "box.ply"
    o3d.io.write_triangle_mesh(str(path), o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(f)))
    v2, f2 = load_object_mesh(path)
    assert v2.dtype == np.float64 and f2.dtype == np.int32
    assert len(f2) == 12
    np.testing.assert_allclose(np.ptp(v2, axis=0), [0.05, 0.06, 0.07], atol=1e-6)


@pytest.mark.parametrize("case, expected", [
    ("missing", "does not exist"),
    ("directory", "is a directory"),
    ("empty", "is empty (0 bytes)"),
    ("garbage_ply", "does not start with the PLY magic"),
    ("garbage_stl", "not a valid binary STL"),
    ("garbage_obj", "binary data"),
    ("text_obj", "no vertices could be read"),
    ("point_cloud", "no triangles (a point cloud?)"),
    ("unsupported", "unsupported type '.xyz'"),
    ("nan", "NaN or infinite"),
    ("degenerate", "degenerate"),
])
def test_bad_inputs_raise_useful_errors(tmp_path, case, expected):
    rng = np.random.default_rng(0)
    path = {"missing": tmp_path / "nope.ply", "directory": tmp_path / "dir.ply",
            "unsupported": tmp_path / "cloud.xyz", "garbage_stl": tmp_path / "g.stl",
            "garbage_obj": tmp_path / "g.obj", "text_obj": tmp_path / "t.obj"}.get(case, tmp_path / f"{case}.ply")
    if case == "directory":
        path.mkdir()
    elif case == "empty":
        path.write_bytes(b"")
    elif case in ("garbage_ply", "garbage_stl", "garbage_obj"):
        path.write_bytes(b"\x00" + rng.integers(0, 256, 999, dtype=np.uint8).tobytes())
    elif case == "text_obj":
        path.write_text("this is not a mesh\njust some words\n")
    elif case == "point_cloud":
        _write_ascii_ply(path, rng.normal(size=(10, 3)))
    elif case == "unsupported":
        path.write_text("0 0 0\n1 0 0\n0 1 0\n")
    elif case == "nan":
        _write_ascii_ply(path, [[0, 0, 0], [1, 0, 0], ["nan", 1, 0]], [[0, 1, 2]])
    elif case == "degenerate":
        _write_ascii_ply(path, [[0.1, 0.1, 0.1]] * 3, [[0, 1, 2]])
    with pytest.raises(SimObjectError) as e:
        load_object_mesh(path)
    msg = str(e.value)
    assert expected in msg
    assert str(path) in msg, "the message names the file"
    assert ";" in msg and "\n" not in msg, "one line: the problem, then the way out"
