"""Every mesh export read back by a second library: the same vertices, bounds within 1e-6 m, units, colours.

PLY through Open3D, STL through numpy-stl and trimesh (watertight), OBJ through trimesh, GLB through
pygltflib and trimesh; and each through :func:`scanner.io.mesh.read_mesh`.
"""

import json

import numpy as np
import open3d as o3d
import pytest

from calibration.errors import ScannerError
from scanner.fusion.meshing import mesh_stats
from scanner.io.mesh import Mesh, read_mesh, write_mesh

pygltflib = pytest.importorskip("pygltflib")
stl_mesh = pytest.importorskip("stl.mesh")
trimesh = pytest.importorskip("trimesh")

TOL_M = 1e-6


@pytest.fixture(scope="module")
def mesh() -> Mesh:
    """A closed sphere of 5 cm radius standing on the platform, off the axis, with colours and normals."""
    sphere = o3d.geometry.TriangleMesh.create_sphere(radius=0.05, resolution=24)
    sphere.compute_vertex_normals()
    v = np.asarray(sphere.vertices) + [0.0123, -0.0456, 0.05]
    colours = np.random.default_rng(0).integers(0, 256, (len(v), 3)).astype(np.uint8)
    m = Mesh(v, np.asarray(sphere.triangles), np.asarray(sphere.vertex_normals), ["scanner test"], colours=colours)
    assert mesh_stats(m.vertices, m.triangles).watertight
    return m


def _bounds_close(points_m: np.ndarray, mesh: Mesh) -> None:
    lo, hi = mesh.bounds_m
    assert np.abs(points_m.min(axis=0) - lo).max() < TOL_M
    assert np.abs(points_m.max(axis=0) - hi).max() < TOL_M


def test_ply_through_open3d(mesh, tmp_path):
    path = tmp_path / "scan.ply"
    write_mesh(path, mesh)
    other = o3d.io.read_triangle_mesh(str(path))
    assert len(other.vertices) == len(mesh.vertices) and len(other.triangles) == len(mesh.triangles)
    _bounds_close(np.asarray(other.vertices), mesh)
    assert np.array_equal(np.rint(np.asarray(other.vertex_colors) * 255).astype(np.uint8), mesh.colours)
    assert b"comment units: metres" in path.read_bytes()[:400]
    back = read_mesh(path)
    assert np.array_equal(back.colours, mesh.colours) and back.unit == "m" and back.unit_recorded


@pytest.mark.parametrize("unit,scale", [("m", 1.0), ("mm", 1e-3)])
def test_stl_through_numpy_stl_and_trimesh_is_watertight(mesh, tmp_path, unit, scale):
    path = tmp_path / "scan.stl"
    write_mesh(path, mesh, unit=unit)
    other = stl_mesh.Mesh.from_file(str(path))
    corners = other.vectors.reshape(-1, 3).astype(np.float64) * scale
    assert len(other.vectors) == len(mesh.triangles)
    assert len(np.unique(other.vectors.reshape(-1, 3), axis=0)) == len(mesh.vertices)
    _bounds_close(corners, mesh)
    assert f"units: {'millimetres' if unit == 'mm' else 'metres'}".encode() in path.read_bytes()[:80]
    loaded = trimesh.load(str(path), force="mesh")
    assert loaded.is_watertight and len(loaded.vertices) == len(mesh.vertices)
    back = read_mesh(path)
    assert len(back.vertices) == len(mesh.vertices) and back.unit == unit
    _bounds_close(back.vertices, mesh)
    assert mesh_stats(back.vertices, back.triangles).watertight


