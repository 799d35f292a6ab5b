"""The calibration board prop: corners where the truth projects them, frame convention, occlusion, shadows."""

from __future__ import annotations

import numpy as np
import open3d as o3d

from calibration import frames
from calibration.boards import parse_board
from tests.sim.helpers import BLACK, WHITE, capture

PPM = 4000.0      # texture pixels per metre (0.25 mm)


def _facing_pose(cfg, *, centre, size_m, tilt_rad=0.3):
    """rig_from_board: the print facing the camera (board +z along the view), tilted a little, centred."""
    rig_from_cam = cfg.rig_from_camera()
    r = rig_from_cam[:3, :3] @ frames.rotation_about_axis([1.0, 0.3, 0.0], tilt_rad)
    return frames.make_transform(r, np.asarray(centre) - r @ np.array([size_m[0] / 2, size_m[1] / 2, 0.0]))


def _checker(rows=6, cols=8, square_px=40):
    r, c = np.mgrid[0 : rows * square_px, 0 : cols * square_px] // square_px
    return np.where((r + c) % 2 == 0, 0, 255).astype(np.uint8)


def test_checkerboard_corners_are_where_the_true_calibration_projects_them(make_rig):
    board = parse_board("checkerboard:9x6:0.02")
    rig = make_rig(camera_width=640)
    world, gt = rig.ground_truth._world, rig.ground_truth
    cfg = world.config
    world.set_board(board.texture(pixels_per_m=PPM, margin_m=0.01), pixels_per_m=PPM, margin_m=0.01,
                    pose=_facing_pose(cfg, centre=cfg.target() + [0, -0.1, 0], size_m=(0.2, 0.14)), frame="rig")
    with rig:
        img = capture(rig, WHITE).image
        cal = gt.calibration()
        camera_from_board = gt.camera_from_board()
    det = board.detect(img)
    assert det is not None and len(det) == 54
    uv, _ = cal.camera.project(frames.apply(camera_from_board, board.corner_points()[det.ids]))
    err = np.linalg.norm(uv - det.image_points, axis=1)
    assert err.max() < 0.1 and err.mean() < 0.06, err


def test_board_frame_convention_and_exact_depth(make_rig):
    """Texture pixel (i, j) lands at board point ((j+.5)/ppm - margin, (i+.5)/ppm - margin, 0), print faces -z."""
    rig = make_rig()
    world, gt = rig.ground_truth._world, rig.ground_truth
    cfg = world.config
    tex = np.zeros((560, 800), np.uint8)
    margin = 0.01
    tex[40:120, 40:200] = 255          # a bright bar near the top-left only (asymmetric in x and y)
    pose = _facing_pose(cfg, centre=cfg.target() + [0, -0.1, 0], size_m=(0.2 - 2 * margin, 0.14 - 2 * margin))
    world.set_board(tex, pixels_per_m=PPM, margin_m=margin, pose=pose, frame="rig")
    with rig:
        img = capture(rig, WHITE).image.astype(float)
        cam_from_board = gt.camera_from_board()
        mask = gt.board_mask()
        pts = gt.points_camera()[mask]
    # The depth map is the board plane z = 0 (printed face) exactly, but at the thin visible edge.
    in_board = frames.apply(frames.invert(cam_from_board), pts)
    assert (np.abs(in_board[:, 2]) < 1e-9).mean() > 0.97
    assert (in_board[:, 2] > -1e-9).all() and (in_board[:, 2] < world.board.thickness_m + 1e-9).all()
    # The print faces the camera: board +z points away from the camera.
    assert cam_from_board[2, 2] > 0.5
    # The bright bar: texture centre (i=80, j=120) -> board point; its mirror positions stay dark.
    def pixel(i, j):
        p = np.array([(j + 0.5) / PPM - margin, (i + 0.5) / PPM - margin, 0.0])
        uv, _ = gt.calibration().camera.project(frames.apply(cam_from_board, p[None]))
        return img[round(uv[0, 1]), round(uv[0, 0])]
    bright, mirror_x, mirror_y = pixel(80, 120), pixel(80, 800 - 120), pixel(560 - 80, 120)
    assert bright > 150 and mirror_x < 60 and mirror_y < 60


def test_board_occludes_the_object_and_shadows_the_platform(make_rig):
    rig = make_rig()
    world, gt = rig.ground_truth._world, rig.ground_truth
    cfg = world.config
    with rig:
        capture(rig, WHITE)
        mask_before = gt.object_mask()
        lit_before = gt.projector_coordinates()[1]
        world.set_board(_checker(), pixels_per_m=2000.0, margin_m=0.0,
                        pose=_facing_pose(cfg, centre=cfg.target() + [0.02, -0.12, -0.02], size_m=(0.16, 0.12)),
                        frame="rig")
        capture(rig, WHITE)
        board = gt.board_mask()
        mask_after = gt.object_mask()
        _, lit = gt.projector_coordinates()
        pts = gt.points_camera()
        cam_from_board = gt.camera_from_board()
    hidden = mask_before & board
    assert hidden.sum() > 500 and not (mask_after & board).any(), "the board hides the vase behind it"
    assert (mask_after == (mask_before & ~board)).all()
    # Shadow: recompute independently which visible non-board points see the projector through the board.
    prop = world.board
    centre = cfg.camera_from_projector()[:3, 3]
    sel = np.isfinite(pts[..., 0]) & ~board
    p = pts[sel]
    b_from_c = frames.invert(cam_from_board)
    o, e = frames.apply(b_from_c, p), frames.apply(b_from_c, np.broadcast_to(centre, p.shape))
    s = o[:, 2] / (o[:, 2] - e[:, 2])                       # where the segment crosses the print plane
    q = o + s[:, None] * (e - o)
    through = (s > 0) & (s < 1) & (q[:, 0] > prop.box_min[0]) & (q[:, 0] < prop.box_max[0]) \
        & (q[:, 1] > prop.box_min[1]) & (q[:, 1] < prop.box_max[1])
    assert through.sum() > 200
    assert not lit[sel][through].any(), "points behind the board (seen from the projector) are in its shadow"
    was_lit = lit_before[sel]
    assert lit[sel][~through & was_lit].mean() > 0.995, "and nothing else lost its light"


