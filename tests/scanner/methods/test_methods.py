"""Scan methods as plug-ins: the registry, option parsing, and the Gray-code method's stations."""

import numpy as np
import pytest

from calibration.camera_model import CameraModel
from calibration.errors import ScannerError
from scanner.decoding.graycode import gray_code_sequence
from scanner.geometry.range_scan import RangeScan
from scanner.methods import METHODS, ScanMethod, ScanPlan, get_method, method_names
from scanner.methods.base import parse_options
from scanner.methods.gray import GrayCodeMethod, GrayOptions, _merge
from scanner.sessions.capture import FaultPolicy


def test_registry_finds_gray_and_names_valid_methods_for_unknown():
    assert "gray" in METHODS and "gray" in method_names()
    m = get_method("gray")
    assert isinstance(m, GrayCodeMethod) and isinstance(m, ScanMethod)
    with pytest.raises(ScannerError, match="unknown scan method 'nope'.*gray"):
        get_method("nope")


def test_options_from_strings_are_typed_and_unknown_ones_named():
    m = get_method("gray", {"subpixel": "false", "min_modulation": "20", "rows": "yes"})
    assert m.options == GrayOptions(subpixel=False, min_modulation=20.0, rows=True)
    assert m.options_dict(capture_only=True) == {"rows": True}
    with pytest.raises(ScannerError, match="unknown option.*colour.*valid options: .*subpixel"):
        get_method("gray", {"colour": "1"})
    with pytest.raises(ScannerError, match="subpixel='maybe'.*not a valid bool"):
        get_method("gray", {"subpixel": "maybe"})
    policy = parse_options(FaultPolicy, {"retries": "4", "settle_frames": "none", "on_fault": "stop"}, what="x")
    assert policy == FaultPolicy(retries=4, settle_frames=None, on_fault="stop")
    with pytest.raises(ScannerError, match="on_fault"):
        parse_options(FaultPolicy, {"on_fault": "panic"}, what="[faults]")


def test_gray_stations_hold_every_pattern_at_each_exposure():
    method = get_method("gray")
    seq = gray_code_sequence(64, 48)
    plan = ScanPlan.evenly(4)
    stations = method.stations(plan, projector_size=(64, 48))
    assert [s.angle_deg for s in stations] == [0.0, 90.0, 180.0, 270.0]
    assert [f.pattern for f in stations[0].frames] == [s.name for s in seq.specs]
    assert all(f.exposure_s is None and f.lasers == () for f in stations[0].frames)
    for i, spec in enumerate(seq.specs):
        assert np.array_equal(method.pattern_image(spec.name, (64, 48)), seq.image(i))
    hdr = method.stations(ScanPlan.evenly(3, exposures_s=(0.01, 0.04)), projector_size=(64, 48))
    assert len(hdr[0].frames) == 2 * len(seq)
    assert {f.exposure_s for f in hdr[0].frames} == {0.01, 0.04}
    assert len({f.name for f in hdr[0].frames}) == 2 * len(seq)
    no_rows = get_method("gray", {"rows": "false"}).stations(plan, projector_size=(64, 48))
    assert len(no_rows[0].frames) < len(stations[0].frames)
    with pytest.raises(ScannerError, match="needs a projector"):
        method.stations(plan, projector_size=None)


def test_hdr_merge_keeps_the_most_confident_pixel():
    cam = CameraModel.from_fov(4, 3, hfov_deg=40.0)
    rng = np.random.default_rng(0)

    def scan(z, conf, valid):
        pts = np.dstack([np.zeros((3, 4)), np.zeros((3, 4)), np.full((3, 4), z)]).astype(np.float32)
        normals = np.zeros((3, 4, 3), np.float32)
        return RangeScan(pts, valid, conf.astype(np.float32), normals, cam)

    va, vb = rng.random((3, 4)) > 0.3, rng.random((3, 4)) > 0.3
    ca, cb = rng.random((3, 4)), rng.random((3, 4))
    merged = _merge([scan(1.0, ca, va), scan(2.0, cb, vb)])
    pick_b = vb & (~va | (cb > ca))
    assert np.array_equal(merged.valid, va | vb)
    assert np.array_equal(merged.points[..., 2][merged.valid], np.where(pick_b, 2.0, 1.0)[merged.valid])


@pytest.mark.parametrize("name, frames", [("gray", 42), ("phase", 50), ("colour", 1), ("laser", 3)])
def test_frames_per_stop_are_those_of_the_readmes_methods_table(name, frames):
    # 42 (Gray code with inverses, columns and rows, white and black), 50 (8-step phase shifting and its
    # complementary Gray code), 1 (one-shot colour stripes), 3 (two line lasers and the laser-off frame).
    stops = 180 if name == "laser" else 16
    size = None if name == "laser" else (1024, 768)
    stations = get_method(name).stations(ScanPlan.evenly(stops), projector_size=size)
    assert len(stations) == stops and {len(s.frames) for s in stations} == {frames}
