"""The stereo views on the simulated stereo rig, against its ground truth: structured-light stereo
matches what both cameras see lit without any projector calibration; active stereo gives points on
the true surface."""

import dataclasses

import cv2
import numpy as np
import open3d as o3d
import pytest

from calibration import frames
from calibration.rig_calibration import RigCalibration
from drivers.registry import open_rig
from scanner.decoding.graycode import gray_code_sequence
from scanner.geometry.working_volume import WorkingVolume
from scanner.methods.active_stereo import speckle_pattern
from scanner.methods.sl_stereo import SLStereoMethodOptions
from scanner.views.active_stereo import process_active_stereo_view
from scanner.views.sl_stereo import process_sl_stereo_view
from scanner.views.stereo_pair import stereo_geometry

WIDTH = 480
VOLUME = WorkingVolume(0.17, 0.27)


class NoProjectorCalibration(RigCalibration):
    """A rig calibration whose projector parts raise when read: proof that a method never uses them."""

    _HIDDEN = ("projector", "camera_from_projector", "projector_gamma", "projector_response")

    def __getattribute__(self, name):
        if name in NoProjectorCalibration._HIDDEN:
            raise AssertionError(f"the projector calibration was read ({name})")
        return super().__getattribute__(name)


def _without_projector(cal: RigCalibration) -> RigCalibration:
    values = {f.name: object.__getattribute__(cal, f.name) for f in dataclasses.fields(RigCalibration)}
    values.update(projector=None, projector_gamma=None, projector_response=None)
    return NoProjectorCalibration(**values)


def _truth_in_rectified_left(gt, cal, geometry):
    """Per rectified left pixel: the true disparity, and whether its point is lit and seen by both cameras
    (object only, away from depth discontinuities)."""
    rect = geometry.matched
    mx, my = geometry.rectification.left_maps
    if geometry.scale != 1.0:
        size = geometry.matched.size
        mx, my = (cv2.resize(m, size, interpolation=cv2.INTER_LINEAR) for m in (mx, my))
    pts = gt.points_camera()
    _, lit = gt.projector_coordinates()
    p = np.stack([cv2.remap(pts[..., k].astype(np.float32), mx, my, cv2.INTER_NEAREST, borderValue=np.nan)
                  for k in range(3)], axis=-1)
    lit = cv2.remap(lit.astype(np.uint8), mx, my, cv2.INTER_NEAREST) > 0
    obj = cv2.remap(gt.object_mask().astype(np.uint8), mx, my, cv2.INTER_NEAREST) > 0
    x = p @ np.asarray(rect.R1).T
    with np.errstate(invalid="ignore", divide="ignore"):
        xl = rect.P1[0, 0] * x[..., 0] / x[..., 2] + rect.P1[0, 2]
        xr = (rect.P2[0, 0] * x[..., 0] + rect.P2[0, 3]) / x[..., 2] + rect.P2[0, 2]
    truth = xl - xr
    flat = p.reshape(-1, 3)
    known = np.isfinite(flat[:, 0])
    in_right = frames.apply(cal.stereo.right_from_camera, np.where(known[:, None], flat, 0.0))
    uv, _ = cal.stereo.right.project(in_right)
    col, row = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
    right_pts = gt.for_camera("right").points_camera()
    inside = known & (col >= 0) & (col < right_pts.shape[1]) & (row >= 0) & (row < right_pts.shape[0])
    seen = np.zeros(len(flat), bool)
    seen[inside] = np.linalg.norm(right_pts[row[inside], col[inside]] - in_right[inside], axis=1) < 2e-3
    z = x[..., 2]
    jump = np.zeros(z.shape, bool)
    with np.errstate(invalid="ignore"):
        jump[:, 1:] |= np.abs(np.diff(z, axis=1)) > 0.01 * z[:, 1:]
        jump[1:, :] |= np.abs(np.diff(z, axis=0)) > 0.01 * z[1:, :]
    jump = cv2.dilate(jump.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    both = lit & obj & seen.reshape(lit.shape) & np.isfinite(truth) & ~jump
    return truth, both


@pytest.fixture(scope="module")
def gray_view():
    rig = open_rig("sim", stereo=True, camera_width=WIDTH)
    seq = gray_code_sequence(*rig.projector.resolution)
    with rig:
        lefts, rights = [], []
        for i in range(len(seq.specs)):
            rig.projector.show(seq.image(i))
            lefts.append(rig.camera.capture().image)
            rights.append(rig.cameras["right"].capture().image)
        cal = rig.ground_truth.calibration()
        geometry = stereo_geometry(cal, scale=SLStereoMethodOptions().scale)
        truth, both = _truth_in_rectified_left(rig.ground_truth, cal, geometry)
    return np.stack(lefts), np.stack(rights), seq, cal, truth, both


def test_sl_stereo_matches_the_pixels_lit_in_both_views_without_projector_calibration(gray_view):
    lefts, rights, seq, cal, truth, both = gray_view
    products = process_sl_stereo_view(lefts, rights, seq, _without_projector(cal), 0.0, volume=VOLUME,
                                      options=SLStereoMethodOptions().view_options())
    d = products.disparity.disparity
    matched = both & np.isfinite(d)
    share = matched[both].mean()
    wrong = np.mean(np.abs(d - truth)[matched] > 1.0)
    # The Done-when: at least 95% matched, at most 1% wrong by more than a pixel. Measured with a 480 px
    # camera (codes matched on the 720x576 rectified grid): 96.5% of the 11,642 object pixels lit in both
    # views and away from depth edges matched, none wrong; the misses are the vase's flank that the
    # right camera sees at grazing angles.
    assert share >= 0.95, share
    assert wrong <= 0.01, wrong
    assert products.scan.count > 0.8 * matched.sum()


@pytest.mark.slow
def test_active_stereo_points_lie_on_the_true_surface():
    rig = open_rig("sim", stereo=True, camera_width=640)
    with rig:
        rig.projector.show(speckle_pattern(*rig.projector.resolution, 3.0, 7))
        left, right = rig.camera.capture().image, rig.cameras["right"].capture().image
        cal = rig.ground_truth.calibration()
        v, f = rig.ground_truth.object_mesh()
    products = process_active_stereo_view(left, right, _without_projector(cal), 0.0, volume=VOLUME)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(f.astype(np.uint32)))
    pts, _, _ = products.scan.world_points()
    dist = scene.compute_distance(o3d.core.Tensor(pts.astype(np.float32))).numpy()
    # Measured (640 px camera, matched at half scale): median 0.23 mm, 90% within 0.7 mm; 64k points.
    # Measured (640 px camera, matched at 0.75 of the 0.67x rectification): 6177 points, median 0.70 mm,
    # 90% within 2.8 mm of the true surface (one view, no fusion).
    assert products.scan.count > 3_000
    assert np.median(dist) < 1.4e-3 and np.percentile(dist, 90) < 5.6e-3
