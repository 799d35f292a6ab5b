"""The compiled per-view kernels give today's results: the numpy/OpenCV code they replaced
(``tests/scanner/reference_kernels``) run on the same simulated views, compared bit for bit.

The specification allowed 1e-6 of a pixel or a millimetre; float32 coordinates of a 1024-pixel
projector and points 0.75 m away have a resolution coarser than that (6e-5 px, 6e-5 mm), so
"within 1e-6" is "identical" here, and identical is what is asserted (NaN where NaN).
"""

from __future__ import annotations

import numpy as np
import pytest

from drivers.registry import open_rig
from scanner.decoding.graycode import GrayDecodeOptions, decode_gray_code, gray_code_sequence
from scanner.decoding.phase_decode import decode_phase_shift
from scanner.decoding.phase_shift import phase_shift_sequence
from scanner.decoding.stripe_subpixel import refine_stripes
from scanner.fusion.tsdf import TsdfVolume
from scanner.geometry.grid_normals import grid_normals
from scanner.geometry.triangulation import triangulate
from scanner.geometry.turntable_pose import turntable_from_camera
from scanner.geometry.working_volume import WorkingVolume
from tests.scanner.reference_kernels import graycode as ref_gray
from tests.scanner.reference_kernels import grid_normals as ref_normals
from tests.scanner.reference_kernels import stripe_subpixel as ref_subpixel
from tests.scanner.reference_kernels import triangulation as ref_triangulation
from tests.scanner.reference_kernels import tsdf as ref_tsdf
from tests.scanner.reference_kernels import working_volume as ref_volume

WIDTH = 320
ANGLES = (0.0, 120.0, 240.0)


def _capture(rig, seq):
    out = []
    for image in seq.images():
        rig.projector.show(image)
        out.append(rig.camera.capture().image)
    return np.stack(out)


@pytest.fixture(scope="module")
def views():
    """Gray-code and phase-shift frames of three turntable stations of the simulated rig."""
    rig = open_rig("sim", camera_width=WIDTH, seed=5)
    with rig:
        rig.turntable.set_motor(True)
        w, h = rig.projector.resolution
        gray, phase = gray_code_sequence(w, h), phase_shift_sequence(w, h)
        out = []
        for angle in ANGLES:
            rig.turntable.rotate_to(angle)
            out.append((rig.turntable.position_deg, _capture(rig, gray), _capture(rig, phase)))
        return rig.calibration, gray, phase, out


def equal(a, b):
    if not isinstance(a, np.ndarray):           # e.g. a decoding's stripe width
        return a == b
    return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")


def assert_same_decoding(a, b):
    for name in vars(a):
        assert equal(getattr(a, name), getattr(b, name)), name


@pytest.mark.parametrize("options", [GrayDecodeOptions(),
                                     GrayDecodeOptions(saturation_level=250, min_neighbour_modulation_fraction=0.5)])
def test_gray_decoding_is_today_s(views, options):
    _, seq, _, stations = views
    for _, frames, _ in stations:
        assert_same_decoding(decode_gray_code(frames, seq, options=options),
                             ref_gray.decode_gray_code(frames, seq, options=options))
    # 16-bit and float32 frames, XOR codes, a list of frames and frames picked out of a longer capture.
    frames = stations[0][1]
    f16 = frames.astype(np.uint16) * 16
    assert_same_decoding(decode_gray_code(f16, seq), ref_gray.decode_gray_code(f16, seq))
    f32 = frames.astype(np.float32) * 0.9
    assert_same_decoding(decode_gray_code(list(f32), seq), ref_gray.decode_gray_code(list(f32), seq))
    xor = gray_code_sequence(seq.width, seq.height, xor_base_bit=3)
    assert_same_decoding(decode_gray_code(frames, xor), ref_gray.decode_gray_code(frames, xor))
    padded = np.concatenate([frames[:3], frames])
    assert_same_decoding(decode_gray_code(padded, seq, frame_indices=list(range(3, len(padded)))),
                         ref_gray.decode_gray_code(frames, seq))


