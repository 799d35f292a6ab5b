"""Property tests: every mesh, range-grid, PFM, image and ``.conf`` file a user hands in, damaged.

Each reader gets files written by our own writers and then cut short, overwritten, given a
huge or non-finite number, or a line removed (:mod:`tests.bad_files`); each must answer with a
result it can stand behind (finite coordinates, indices in range) or one ScannerError naming the
file, never another exception and never an allocation the file's size cannot justify.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("hypothesis")
from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from calibration.errors import ScannerError  # noqa: E402
from scanner.io.images import read_image  # noqa: E402
from scanner.io.mesh import Mesh, read_mesh, write_mesh  # noqa: E402
from scanner.io.pfm import read_pfm, write_pfm  # noqa: E402
from scanner.io.ply_elements import read_ply_elements  # noqa: E402
from scanner.io.range_grid import read_range_grid  # noqa: E402
from scanner.io.stanford_conf import read_conf, write_conf  # noqa: E402
from tests.bad_files import byte_mutation, check_reader, number_mutation, text_mutation  # noqa: E402
from tests.scanner.io.plyfile_grids import write_range_grid  # noqa: E402


def _mesh() -> Mesh:
    rng = np.random.default_rng(0)
    v = rng.uniform(-0.05, 0.05, (12, 3))
    t = np.array([[0, 1, 2], [2, 3, 4], [4, 5, 6], [6, 7, 8], [8, 9, 10], [10, 11, 0]])
    n = v / np.linalg.norm(v, axis=1, keepdims=True)
    return Mesh(v, t, n, ["test mesh"], colours=rng.integers(0, 256, (12, 3)).astype(np.uint8))


def _valid_bytes(write, name: str) -> dict[str, bytes]:
    """The bytes of the files ``write(path)`` writes (a mesh and, for OBJ, its .mtl)."""
    with tempfile.TemporaryDirectory() as tmp:
        write(Path(tmp) / name)
        return {p.name: p.read_bytes() for p in Path(tmp).iterdir()}


def _case(files: dict[str, bytes]) -> tuple[tempfile.TemporaryDirectory, Path]:
    tmp = tempfile.TemporaryDirectory()
    for name, data in files.items():
        (Path(tmp.name) / name).write_bytes(data)
    return tmp, Path(tmp.name) / next(iter(files))


def _mesh_is_usable(mesh: Mesh) -> None:
    assert np.isfinite(mesh.vertices).all(), "a mesh with non-finite vertices was accepted"
    assert len(mesh.vertices) > 0
    if mesh.normals is not None:
        assert np.isfinite(mesh.normals).all(), "non-finite normals were accepted"


MESHES = {fmt: _valid_bytes(lambda p: write_mesh(p, _mesh()), f"m{fmt}") for fmt in (".ply", ".stl", ".obj", ".glb")}
_ASCII_PLY = ("ply\nformat ascii 1.0\ncomment units: metres\nelement vertex 4\nproperty float x\nproperty float y\n"
              "property float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n"
              "0 0 0\n0.01 0 0\n0 0.01 0\n0 0 0.01\n3 0 1 2\n3 0 2 3\n").encode()


def _mutated(files: dict[str, bytes], header_limit: int | None = None):
    """Strategies damaging the first file of ``files`` (the one a reader is given)."""
    first = next(iter(files))
    return text_mutation(files[first], header_limit=header_limit).map(lambda d: {**files, first: d})


@pytest.mark.parametrize("fmt", [".ply", ".stl", ".obj", ".glb"])
@given(data=st.data())
def test_damaged_meshes_give_a_mesh_or_a_clear_error(fmt, data):
    files = data.draw(_mutated(MESHES[fmt], header_limit=400))
    tmp, path = _case(files)
    with tmp:
        check_reader(read_mesh, path, check_result=_mesh_is_usable)


@given(data=st.data())
def test_damaged_ascii_ply_gives_a_mesh_or_a_clear_error(data):
    files = data.draw(_mutated({"a.ply": _ASCII_PLY}))
    tmp, path = _case(files)
    with tmp:
        check_reader(read_mesh, path, check_result=_mesh_is_usable)


@pytest.mark.parametrize("count", ["4000000000", "99999999999999999999", "-1", "2147483648"])
@pytest.mark.parametrize("element", ["vertex", "face"])
def test_a_huge_element_count_is_not_believed(tmp_path, element, count):
    data = MESHES[".ply"]["m.ply"]
    head, body = data.split(b"end_header\n", 1)
    lines = [(f"element {element} {count}".encode() if ln.startswith(f"element {element} ".encode()) else ln)
             for ln in head.split(b"\n")]
    path = tmp_path / "huge.ply"
    path.write_bytes(b"\n".join(lines) + b"end_header\n" + body)
    for read in (read_mesh, read_ply_elements):
        error = check_reader(read, path)
        assert isinstance(error, ScannerError), f"{read.__name__} accepted element {element} {count}"


def test_a_huge_stl_or_pfm_header_is_not_believed(tmp_path):
    stl = bytearray(MESHES[".stl"]["m.stl"])
    stl[80:84] = (2**32 - 1).to_bytes(4, "little")
    (tmp_path / "huge.stl").write_bytes(bytes(stl))
    assert isinstance(check_reader(read_mesh, tmp_path / "huge.stl"), ScannerError)
    (tmp_path / "huge.pfm").write_bytes(b"Pf\n4000000000 4000000000\n-1.0\n" + bytes(64))
    assert isinstance(check_reader(read_pfm, tmp_path / "huge.pfm"), ScannerError)


def _grid_bytes(text: bool) -> bytes:
    rng = np.random.default_rng(1)
    points = rng.uniform(-0.05, 0.05, (4, 5, 3))
    valid = rng.random((4, 5)) > 0.3
    with tempfile.TemporaryDirectory() as tmp:
        write_range_grid(Path(tmp) / "g.ply", points, valid, text=text)
        return (Path(tmp) / "g.ply").read_bytes()


GRIDS = {"ascii": _grid_bytes(True), "binary": _grid_bytes(False)}


def _grid_is_usable(grid) -> None:
    assert grid.points.shape == (*grid.valid.shape, 3)
    assert np.isfinite(grid.points[grid.valid]).all()


@pytest.mark.parametrize("kind", ["ascii", "binary"])
@given(data=st.data())
def test_damaged_range_grids_give_a_grid_or_a_clear_error(kind, data):
    files = data.draw(_mutated({"g.ply": GRIDS[kind]}, header_limit=GRIDS[kind].index(b"end_header")))
    tmp, path = _case(files)
    with tmp:
        check_reader(read_range_grid, path, check_result=_grid_is_usable)


def _pfm_bytes() -> bytes:
    image = np.random.default_rng(2).uniform(0, 64, (6, 7)).astype(np.float32)
    image[1, 2] = np.nan
    with tempfile.TemporaryDirectory() as tmp:
        write_pfm(Path(tmp) / "d.pfm", image)
        return (Path(tmp) / "d.pfm").read_bytes()


PFM = _pfm_bytes()


def _pfm_is_usable(image) -> None:
    assert image.dtype == np.float32 and image.ndim in (2, 3) and image.size > 0


@given(data=st.one_of(byte_mutation(PFM), number_mutation(PFM, limit=20)))
def test_damaged_pfm_gives_an_image_or_a_clear_error(data):
    tmp, path = _case({"d.pfm": data})
    with tmp:
        check_reader(read_pfm, path, check_result=_pfm_is_usable)


def _image_bytes(ext: str, image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(ext, image)
    assert ok
    return buf.tobytes()


IMAGES = {"grey.png": _image_bytes(".png", np.random.default_rng(3).integers(0, 255, (24, 32), dtype=np.uint8)),
          "deep.png": _image_bytes(".png", np.random.default_rng(4).integers(0, 65535, (24, 32), dtype=np.uint16)),
          "colour.png": _image_bytes(".png", np.random.default_rng(5).integers(0, 255, (24, 32, 3), dtype=np.uint8)),
          "photo.jpg": _image_bytes(".jpg", np.random.default_rng(6).integers(0, 255, (24, 32, 3), dtype=np.uint8)),
          "frame.tiff": _image_bytes(".tiff", np.random.default_rng(7).integers(0, 255, (24, 32), dtype=np.uint8))}


def _image_is_usable(image) -> None:
    assert image.dtype in (np.uint8, np.uint16) and image.ndim in (2, 3) and min(image.shape[:2]) > 0
    assert image.ndim == 2 or image.shape[2] == 3


@pytest.mark.parametrize("name", list(IMAGES))
@given(data=st.data())
def test_damaged_images_give_an_image_or_a_clear_error(name, data):
    damaged = data.draw(byte_mutation(IMAGES[name]))
    tmp, path = _case({name: damaged})
    with tmp:
        check_reader(read_image, path, check_result=_image_is_usable)


def test_a_png_declaring_more_pixels_than_it_can_hold_is_refused(tmp_path):
    """A decompression bomb: the header says 100000 x 100000; OpenCV would allocate 10 GB to decode it."""
    import struct
    import zlib
    data = bytearray(IMAGES["grey.png"])
    data[16:24] = struct.pack(">II", 100_000, 100_000)
    data[29:33] = struct.pack(">I", zlib.crc32(bytes(data[12:29])))      # the IHDR checksum made to match
    (tmp_path / "bomb.png").write_bytes(bytes(data))
    error = check_reader(read_image, tmp_path / "bomb.png")
    assert isinstance(error, ScannerError) and "declares" in str(error)


def test_what_is_not_an_image_is_named(tmp_path):
    for name, data in [("empty.png", b""), ("text.png", b"hello"), ("mesh.png", MESHES[".ply"]["m.ply"])]:
        (tmp_path / name).write_bytes(data)
        assert isinstance(check_reader(read_image, tmp_path / name), ScannerError)
    assert isinstance(check_reader(read_image, tmp_path / "missing.png"), ScannerError)
    assert isinstance(check_reader(read_image, tmp_path), ScannerError, ), "a folder is not an image"


def _conf_bytes() -> bytes:
    poses = {f"scan_{i}.ply": np.eye(4) for i in range(3)}
    with tempfile.TemporaryDirectory() as tmp:
        write_conf(Path(tmp) / "s.conf", poses)
        return b"camera 0 0 1 0 0 0 1\n" + (Path(tmp) / "s.conf").read_bytes()


CONF = _conf_bytes()


def _conf_is_usable(poses) -> None:
    for pose in poses.values():
        assert np.isfinite(pose).all() and np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-6)


@given(data=text_mutation(CONF))
def test_damaged_stanford_conf_gives_poses_or_a_clear_error(data):
    tmp, path = _case({"s.conf": data})
    with tmp:
        check_reader(read_conf, path, check_result=_conf_is_usable)


def test_elements_of_no_entries_are_read(tmp_path):
    """A point cloud written with an empty face element (as the stereo command writes one) is not truncated."""
    from scanner.io.ply import write_ply
    v = np.random.default_rng(8).uniform(-0.05, 0.05, (10, 3))
    write_ply(tmp_path / "points.ply", v, np.zeros((0, 3), np.int64))
    mesh = read_mesh(tmp_path / "points.ply")
    assert len(mesh.vertices) == 10 and len(mesh.triangles) == 0
