"""What only the simulator knows: the true object, geometry, angle and per-pixel truth.

Implements :class:`drivers.rig.GroundTruth` for tests and reports; reconstruction
never sees it. Frames: ``calibration().camera_from_base @
rotation_z(turntable_angle_deg())`` is exactly the camera-from-turntable
transform of the current view (the base frame being the turntable at the
reported zero, i.e. where the turntable was homed, ignoring backlash and error).
"""

from __future__ import annotations

import numpy as np

from calibration import frames
from calibration.rig_calibration import LaserPlane, RigCalibration
from sim.devices.turntable import SimTurntable
from sim.render.renderer import Renderer
from sim.world.scene import World


class SimGroundTruth:
    """Ground truth of one simulated rig.

    Attributes
    ----------
    object_from_input : (4, 4) array
        The rigid transform that placed the input mesh in the turntable frame
        (vertex order is unchanged), e.g. to write the truth in the input's order.
    """

    def __init__(self, world: World, renderer: Renderer, turntable: SimTurntable,
                 object_from_input: np.ndarray, *, renderers: dict[str, Renderer] | None = None) -> None:
        self._world = world
        self._renderer = renderer
        self._turntable = turntable
        self.object_from_input = np.array(object_from_input, dtype=float)
        self._renderers = dict(renderers or {"camera": renderer})

    def for_camera(self, name: str) -> SimGroundTruth:
        """The same truth with the per-pixel methods (depth, points, masks, projector coordinates)
        in the frame and pixels of camera ``name`` ("camera" or, on a stereo rig, "right")."""
        if name not in self._renderers:
            raise ValueError(f"no camera {name!r}; this rig has {sorted(self._renderers)}")
        return SimGroundTruth(self._world, self._renderers[name], self._turntable, self.object_from_input,
                              renderers=self._renderers)

    def board_pose(self) -> tuple[np.ndarray, str] | None:
        """``(frame_from_board, frame)`` of the board in the scene (frame "turntable" or "rig"), or None.

        The "rig" frame is the turntable frame at true angle 0, i.e. the base frame of
        :meth:`calibration` rotated by ``-home_offset``; prefer :meth:`camera_from_board`.
        """
        board = self._world.board
        return None if board is None else (board.frame_from_board.copy(), board.frame)

    def camera_from_board(self) -> np.ndarray:
        """The true board pose in this camera's frame at the current turntable angle."""
        board = self._world.board
        if board is None:
            raise ValueError("no board in the scene; call world.set_board first")
        return frames.invert(self._renderer.rig_from_camera) @ board.rig_from_board(self._world.true_angle_deg)

    def project_board_points(self, points_board: np.ndarray, *, device: str = "camera") -> np.ndarray:
        """True pixel ``(x, y)`` of board-frame points (N, 3) in this camera or the projector, (N, 2).

        Visibility is not checked (see :meth:`board_mask` and :meth:`projector_coordinates`).
        """
        camera_from_board = self.camera_from_board()
        if device == "camera":
            return self._renderer.camera.project(frames.apply(camera_from_board, points_board))[0]
        if device == "projector":
            projector_from_board = frames.invert(self._renderer.camera_from_projector) @ camera_from_board
            return self._renderer.projector.project(frames.apply(projector_from_board, points_board))[0]
        raise ValueError(f"device must be 'camera' or 'projector', got {device!r}")

    def board_mask(self) -> np.ndarray:
        """(H, W) bool: the pixel centre sees the board (any face)."""
        g = self._renderer.geometry()
        return g.image(g.geometry_id == self._world.board_id, False)

    def object_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """The placed object: vertices (N, 3) float64 in the turntable frame, triangles (M, 3) int32."""
        return self._world.object_vertices.copy(), self._world.object_triangles.copy()

    def surface_albedo(self, points: np.ndarray) -> np.ndarray:
        """The object's true linear RGB albedo (N, 3) at turntable-frame ``points`` (N, 3) on its surface."""
        return self._world.materials[self._world.object_id].albedo_rgb(np.asarray(points, dtype=float))

    def calibration(self) -> RigCalibration:
        """The true rig geometry, at the rendered camera resolution and the current homing."""
        cal = self._world.config.true_calibration()
        # In this camera's frame (the main one, or e.g. a stereo rig's second camera).
        main_from_this = cal.camera_from_base @ self._renderer.rig_from_camera
        cal.laser_planes = [LaserPlane(main_from_this[:3, :3].T @ p.normal,
                                       p.distance_m - float(p.normal @ main_from_this[:3, 3]), p.residual_mm)
                            for p in self._world.true_laser_planes]
        cal.camera = self._renderer.camera
        cal.camera_from_projector = self._renderer.camera_from_projector
        cal.camera_from_base = frames.invert(self._renderer.rig_from_camera) @ frames.rotation_z(
            self._turntable.home_offset_deg)
        return cal

    def turntable_angle_deg(self) -> float:
        """The platform's true angle relative to the base frame of :meth:`calibration`."""
        return self._world.true_angle_deg - self._turntable.home_offset_deg

    def camera_from_turntable(self) -> np.ndarray:
        """The true pose of the current view: turntable (object) frame to camera frame."""
        return self.calibration().camera_from_base @ frames.rotation_z(self.turntable_angle_deg())

    def depth_map(self) -> np.ndarray:
        """True z (metres) in the camera frame of the surface seen by each pixel centre, 0 where none; (H, W) float64."""
        g = self._renderer.geometry()
        return g.image(g.points_camera[:, 2], 0.0)

    def points_camera(self) -> np.ndarray:
        """True surface point per pixel centre in the camera frame, (H, W, 3) float64, NaN where none."""
        g = self._renderer.geometry()
        return g.image(g.points_camera, np.nan)

    def object_mask(self) -> np.ndarray:
        """(H, W) bool: the pixel centre sees the object (not the platform, not the background)."""
        g = self._renderer.geometry()
        return g.image(g.geometry_id == self._world.object_id, False)

    def projector_coordinates(self) -> tuple[np.ndarray, np.ndarray]:
        """True continuous projector coordinates per camera pixel centre.

        Returns
        -------
        xy : (H, W, 2) float64
            Projector pixel ``(x, y)`` of the surface point each camera pixel
            sees; NaN where the pixel sees nothing.
        lit : (H, W) bool
            The projector actually lights that point (facing, not shadowed,
            inside its image).
        """
        g = self._renderer.geometry()
        return g.image(g.projector_xy, np.nan), g.image(g.lit, False)
