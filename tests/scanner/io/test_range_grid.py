"""Range-grid PLYs and Stanford .conf files: against files written by another tool (plyfile) and the real scans."""

from __future__ import annotations

import numpy as np
import pytest

from calibration import frames
from calibration.errors import ScannerError
from scanner.io.ply_elements import read_ply_elements
from scanner.io.range_grid import read_range_grid
from scanner.io.stanford_conf import read_conf, write_conf
from tests.paths import SHARED_DATA
from tests.scanner.io.plyfile_grids import write_range_grid

plyfile = pytest.importorskip("plyfile")
DRAGON = SHARED_DATA / "range_scans" / "dragon_stand"


def _grid(rows=7, cols=9, seed=0):
    rng = np.random.default_rng(seed)
    valid = rng.random((rows, cols)) > 0.3
    yy, xx = np.mgrid[0:rows, 0:cols]
    pts = np.stack([xx * 0.001, yy * 0.0015, 0.05 + 0.001 * np.sin(xx + yy)], -1)
    return pts, valid


def _write_with_plyfile(path, pts, valid, *, text: bool, byte_order: str = "="):
    conf = 0.5 + 0.01 * np.arange(int(valid.sum())) % 0.5
    return write_range_grid(path, pts, valid, text=text, byte_order=byte_order, confidence=conf,
                            obj_info=("is_cyberware_data 1",))


@pytest.mark.parametrize("text,order", [(True, "="), (False, "<"), (False, ">")])
def test_range_grid_written_by_plyfile(tmp_path, text, order):
    pts, valid = _grid()
    path = tmp_path / "grid.ply"
    vertex = _write_with_plyfile(path, pts, valid, text=text, byte_order=order)
    g = read_range_grid(path)
    assert g.shape == valid.shape and (g.valid == valid).all()
    np.testing.assert_allclose(g.points[valid], pts[valid].astype(np.float32), atol=1e-7)
    assert np.isnan(g.points[~valid]).all()
    np.testing.assert_allclose(g.confidence[valid], vertex["confidence"], atol=1e-7)
    assert g.obj_info["is_cyberware_data"] == "1"


def test_unknown_header_lines_are_skipped(tmp_path):
    pts, valid = _grid(4, 5)
    path = tmp_path / "grid.ply"
    _write_with_plyfile(path, pts, valid, text=True)
    text = path.read_text().replace("element vertex", "bye\nbye\nbye\nelement vertex", 1)
    path.write_text(text)
    ply = read_ply_elements(path)
    assert ply.skipped_header_lines == ["bye", "bye", "bye"]
    assert (read_range_grid(path).valid == valid).all()


def test_bad_range_grid_is_a_clear_error(tmp_path):
    pts, valid = _grid(4, 5)
    path = tmp_path / "grid.ply"
    _write_with_plyfile(path, pts, valid, text=True)
    path.write_text(path.read_text().replace("num_cols 5", "num_cols 6"))
    with pytest.raises(ScannerError, match="num_cols"):
        read_range_grid(path)
    path.write_text("ply\nformat ascii 1.0\nelement vertex 3\n")
    with pytest.raises(ScannerError, match="end_header"):
        read_range_grid(path)


@pytest.mark.skipif(not DRAGON.exists(), reason="shared range scans not present")
def test_real_cyberware_scan_matches_open3d_points():
    o3d = pytest.importorskip("open3d")
    path = DRAGON / "dragonStandRight_0.ply"
    g = read_range_grid(path)
    assert g.shape == (262, 483) and g.count == 41841
    theirs = np.asarray(o3d.io.read_point_cloud(str(path)).points)
    # Vertices appear in grid order: the grid's points in row order are the file's vertices.
    np.testing.assert_allclose(g.points[g.valid], theirs, atol=1e-6)


@pytest.mark.skipif(not DRAGON.exists(), reason="shared range scans not present")
def test_stanford_conf_convention(tmp_path):
    conf = read_conf(DRAGON / "dragonStandRight.conf")
    assert len(conf) == 15
    rel = frames.invert(conf["dragonStandRight_0.ply"]) @ conf["dragonStandRight_24.ply"]
    assert 23 < frames.rotation_angle_deg(rel[:3, :3]) < 25
    write_conf(tmp_path / "x.conf", conf)
    again = read_conf(tmp_path / "x.conf")
    for k, v in conf.items():
        np.testing.assert_allclose(again[k], v, atol=1e-8)