def test_subpixel_edges_are_today_s(views):
    _, seq, _, stations = views
    for _, frames, _ in stations:
        dec = decode_gray_code(frames, seq)
        for axis, coord, valid in (("col", dec.column, dec.column_valid), ("row", dec.row, dec.row_valid)):
            ref = ref_subpixel.refine_stripes(coord, valid, frames, seq, axis=axis)
            for new in (refine_stripes(coord, valid, frames, seq, axis=axis),
                        refine_stripes(coord, valid, list(frames), seq, axis=axis)):
                assert equal(new[0], ref[0]) and equal(new[1], ref[1]), axis
                assert new[1].sum() > (100 if axis == "col" else 0)     # edges found and interpolated


def _coordinates(calibration, gray, phase, frames_g, frames_p):
    dec = decode_gray_code(frames_g, gray)
    px, _ = refine_stripes(dec.column, dec.column_valid, frames_g, gray, axis="col")
    py, _ = refine_stripes(dec.row, dec.row_valid, frames_g, gray, axis="row")
    conf = np.where(dec.row_valid, np.minimum(dec.column_margin, dec.row_margin), dec.column_margin)
    ph = decode_phase_shift(frames_p, phase)
    return [(px, py, conf), (px, np.full_like(py, np.nan), None), (ph.column, ph.row, ph.column_confidence)]


def assert_same_scan(a, b):
    for name in ("points", "valid", "confidence", "normals"):
        assert equal(getattr(a, name), getattr(b, name)), name


def test_triangulation_normals_and_crop_are_today_s(views):
    cal, gray, phase, stations = views
    volume = WorkingVolume(radius_m=0.12, height_m=0.26)
    for angle, frames_g, frames_p in stations:
        for px, py, conf in _coordinates(cal, gray, phase, frames_g, frames_p):
            args = (cal.camera, cal.projector, cal.camera_from_projector, px, py)
            new = triangulate(*args, confidence=conf)
            ref = ref_triangulation.triangulate(*args, confidence=conf)
            assert_same_scan(new, ref)
            assert new.count > 0.2 * np.isfinite(px).sum()
            posed = new.with_pose(turntable_from_camera(cal.camera_from_base, angle))
            assert_same_scan(volume.crop(posed), ref_volume.crop(volume, posed))
    # Normals of any grid: noise, gaps, NaN and infinite points where invalid.
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(60, 80, 3)).astype(np.float32) * 0.01 + np.float32([0, 0, 0.5])
    valid = rng.random((60, 80)) > 0.2
    pts[~valid] = np.nan
    pts[0, 0] = np.inf
    with np.errstate(all="ignore"):
        ref = ref_normals.grid_normals(pts, valid)
    for a, b in zip(grid_normals(pts, valid), ref):
        assert equal(a, b)


def test_tsdf_integration_is_today_s(views):
    cal, gray, phase, stations = views
    new, ref = TsdfVolume(voxel_m=0.002), ref_tsdf.TsdfVolume(voxel_m=0.002)
    volume = WorkingVolume(radius_m=0.12, height_m=0.26)
    weights = None
    for angle, frames_g, frames_p in stations:
        px, py, conf = _coordinates(cal, gray, phase, frames_g, frames_p)[0]
        scan = volume.crop(triangulate(cal.camera, cal.projector, cal.camera_from_projector, px, py,
                                       confidence=conf).with_pose(turntable_from_camera(cal.camera_from_base,
                                                                                        angle)))
        assert new.integrate(scan) == ref.integrate(scan) > 0
        # Per-pixel weights replace the confidence (the reference: a scan carrying them as its confidence).
        weights = np.where(scan.valid, 0.5 + 0.5 * np.linspace(0, 1, scan.valid.size).reshape(scan.valid.shape), 0)
        weighted = type(scan)(scan.points, scan.valid, weights.astype(np.float32), scan.normals, scan.camera,
                              scan.turntable_from_camera)
        assert new.integrate(scan, weights.astype(np.float32)) == ref.integrate(weighted)
    for name in ("tsdf", "weight"):
        a, b = (_by_block(v, name) for v in (new, ref))
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]), name
    va, fa = new.extract_mesh(weight_threshold=0.01)
    vb, fb = ref.extract_mesh(weight_threshold=0.01)
    assert len(fa) > 100 and len(fa) == len(fb)
    assert np.array_equal(np.unique(va, axis=0), np.unique(vb, axis=0))


