"""What only the simulator knows: the true object, geometry, angle and per-pixel truth.

Implements :class:`drivers.rig.GroundTruth` for tests and reports; reconstruction
never sees it. Frames: ``calibration().camera_from_base @
rotation_z(turntable_angle_deg())`` is exactly the camera-from-turntable
transform of the current view (the base frame being the turntable at the
reported zero, i.e. where the turntable was homed, ignoring backlash and error).
"""

from __future__ import annotations

import numpy as np
import open3d as o3d

from calibration import frames
from calibration.camera_model import CameraModel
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
        return frames.invert(self._renderer.rig_from_camera) @ board.rig_from_board(self._world.rig_from_turntable())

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
        cal.camera = self.camera_model()
        cal.camera_from_projector = self._renderer.camera_from_projector
        cal.camera_from_base = frames.invert(self._renderer.rig_from_camera) @ frames.rotation_z(
            self._turntable.home_offset_deg)
        return cal

    def camera_model(self) -> CameraModel:
        """This camera's true intrinsics in the estimators' model: its lens itself on the ideal rig,
        else the best fit to the true lens (:meth:`sim.optics.lens.SimLens.fitted_model`)."""
        lens = self._renderer.camera
        return lens if isinstance(lens, CameraModel) else lens.fitted_model()

    def lens_fits(self) -> dict:
        """How well the estimators' model can fit the true lenses: ``{"camera": ..., "projector": ...}``,
        each :meth:`sim.optics.lens.LensFit.summary` (RMS 0 for a lens inside the model)."""
        out = {}
        for name, lens in (("camera", self._renderer.camera), ("projector", self._renderer.projector)):
            out[name] = {"rms_px": 0.0, "max_px": 0.0} if isinstance(lens, CameraModel) else lens.fit().summary()
        return out

    def observed_samples(self, light: str = "projector", *, band_deg: float = 2.0,
                         max_incidence_deg: float = 84.0) -> np.ndarray:
        """Which of three sample points of each object triangle this camera sees lit at the current state.

        The samples are at barycentric (2/3, 1/6, 1/6) and its two rotations. A sample is seen if it
        projects into the image through the true lens, nothing of the scene (object, platform)
        lies between it and the camera centre, and the view is not grazing (angle to the normal
        below ``max_incidence_deg``); it is lit if the same holds towards the light: the projector
        (``light="projector"``: inside its image), or a line laser (``"laser"``: within half a
        station step, ``band_deg / 2``, of a sheet about the axis, inside its fan). This is the
        surface a scan could have measured; a report measures completeness over it.

        Returns
        -------
        (T, 3) bool, T the object's triangles (in :meth:`object_mesh` order).
        """
        world = self._world
        v, t = world.object_vertices, world.object_triangles
        w = np.array([[4, 1, 1], [1, 4, 1], [1, 1, 4]], float) / 6.0
        tri = v[t]                                                    # (T, 3, 3)
        points = np.einsum("sk,tkd->tsd", w, tri).reshape(-1, 3)     # turntable frame
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n = np.repeat(n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30), 3, axis=0)
        cos_limit = np.cos(np.deg2rad(max_incidence_deg))
        cam_from_tt = frames.invert(self._renderer.rig_from_camera) @ self._world.rig_from_turntable()
        tt_from_cam = frames.invert(cam_from_tt)
        pix, z = self._renderer.camera.project(frames.apply(cam_from_tt, points))
        cam = self._renderer.camera
        ok = (z > 0) & (pix[:, 0] >= -0.5) & (pix[:, 0] <= cam.width - 0.5) & (pix[:, 1] >= -0.5) \
            & (pix[:, 1] <= cam.height - 0.5)
        ok &= self._unoccluded(points, tt_from_cam[:3, 3], n, cos_limit, ok)
        if light == "projector":
            tt_from_proj = tt_from_cam @ self._renderer.camera_from_projector
            proj = self._renderer.projector
            ppix, pz = proj.project(frames.apply(frames.invert(tt_from_proj), points))
            ok &= (pz > 0) & (ppix[:, 0] >= -0.5) & (ppix[:, 0] <= proj.width - 0.5) & (ppix[:, 1] >= -0.5) \
                & (ppix[:, 1] <= proj.height - 0.5)
            ok &= self._unoccluded(points, tt_from_proj[:3, 3], n, cos_limit, ok)
        elif light == "laser":
            rig_from_tt = self._world.rig_from_turntable()
            p_rig = frames.apply(rig_from_tt, points)
            radius = np.hypot(p_rig[:, 0], p_rig[:, 1])
            half = radius * np.sin(np.deg2rad(band_deg) / 2.0)
            lit = np.zeros(len(points), bool)
            for source in world.light_sources:
                for sheet in getattr(source, "sheets", []):
                    near = ok & (np.abs(p_rig @ sheet.normal - sheet.offset_m) <= half)
                    apex_tt = frames.apply(frames.invert(rig_from_tt), sheet.apex[None])[0]
                    lit |= near & self._unoccluded(points, apex_tt, n, cos_limit, near)
            ok &= lit
        else:
            raise ValueError(f"light must be 'projector' or 'laser', got {light!r}")
        return ok.reshape(-1, 3)

    def _unoccluded(self, points: np.ndarray, eye: np.ndarray, normals: np.ndarray, cos_limit: float,
                    candidates: np.ndarray) -> np.ndarray:
        """(N,) bool: ``eye`` (turntable frame) sees each candidate point unobstructed and not grazing."""
        out = np.zeros(len(points), bool)
        idx = np.flatnonzero(candidates)
        if idx.size == 0:
            return out
        d = eye - points[idx]
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        facing = np.abs(np.einsum("ij,ij->i", d, normals[idx])) >= cos_limit
        idx, d = idx[facing], d[facing]
        rays = np.empty((len(idx), 6), np.float32)
        rays[:, :3] = points[idx]
        rays[:, 3:] = d
        hit = self._world.scene.test_occlusions(o3d.core.Tensor.from_numpy(rays), tnear=2e-4).numpy().astype(bool)
        out[idx[~hit]] = True
        return out

    def turntable_angle_deg(self) -> float:
        """The platform's true angle relative to the base frame of :meth:`calibration`."""
        return self._world.true_angle_deg - self._turntable.home_offset_deg

    def camera_from_turntable(self) -> np.ndarray:
        """The true pose of the current view: turntable (object) frame to camera frame.

        With the axis's wobble and runout (:mod:`sim.world.mechanics`) this is not a rotation
        about the calibrated axis by :meth:`turntable_angle_deg`.
        """
        cal = self.calibration()
        if self._world.config.turntable_wobble_deg == 0.0 and self._world.config.turntable_runout_mm == 0.0:
            return cal.camera_from_base @ frames.rotation_z(self.turntable_angle_deg())
        return (cal.camera_from_base @ frames.rotation_z(-self._turntable.home_offset_deg)
                @ self._world.rig_from_turntable())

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
