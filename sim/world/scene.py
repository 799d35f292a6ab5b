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
from dataclasses import dataclass

import numpy as np
import open3d as o3d

from sim.rig_config import SimRigConfig
from sim.world import mechanics
from sim.world.board import BoardProp
from sim.world.materials import Material, colour_patches, luminance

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


@dataclass(frozen=True, eq=False)
class ProjectorState:
    """One image on the projector's output from ``on_s`` (virtual seconds) until the next one appears.

    ``image`` None is dark; ``version`` and ``digest`` identify it for caches and noise seeds.
    """

    on_s: float
    image: np.ndarray | None
    version: int
    digest: bytes


class World:
    """Scene and shared device state of one simulated rig.

    Parameters
    ----------
    vertices, triangles : arrays
        The object as placed, in the turntable frame (see :func:`sim.world.placement.place_object`).
    config : SimRigConfig

    Attributes
    ----------
    true_angle_deg : float
        The platform's true angle in the rig frame (written by the turntable).
    projector_image : (h, w) or (h, w, 3) uint8 array or None
        What the projector shows; None when it is dark (closed or blank).
    projector_version : int
        Incremented whenever ``projector_image`` changes (for the renderer's caches).
    projector_timeline : list of ProjectorState
        The last few images in the order they appear on the output (a projector that is not
        blocking shows an image some time after it is given; see :meth:`set_projector_image`).
    lasers_on : list of bool
        Line-laser states.
    light_sources : list
        Extra light sources the renderer adds (see :mod:`sim.render.renderer`).
    materials : dict of int to Material
        The surface of each geometry id (object, platform, board); set with :meth:`set_material`.
    board : BoardProp or None
        The calibration board in the scene (:meth:`set_board`).
    board_id : int
        Geometry id of the board's hits (not part of the Open3D scene).
    scene_version : int
        Incremented whenever the board or a material changes (for the renderers' caches).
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
        self.board_id = self.platform_id + 1
        self.materials: dict[int, Material] = {
            self.object_id: object_material(config), self.platform_id: Material(albedo=config.platform_albedo),
            self.board_id: Material(albedo=0.6)}
        self.board: BoardProp | None = None
        self.scene_version = 0
        self.true_angle_deg = 0.0
        self.projector_image: np.ndarray | None = None
        self.projector_version = 0
        self.lasers_on = [False, False]
        self.light_sources: list = []
        #: The line lasers' true planes (camera frame), set by the simulated laser; ground truth only.
        self.true_laser_planes: list = []
        self.projector_digest = b""
        self.projector_timeline: list[ProjectorState] = [ProjectorState(-np.inf, None, 0, b"")]
        #: Callables returning bytes of any further state frames depend on (e.g. a board's pose).
        self.state_extras: list = []
        log.debug("world: object %d triangles, platform %d triangles",
                  len(self.object_triangles), len(self.platform_triangles))

    def _add(self, v: np.ndarray, f: np.ndarray) -> int:
        return int(self.scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)),
                                            o3d.core.Tensor(f.astype(np.uint32))))

    @property
    def albedo_by_id(self) -> dict[int, float]:
        """Grey (luminance) albedo of each untextured geometry id (compatibility view of ``materials``)."""
        return {i: luminance(m.albedo) for i, m in self.materials.items()}

    def set_material(self, geometry_id: int, material: Material) -> None:
        """Give a geometry id (``object_id``, ``platform_id``, ``board_id``) a new material."""
        if geometry_id not in self.materials:
            raise ValueError(f"no geometry id {geometry_id}; known ids: {sorted(self.materials)}")
        self.materials[geometry_id] = material
        self.scene_version += 1

    def set_board(self, texture: np.ndarray, *, pixels_per_m: float, margin_m: float, pose: np.ndarray,
                  frame: str = "turntable", thickness_m: float = 0.003, bow_m: float = 0.0) -> BoardProp:
        """Put a printed calibration board in the scene (replacing any other).

        Parameters
        ----------
        texture : (h, w) uint8
            The print (255 white, 0 black), e.g. ``calibration.boards.Board.texture``.
        pixels_per_m, margin_m : float
            Texture pixel centre (row i, col j) is the board point
            ``((j + 0.5) / pixels_per_m - margin_m, (i + 0.5) / pixels_per_m - margin_m, 0)``.
        pose : (4, 4)
            ``frame_from_board``; the board frame has its origin at the pattern's outer top-left
            corner, +x along the first row, +y down, +z into the board (the print faces -z).
        frame : {"turntable", "rig"}
            "turntable": on the platform, rotating with it; "rig": held fixed in the rig frame.
        thickness_m : float
            The board occupies ``0 <= z <= thickness_m`` in its frame.
        bow_m : float
            The printed face bulges by this much at its centre towards the print side (-z).
        """
        self.board = BoardProp(np.array(texture, dtype=np.uint8, copy=True), float(pixels_per_m),
                               float(margin_m), float(thickness_m), np.array(pose, dtype=float), frame,
                               float(bow_m))
        self.scene_version += 1
        numbers = [pixels_per_m, margin_m, thickness_m] + ([bow_m] if bow_m else [])
        self._board_digest = hashlib.blake2b(
            self.board.texture.tobytes() + np.array(numbers, float).tobytes()
            + self.board.frame_from_board.tobytes() + frame.encode(), digest_size=8).digest()
        return self.board

    def clear_board(self) -> None:
        """Take the board out of the scene."""
        self.board = None
        self.scene_version += 1

    def set_projector_image(self, image: np.ndarray | None, *, on_s: float | None = None) -> None:
        """What the projector is given to show: at once (``on_s`` None), or from time ``on_s`` on.

        ``projector_image`` is the image last given; ``projector_timeline`` says when each appears.
        """
        self.projector_image = None if image is None else np.array(image, dtype=np.uint8, copy=True)
        self.projector_version += 1
        self.projector_digest = b"" if image is None else hashlib.blake2b(
            self.projector_image.tobytes(), digest_size=8).digest()
        state = ProjectorState(-np.inf if on_s is None else float(on_s), self.projector_image,
                               self.projector_version, self.projector_digest)
        if on_s is None:
            self.projector_timeline = [state]
        else:
            # A later command can overtake an earlier one only if its latency is shorter: keep order.
            state = ProjectorState(max(state.on_s, self.projector_timeline[-1].on_s), state.image, state.version,
                                   state.digest)
            self.projector_timeline = [*self.projector_timeline[-3:], state]

    def projector_states(self, start_s: float, end_s: float) -> list[tuple[ProjectorState, float]]:
        """The images on the output during ``[start_s, end_s]`` with the time each ends (inf: still on)."""
        timeline = self.projector_timeline
        out = []
        for i, state in enumerate(timeline):
            until = timeline[i + 1].on_s if i + 1 < len(timeline) else np.inf
            if until > start_s and state.on_s < end_s:
                out.append((state, until))
        return out or [(timeline[-1], np.inf)]

    def state_key(self, projector_digest: bytes | None = None) -> bytes:
        """A digest of everything a camera frame depends on (angle, projector image, lasers, board).

        The simulated camera seeds its noise with it, so the same scene state
        gives the same frame in any process: a view captured again after an
        interrupted session is the frame an uninterrupted one would have had.
        ``projector_digest`` stands for what is on the projector's output if that is not the
        image last given (a projector that is not blocking).
        """
        h = hashlib.blake2b(digest_size=8)
        h.update(np.float64(self.true_angle_deg).tobytes())
        h.update(self.projector_digest if projector_digest is None else projector_digest)
        h.update(bytes(bool(on) for on in self.lasers_on))
        if self.board is not None:
            h.update(self._board_digest)
        for extra in self.state_extras:
            h.update(extra())
        return h.digest()

    def turntable_from_rig(self) -> np.ndarray:
        """Rig frame to turntable frame at the current true angle (with the axis's wobble and runout)."""
        return mechanics.turntable_from_rig(self.config, self.true_angle_deg)

    def rig_from_turntable(self) -> np.ndarray:
        """The platform's pose in the rig frame at the current true angle (:mod:`sim.world.mechanics`)."""
        return mechanics.rig_from_turntable(self.config, self.true_angle_deg)


def object_material(config: SimRigConfig) -> Material:
    """The object's material from the rig configuration's ``object_*`` fields."""
    texture = None
    if config.object_colour == "patches":
        texture = colour_patches(patch_m=config.object_patch_mm / 1000.0)
    elif config.object_colour != "uniform":
        raise ValueError(f"object_colour must be 'uniform' or 'patches', got {config.object_colour!r}")
    return Material(albedo=config.object_albedo, specular=config.object_specular,
                    shininess=config.object_shininess, subsurface_mm=config.object_subsurface_mm,
                    texture=texture)