def test_tsdf_depth_window_edges_are_today_s(views):
    """The depth window (the usable pixels' bounding box) at the image's far edges, NaN and negative
    weights, and nothing usable: the reference's volume."""
    cal, gray, phase, stations = views
    angle, frames_g, frames_p = stations[0]
    px, py, conf = _coordinates(cal, gray, phase, frames_g, frames_p)[0]
    scan = triangulate(cal.camera, cal.projector, cal.camera_from_projector, px, py, confidence=conf).with_pose(
        turntable_from_camera(cal.camera_from_base, angle))
    rows, cols = np.nonzero(scan.valid)
    # A wall 0.5 m in front of the camera seen only by the last row and column (the window's far edges).
    rays = cal.camera.pixel_rays()
    wall = (rays * (0.5 / rays[..., 2:3])).astype(np.float32)
    edge = np.zeros_like(scan.valid)
    edge[-1, :] = edge[:, -1] = True
    points = np.where(edge[..., None], wall, np.nan).astype(np.float32)
    conf_edge = np.where(edge, 0.7, 0).astype(np.float32)
    weights = np.where(scan.valid, scan.confidence, 0).astype(np.float32)
    weights[rows[::7], cols[::7]] = np.nan
    weights[rows[3::7], cols[3::7]] = -1.0
    cases = [type(scan)(points, edge, conf_edge, scan.normals, scan.camera, scan.turntable_from_camera),
             type(scan)(scan.points, scan.valid, weights, scan.normals, scan.camera, scan.turntable_from_camera),
             type(scan)(scan.points, np.zeros_like(scan.valid), scan.confidence, scan.normals, scan.camera,
                        scan.turntable_from_camera)]
    for case, some in zip(cases, (True, True, False)):
        new, ref = TsdfVolume(voxel_m=0.002), ref_tsdf.TsdfVolume(voxel_m=0.002)
        with np.errstate(invalid="ignore"):
            count = ref.integrate(case)     # (the reference compares NaN weights)
        assert new.integrate(case) == count and (count > 0) == some
        if some:
            for name in ("tsdf", "weight"):
                a, b = (_by_block(v, name) for v in (new, ref))
                assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]), name


def _by_block(volume, name):
    """(block keys, that attribute per block) in key order: storage order may differ."""
    hm = volume._vbg.hashmap()
    buf = hm.active_buf_indices().numpy().astype(np.int64)
    keys = hm.key_tensor().numpy()[buf]
    order = np.lexsort(keys.T[::-1])
    values = volume._vbg.attribute(name).numpy().reshape(-1, 512)
    return keys[order], values[buf[order]]


def test_the_projection_kernel_is_the_camera_model_s(views):
    """float32 and float64 points project as CameraModel.project projects them, with rational and
    thin-prism-free models too (k4-k6)."""
    from scanner.geometry.projection import project_point, projection_constants

    cal = views[0]
    rng = np.random.default_rng(1)
    model = cal.projector
    rational = type(model)(model.width, model.height, model.K, np.r_[model.dist[:5], 0.01, -0.002, 0.0005])
    for cam in (model, rational):
        for dtype in (np.float32, np.float64):
            pts = (rng.normal(size=(500, 3)) * [0.1, 0.1, 0.05] + [0, 0, 0.7]).astype(dtype)
            pts[:5, 2] = -0.1                               # behind the device: NaN
            want, _ = cam.project(pts)
            c = projection_constants(cam, dtype)
            got = np.array([project_point(c, *p) for p in pts], dtype)
            assert np.array_equal(got, want, equal_nan=True), (dtype, cam.dist)