@pytest.mark.parametrize("unit,scale", [("m", 1.0), ("mm", 1e-3)])
def test_obj_through_trimesh_with_colours_and_material(mesh, tmp_path, unit, scale):
    path = tmp_path / "scan.obj"
    write_mesh(path, mesh, unit=unit)
    assert (tmp_path / "scan.mtl").read_text().count("newmtl") == 1
    other = trimesh.load(str(path), process=False, force="mesh")
    assert len(other.vertices) == len(mesh.vertices) and len(other.faces) == len(mesh.triangles)
    _bounds_close(np.asarray(other.vertices) * scale, mesh)
    assert np.allclose(other.visual.material.diffuse[:3], 255)      # the neutral material was found
    # trimesh shows the material rather than the vertex colours when there is one; without it, the colours:
    plain = trimesh.load(str(path), process=False, force="mesh", skip_materials=True)
    assert np.abs(plain.visual.vertex_colors[:, :3].astype(int) - mesh.colours).max() <= 1
    back = read_mesh(path)
    assert back.unit == unit and np.array_equal(back.colours, mesh.colours)
    assert np.abs(back.normals - mesh.normals).max() < 1e-5
    _bounds_close(back.vertices, mesh)


def test_glb_through_pygltflib_and_trimesh(mesh, tmp_path):
    path = tmp_path / "scan.glb"
    write_mesh(path, mesh)
    gltf = pygltflib.GLTF2().load(str(path))
    prim = gltf.meshes[0].primitives[0]
    acc = gltf.accessors[prim.attributes.POSITION]
    view = gltf.bufferViews[acc.bufferView]
    data = gltf.binary_blob()[view.byteOffset: view.byteOffset + view.byteLength]
    positions = np.frombuffer(data, "<f4").reshape(-1, 3).astype(np.float64)
    assert acc.count == len(mesh.vertices) == len(positions)
    _bounds_close(positions, mesh)
    _bounds_close(np.array([acc.min, acc.max]), mesh)
    assert gltf.asset.extras["units"] == "metres"
    # trimesh applies the node's rotation: glTF's +y up is the turntable's +z.
    scene_mesh = trimesh.load(str(path), force="mesh")
    assert len(scene_mesh.vertices) == len(mesh.vertices)
    lo, hi = mesh.bounds_m
    assert np.allclose(scene_mesh.bounds[:, 1], [lo[2], hi[2]], atol=TOL_M)
    back = read_mesh(path)
    _bounds_close(back.vertices, mesh)
    assert np.abs(back.vertices - mesh.vertices).max() < TOL_M
    assert np.abs(back.colours.astype(int) - mesh.colours).max() <= 1
    with pytest.raises(ScannerError, match="metres by definition"):
        write_mesh(tmp_path / "mm.glb", mesh, unit="mm")


def test_unknown_formats_and_damaged_files_are_clear_errors(mesh, tmp_path):
    with pytest.raises(ScannerError, match="unknown mesh format"):
        write_mesh(tmp_path / "scan.fbx", mesh)
    with pytest.raises(ScannerError, match="does not exist"):
        read_mesh(tmp_path / "none.stl")
    for name, data in (("cut.stl", b"\0" * 84 + b"\1" * 30), ("bad.glb", b"glTF" + b"\0" * 30),
                       ("bad.obj", b"v 1 2\nf 1 2 3\n")):
        (tmp_path / name).write_bytes(data)
        with pytest.raises(ScannerError, match=name):
            read_mesh(tmp_path / name)
    doc = json.dumps({"asset": {"version": "2.0"}, "extensionsRequired": ["KHR_draco_mesh_compression"]}).encode()
    doc += b" " * (-len(doc) % 4)
    (tmp_path / "draco.glb").write_bytes(b"glTF" + np.array([2, 20 + len(doc), len(doc), 0x4E4F534A], "<u4").tobytes()
                                         + doc)
    with pytest.raises(ScannerError, match="KHR_draco_mesh_compression"):
        read_mesh(tmp_path / "draco.glb")


def test_a_foreign_stl_without_units_takes_the_default(mesh, tmp_path):
    path = tmp_path / "slicer.stl"
    corners = (mesh.vertices[mesh.triangles] * 1000).astype(np.float32)
    m = stl_mesh.Mesh(np.zeros(len(corners), dtype=stl_mesh.Mesh.dtype))
    m.vectors[:] = corners
    m.save(str(path))                      # numpy-stl's own header: no unit
    assert not read_mesh(path).unit_recorded
    _bounds_close(read_mesh(path, default_unit="mm").vertices, mesh)
