"""A simulated operator for calibration sessions: moves the simulated board where a person would.

It implements the operator protocol of :mod:`scanner.rig_calibration.session`: hand-held poses in
front of the camera and projector (the board tilted 15..45 deg about varied axes, at varied
distances, its centre spread over the view, all seeded), the board standing on the platform
(leaning back a little, facing the camera) for the turntable-axis views, and lying flat on
the platform for the platform plane. Between the passes of a multi-pass scan it lays the object
down in another position (:meth:`SimBoardOperator.place_object`). Attach one to a simulated rig with :func:`attach_operator`
(the ``sim`` backend does it when it builds the rig).
"""

from __future__ import annotations

import numpy as np
import open3d as o3d

from calibration import frames
from calibration.boards import CharucoBoard, parse_board
from drivers.rig import Rig
from sim.world.scene import World

#: Texture resolution of the simulated print (texels per metre): ~0.25 mm texels.
PIXELS_PER_M = 4000.0
MARGIN_SQUARES = 1.0


class SimBoardOperator:
    """Moves the board of a simulated :class:`~sim.world.scene.World`.

    Parameters
    ----------
    world : World
    seed : int
        Seeds the hand-held poses.
    """

    def __init__(self, world: World, *, seed: int = 0) -> None:
        self._world = world
        self._seed = int(seed)
        self._board = None
        self._spec = None
        self._object_scene = None

    def describe(self) -> str:
        return "simulated operator (moves the simulated board)"

    def clear_platform(self) -> None:
        """Take the object off the platform (as a person would before calibrating).

        The world's scene is swapped for one holding only the platform, with a far-away
        sliver standing in for the object so that geometry ids keep their meaning;
        :meth:`remove_board` puts the object back.
        """
        w = self._world
        if self._object_scene is not None:
            return
        scene = o3d.t.geometry.RaycastingScene()
        far = np.array([[100.0, 100.0, -100.0], [100.001, 100.0, -100.0], [100.0, 100.001, -100.0]], np.float32)
        ids = [scene.add_triangles(o3d.core.Tensor(far), o3d.core.Tensor(np.array([[0, 1, 2]], np.uint32))),
               scene.add_triangles(o3d.core.Tensor(w.platform_vertices.astype(np.float32)),
                                   o3d.core.Tensor(w.platform_triangles.astype(np.uint32)))]
        if ids != [w.object_id, w.platform_id]:
            raise RuntimeError("the simulated scene's geometry ids changed; update the calibration operator")
        self._object_scene, w.scene = w.scene, scene
        w.scene_version += 1

    def print_board(self, spec: str) -> None:
        """Print the board ``spec`` describes, at the rig's ``board_print_scale`` (a printer is not exact)."""
        self._board = parse_board(spec)
        self._spec = spec
        self._texture = self._board.texture(pixels_per_m=PIXELS_PER_M,
                                            margin_m=MARGIN_SQUARES * self._board.square_m)

    def use_board(self, spec: str) -> None:
        """The board the session asks for (its spec string); clears the platform.

        A board of the same layout already printed is the one used (the spec then carries the
        user's measured square size, :meth:`measured_board`); another layout is printed first.
        """
        self.clear_platform()
        if self._board is None or _layout(parse_board(spec)) != _layout(self._board):
            self.print_board(spec)

    def measured_board(self) -> str:
        """The printed board's spec with its square as the user measures it, as ``--board`` takes it.

        The user measures the pattern's whole width (a rule or calipers) with an error of std
        ``board_measure_sigma_mm`` (seeded) and divides by the number of squares.
        """
        if self._board is None:
            raise RuntimeError("call print_board(spec) before measuring it")
        cfg = self._world.config
        width_m = self._board.pattern_size_m[0] * cfg.board_print_scale
        error_m = 1e-3 * cfg.board_measure_sigma_mm * float(np.random.default_rng([self._seed, 13]).standard_normal())
        square = (width_m + error_m) / self._board.squares[0]
        return _with_square(self._spec, square)

    def _set(self, pose: np.ndarray, frame: str) -> None:
        if self._board is None:
            raise RuntimeError("call use_board(spec) before placing the board")
        cfg = self._world.config
        scale = cfg.board_print_scale     # the printed board is the designed one scaled about its origin
        self._world.set_board(self._texture, pixels_per_m=PIXELS_PER_M / scale,
                              margin_m=MARGIN_SQUARES * self._board.square_m * scale, pose=pose, frame=frame,
                              bow_m=1e-3 * cfg.board_bow_mm)

    def hand_pose(self, pose_index: int) -> np.ndarray:
        """``rig_from_board`` of hand-held pose ``pose_index`` (deterministic per seed)."""
        cfg = self._world.config
        rig_from_camera = frames.invert(cfg.camera_from_base())
        rng = np.random.default_rng([self._seed, 7, int(pose_index)])
        w_m, h_m = self._board.pattern_size_m
        # Around and in front of the target (above the platform, clear of it), spread across the view:
        # the centre -0.08..0.1 m sideways, 0.09 m up to 0.03 m down, 0..0.2 m nearer than the target;
        # tilted 15..45 deg (every fourth pose 5..20 deg) about an axis in its plane.
        target_cam = frames.apply(cfg.camera_from_base(), cfg.target())
        offset = np.array([rng.uniform(-0.08, 0.1), rng.uniform(-0.09, 0.03), rng.uniform(-0.2, 0.0)])
        centre = target_cam + offset
        phi = rng.uniform(0, 2 * np.pi)
        tilt = np.deg2rad(rng.uniform(15, 45) if pose_index % 4 else rng.uniform(5, 20))
        r = frames.rotation_about_axis([np.cos(phi), np.sin(phi), 0.0], tilt) \
            @ frames.rotation_about_axis([0, 0, 1], np.deg2rad(rng.uniform(-20, 20)))
        # Turn a little towards the projector (to the camera's right) so both see the print.
        r = frames.rotation_about_axis([0, 1, 0], np.deg2rad(-8)) @ r
        camera_from_board = frames.make_transform(r, centre - r @ np.array([w_m / 2, h_m / 2, 0.0]))
        return rig_from_camera @ camera_from_board

    def place_board(self, pose_index: int) -> None:
        """Hold the board at hand-held pose ``pose_index`` (fixed in the rig)."""
        self._set(self.hand_pose(pose_index), "rig")

    def place_on_platform(self, *, flat: bool) -> None:
        """Stand the board on the platform facing the camera at angle 0, or lay it flat (print up)."""
        w_m, h_m = self._board.pattern_size_m
        margin = MARGIN_SQUARES * self._board.square_m
        thickness = 0.003
        if flat:
            r = np.diag([1.0, -1.0, -1.0])               # board +z down: the print faces up
            pose = frames.make_transform(r, [-w_m / 2, h_m / 2, thickness])
        else:
            x = np.array([1.0, 0.0, 0.0])
            down = frames.rotation_about_axis(x, np.deg2rad(-15)) @ np.array([0.0, 0.0, -1.0])
            r = np.stack([x, down, np.cross(x, down)], axis=1)
            bottom = np.array([-w_m / 2, -0.03, 0.0]) - r @ np.array([0.0, h_m + margin, 0.0])
            pose = frames.make_transform(r, bottom)
        self._set(pose, "turntable")

    def place_object(self, placement: int) -> np.ndarray:
        """Put the object on the platform in placement ``placement`` (0: as the rig was built, upright).

        For a multi-pass scan the operator lays the object down between passes:
        placement ``k >= 1`` turns the upright object by 90 degrees about a
        horizontal axis at azimuth ``(k - 1) * 90`` degrees (on its side, first
        towards +y, then +x, ...), about a turn of ``(k - 1) * 37`` degrees about its
        own axis (a person does not put it back the same way), and sets it down:
        its lowest point on the platform, its footprint centred on the axis.
        Returns ``placed_from_upright`` (ground truth only).
        """
        w = self._world
        if not hasattr(self, "_upright"):
            self._upright = (w.object_vertices.copy(), w.object_triangles.copy())
        v, t = self._upright
        if placement == 0:
            move = np.eye(4)
        else:
            own = frames.rotation_about_axis([0, 0, 1], np.deg2rad(37.0 * (placement - 1)))
            az = np.deg2rad(90.0 * (placement - 1))
            tilt = frames.rotation_about_axis([np.cos(az), np.sin(az), 0.0], np.deg2rad(90.0))
            rot = tilt @ own
            turned = v @ rot.T
            lo, hi = turned.min(axis=0), turned.max(axis=0)
            shift = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2] + 1e-5])
            move = frames.make_transform(rot, shift)
        placed = frames.apply(move, v)
        scene = o3d.t.geometry.RaycastingScene()
        ids = [scene.add_triangles(o3d.core.Tensor(placed.astype(np.float32)), o3d.core.Tensor(t.astype(np.uint32))),
               scene.add_triangles(o3d.core.Tensor(w.platform_vertices.astype(np.float32)),
                                   o3d.core.Tensor(w.platform_triangles.astype(np.uint32)))]
        if ids != [w.object_id, w.platform_id]:
            raise RuntimeError("the simulated scene's geometry ids changed; update the operator")
        w.object_vertices = placed
        if self._object_scene is not None:
            self._object_scene = scene         # the board is in use: the object goes back in remove_board
        else:
            w.scene = scene
        w.scene_version += 1
        return move

    def remove_board(self) -> None:
        """Take the board away and put the object back on the platform."""
        self._world.clear_board()
        if self._object_scene is not None:
            self._world.scene, self._object_scene = self._object_scene, None
            self._world.scene_version += 1


def _layout(board) -> tuple:
    """What identifies a printed board apart from its scale: kind and counts (and a ChArUco's markers)."""
    if isinstance(board, CharucoBoard):
        return ("charuco", board.squares_x, board.squares_y, round(board.marker_m / board.square_m, 4),
                board.dictionary)
    return ("checkerboard", board.cols, board.rows)


def _with_square(spec: str, square_m: float) -> str:
    """``spec`` with its square size replaced (a ChArUco board's marker scaled with it)."""
    board = parse_board(spec)
    if isinstance(board, CharucoBoard):
        marker = board.marker_m * square_m / board.square_m
        return (f"charuco:{board.squares_x}x{board.squares_y}:{square_m:.7g}:{marker:.7g}:{board.dictionary}")
    return f"checkerboard:{board.cols}x{board.rows}:{square_m:.7g}"


def attach_operator(rig: Rig, world: World, *, seed: int = 0) -> Rig:
    """Give a simulated rig its operator (``rig.operator``); returns the rig."""
    rig.operator = SimBoardOperator(world, seed=seed)
    return rig
