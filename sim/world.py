"""The simulated world: the scene geometry and the state the simulated devices share.

One :class:`World` per simulated rig. It holds the placed object and the
platform as a single Open3D raycasting scene built once in the turntable frame
(the object never moves in it), and the mutable physical state the devices
write and the renderer reads: the platform's true angle, the image on the
projector and the lasers' on/off state. Rendering transforms the camera's rays
into the turntable frame for the current angle instead of rebuilding the scene.
"""

from __future__ import annotations

import hashlib
import logging

import numpy as np
import open3d as o3d

from calibration import frames
from sim.rig_config import SimRigConfig

log = logging.getLogger(__name__)


def platform_mesh(radius_m: float, thickness_m: float, *, segments: int = 256
                  ) -> tuple[np.ndarray, np.ndarray]:
    """A closed disc with its top face at z = 0: vertices (N, 3) float64, triangles (M, 3) int32."""
    a = np.arange(segments) * (2 * np.pi / segments)
    ring = np.stack([radius_m * np.cos(a), radius_m * np.sin(a)], axis=1)
    top = np.column_stack([ring, np.zeros(segments)])
    bottom = np.column_stack([ring, np.full(segments, -thickness_m)])
    v = np.vstack([top, bottom, [[0, 0, 0], [0, 0, -thickness_m]]])
    j = np.arange(segments)
    j1 = (j + 1) % segments
    ct, cb = 2 * segments, 2 * segments + 1
    tris = np.vstack([
        np.column_stack([np.full(segments, ct), j, j1]),                       # top, normal +z
        np.column_stack([np.full(segments, cb), segments + j1, segments + j]),  # bottom, -z
        np.column_stack([j, segments + j, segments + j1]),                      # side, outward
        np.column_stack([j, segments + j1, j1]),
    ])
    return v, tris.astype(np.int32)


class World:
    """Scene and shared device state of one simulated rig.

    Parameters
    ----------
    vertices, triangles : arrays
        The object as placed, in the turntable frame (see :func:`sim.placement.place_object`).
    config : SimRigConfig

    Attributes
    ----------
    true_angle_deg : float
        The platform's true angle in the rig frame (written by the turntable).
    projector_image : (h, w) or (h, w, 3) uint8 array or None
        What the projector shows; None when it is dark (closed or blank).
    projector_version : int
        Incremented whenever ``projector_image`` changes (for the renderer's caches).
    lasers_on : list of bool
        Line-laser states.
    light_sources : list
        Extra light sources the renderer adds (see :mod:`sim.render`).
    """

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray, config: SimRigConfig) -> None:
        self.config = config
        self.object_vertices = np.asarray(vertices, dtype=np.float64)
        self.object_triangles = np.asarray(triangles, dtype=np.int32)
        self.platform_vertices, self.platform_triangles = platform_mesh(
            config.platform_radius_m, config.platform_thickness_m)
        self.scene = o3d.t.geometry.RaycastingScene()
        self.object_id = self._add(self.object_vertices, self.object_triangles)
        self.platform_id = self._add(self.platform_vertices, self.platform_triangles)
        self.albedo_by_id = {self.object_id: config.object_albedo, self.platform_id: config.platform_albedo}
        self.true_angle_deg = 0.0
        self.projector_image: np.ndarray | None = None
        self.projector_version = 0
        self.lasers_on = [False, False]
        self.light_sources: list = []
        self.projector_digest = b""
        #: Callables returning bytes of any further state frames depend on (e.g. a board's pose).
        self.state_extras: list = []
        log.debug("world: object %d triangles, platform %d triangles",
                  len(self.object_triangles), len(self.platform_triangles))

    def _add(self, v: np.ndarray, f: np.ndarray) -> int:
        return int(self.scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)),
                                            o3d.core.Tensor(f.astype(np.uint32))))

    def set_projector_image(self, image: np.ndarray | None) -> None:
        self.projector_image = None if image is None else np.array(image, dtype=np.uint8, copy=True)
        self.projector_version += 1
        self.projector_digest = b"" if image is None else hashlib.blake2b(
            self.projector_image.tobytes(), digest_size=8).digest()

    def state_key(self) -> bytes:
        """A digest of everything a camera frame depends on (angle, projector image, lasers).

        The simulated camera seeds its noise with it, so the same scene state
        gives the same frame in any process: a view captured again after an
        interrupted session is the frame an uninterrupted one would have had.
        """
        h = hashlib.blake2b(digest_size=8)
        h.update(np.float64(self.true_angle_deg).tobytes())
        h.update(self.projector_digest)
        h.update(bytes(bool(on) for on in self.lasers_on))
        for extra in self.state_extras:
            h.update(extra())
        return h.digest()

    def turntable_from_rig(self) -> np.ndarray:
        """Rig frame to turntable frame at the current true angle."""
        return frames.rotation_z(-self.true_angle_deg)
