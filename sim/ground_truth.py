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
from calibration.rig_calibration import RigCalibration
from sim.render import Renderer
from sim.turntable import SimTurntable
from sim.world import World


class SimGroundTruth:
    """Ground truth of one simulated rig.

    Attributes
    ----------
    object_from_input : (4, 4) array
        The rigid transform that placed the input mesh in the turntable frame
        (vertex order is unchanged), e.g. to write the truth in the input's order.
    """

    def __init__(self, world: World, renderer: Renderer, turntable: SimTurntable,
                 object_from_input: np.ndarray) -> None:
        self._world = world
        self._renderer = renderer
        self._turntable = turntable
        self.object_from_input = np.array(object_from_input, dtype=float)

    def object_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """The placed object: vertices (N, 3) float64 in the turntable frame, triangles (M, 3) int32."""
        return self._world.object_vertices.copy(), self._world.object_triangles.copy()

    def calibration(self) -> RigCalibration:
        """The true rig geometry, at the rendered camera resolution and the current homing."""
        cal = self._world.config.true_calibration()
        cal.camera = self._renderer.camera
        cal.camera_from_base = cal.camera_from_base @ frames.rotation_z(self._turntable.home_offset_deg)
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