def test_object_shadows_a_board_behind_it(make_rig):
    rig = make_rig()
    world, gt = rig.ground_truth._world, rig.ground_truth
    cfg = world.config
    # A board standing behind the vase (seen from camera and projector), in the turntable frame.
    pose = _facing_pose(cfg, centre=cfg.target() + [0.0, 0.12, 0.0], size_m=(0.3, 0.24), tilt_rad=0.0)
    world.set_board(np.full((240, 300), 255, np.uint8), pixels_per_m=1000.0, margin_m=0.0, pose=pose,
                    frame="turntable")
    with rig:
        capture(rig, WHITE)
        board = gt.board_mask()
        _, lit = gt.projector_coordinates()
        pts = gt.points_camera()[board & np.isfinite(gt.points_camera()[..., 0])]
        lit_b = lit[board]
        cam_from_tt = gt.camera_from_turntable()
    assert board.sum() > 2000
    v, f = gt.object_mesh()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(f.astype(np.uint32)))
    tt_from_cam = frames.invert(cam_from_tt)
    p_tt = frames.apply(tt_from_cam, pts)
    c_tt = frames.apply(tt_from_cam, cfg.camera_from_projector()[:3, 3][None])[0]
    d = c_tt - p_tt
    rays = np.hstack([p_tt, d / np.linalg.norm(d, axis=1)[:, None]]).astype(np.float32)
    blocked = scene.test_occlusions(o3d.core.Tensor(rays), tnear=1e-4).numpy().astype(bool)
    assert blocked.sum() > 200, "the vase casts a shadow on the board"
    assert (lit_b == ~blocked).mean() > 0.995


def test_projector_coordinates_on_the_board_decode_a_stripe(make_rig):
    rig = make_rig()
    world, gt = rig.ground_truth._world, rig.ground_truth
    cfg = world.config
    world.set_board(np.full((240, 320), 255, np.uint8), pixels_per_m=2000.0, margin_m=0.0,
                    pose=_facing_pose(cfg, centre=cfg.target() + [0, -0.1, 0], size_m=(0.16, 0.12)), frame="rig")
    half = BLACK.copy()
    half[:, :512] = 255
    with rig:
        img = capture(rig, half).image
        board = gt.board_mask()
        xy, lit = gt.projector_coordinates()
        pts = gt.points_camera()
        in_board = frames.apply(frames.invert(gt.camera_from_board()), pts[board & lit])
        via_helper = gt.project_board_points(in_board, device="projector")
    sel = board & lit
    # The truth: board points projected into the projector independently.
    proj = cfg.projector_model()
    uv, _ = proj.project(frames.apply(frames.invert(cfg.camera_from_projector()), pts[sel]))
    np.testing.assert_allclose(xy[sel], uv, atol=1e-6)
    np.testing.assert_allclose(via_helper, uv, atol=1e-6)
    left, right = sel & (xy[..., 0] < 505), sel & (xy[..., 0] > 519)
    assert left.sum() > 300 and right.sum() > 300
    assert img[left].min() > img[right].max()


def test_board_changes_invalidate_the_geometry_and_turntable_boards_rotate(make_rig):
    rig = make_rig()
    world, gt = rig.ground_truth._world, rig.ground_truth
    with rig:
        rig.turntable.set_motor(True)
        depth0 = gt.depth_map()
        # Lying face up on the platform: board z (into the board) points down, print 3 mm above the platform.
        pose = frames.make_transform(frames.rotation_about_axis([1, 0, 0], np.pi), [-0.08, 0.06, 0.003])
        world.set_board(_checker(), pixels_per_m=2000.0, margin_m=0.0, pose=pose, frame="turntable")
        depth1 = gt.depth_map()
        assert gt.board_mask().sum() > 1000
        world.clear_board()
        depth2 = gt.depth_map()
        assert not gt.board_mask().any()
        world.set_board(_checker(), pixels_per_m=2000.0, margin_m=0.0, pose=pose, frame="turntable")
        np.testing.assert_allclose(gt.camera_from_board(), gt.camera_from_turntable() @ pose, atol=1e-12)
        seen0 = gt.board_mask().sum()
        rig.turntable.rotate_to(90.0)
        np.testing.assert_allclose(gt.camera_from_board(), gt.camera_from_turntable() @ pose, atol=1e-12)
        assert gt.board_pose()[1] == "turntable"
        assert abs(int(gt.board_mask().sum()) - int(seen0)) > 100, "the board turned with the platform"
    assert not np.array_equal(depth0, depth1)
    np.testing.assert_array_equal(depth0, depth2)
