"""The simulated rig's design: geometry, optics, photometry and mechanics.

Defaults describe a desktop structured-light turntable scanner: a 1280x1024
camera 0.75 m from a point 0.12 m up the turntable axis, 20 deg above the
platform, and a 1024x768 projector 0.27 m to the camera's right aimed at the
same point (about 21 deg triangulation angle), both with mild lens distortion.
The working volume, a cylinder of radius 0.17 m and height 0.27 m about the
axis, takes objects up to 25 cm across whose footprint stays within 0.17 m of
the axis (most do; a full 25 cm cube, with corners 0.177 m out, does not), and
fills most of the camera image. The elevation was measured: lower sees more of
the downward-facing surfaces a turntable pass misses, higher more of tops and
cavities; 20 deg scored best over a vase, a blob, a torus and a mushroom.

The *rig frame* used here is the turntable frame at a true angle of zero. The
simulated turntable starts at true = reported = 0, so it equals the base frame
of :mod:`calibration.frames` until the turntable is homed elsewhere.

Photometry: irradiance is relative to the projector's full white at the
working distance (``projector_peak``); ``ambient`` adds a uniform,
unshadowed fraction of it. The camera's sensitivity is derived so that full
white on albedo 0.75 at normal incidence at the working distance, with the
default exposure and gain 1, reads ``reference_level`` of full scale after
gamma encoding (so scenes are realistically exposed, with some saturation
headroom).

Surfaces and effects: ``object_albedo`` is grey or an ``(r, g, b)`` triple,
``object_colour="patches"`` gives the object a procedural texture of colour
patches ``object_patch_mm`` across (:func:`sim.world.materials.colour_patches`);
``object_specular``/``object_shininess`` (Blinn-Phong lobe),
``object_subsurface_mm`` and ``interreflection``/``interreflection_radius_mm``
are the hard-surface effects of :mod:`sim.render.light_transport`, all off by
default and free when off. ``camera_colour`` makes the camera RGB (frames
(H, W, 3) in R, G, B order), with ``colour_crosstalk`` between channels.
``stereo`` adds a second camera of the same model ``stereo_baseline_m`` to the
camera's right, toed in to the same target (``rig.cameras["right"]``; its pose
in ``true_calibration().stereo``). Every field can be set from the command line
(``scanner demo --rig-option NAME=VALUE``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from calibration import frames
from calibration.camera_model import CameraModel
from calibration.rig_calibration import RigCalibration, StereoPair


@dataclass(frozen=True)
class SimRigConfig:
    """Everything the simulator needs to know about the rig (metres, degrees, seconds).

    Use :func:`dataclasses.replace` (or :meth:`scaled`) for variants; the
    object is immutable so devices can share it.
    """

    # Camera (native sensor; ``camera_scale`` renders at a fraction of it with the same optics).
    camera_width: int = 1280
    camera_height: int = 1024
    camera_scale: float = 1.0
    camera_hfov_deg: float = 40.0
    camera_principal_offset_px: tuple[float, float] = (4.5, -3.0)
    camera_dist: tuple[float, ...] = (-0.05, 0.02, 4e-4, -3e-4, 0.0)
    camera_distance_m: float = 0.75
    camera_elevation_deg: float = 20.0
    target_height_m: float = 0.12
    # Projector, to the camera's right and aimed at the same target.
    projector_width: int = 1024
    projector_height: int = 768
    projector_hfov_deg: float = 46.0
    projector_dist: tuple[float, ...] = (-0.02, 0.005, -2e-4, 1e-4, 0.0)
    baseline_m: float = 0.27
    # Working volume and platform (a disc with its top at z = 0).
    working_radius_m: float = 0.17
    working_height_m: float = 0.27
    platform_radius_m: float = 0.18
    platform_thickness_m: float = 0.02
    # Photometry.
    projector_peak: float = 1.0
    projector_gamma: float = 1.0
    projector_blur_px: float = 0.7
    ambient: float = 0.03
    object_albedo: float | tuple[float, float, float] = 0.75
    platform_albedo: float = 0.35
    # Hard-surface effects on the object (see sim.render.light_transport); all off by default.
    object_specular: float = 0.0
    object_shininess: float = 40.0
    object_subsurface_mm: float = 0.0
    interreflection: float = 0.0
    interreflection_radius_mm: float = 40.0
    # Colour: the object's texture ("uniform" or "patches") and a colour camera.
    object_colour: str = "uniform"
    object_patch_mm: float = 30.0
    camera_colour: bool = False
    colour_crosstalk: float = 0.0
    camera_blur_px: float = 0.5
    full_well_e: float = 8000.0
    read_noise_e: float = 8.0
    gamma: float = 1 / 2.2
    bit_depth: int = 8
    camera_exposure_s: float = 0.02
    camera_gain: float = 1.0
    reference_level: float = 0.78
    # A second camera (same model), ``stereo_baseline_m`` to the camera's right, toed in to the target.
    stereo: bool = False
    stereo_baseline_m: float = 0.15
    # Mechanics and timing.
    angle_error_std_deg: float = 0.05
    backlash_deg: float = 0.1
    turntable_speed_deg_s: float = 30.0
    turntable_settle_s: float = 0.2
    camera_readout_s: float = 0.03
    projector_latency_s: float = 2 / 60

    def __post_init__(self) -> None:
        if not 1 <= self.bit_depth <= 16:
            raise ValueError(f"bit_depth must be in 1..16, got {self.bit_depth}")
        for name in ("camera_scale", "full_well_e", "camera_exposure_s", "camera_distance_m",
                     "reference_level", "gamma"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("object_specular", "object_subsurface_mm", "interreflection", "colour_crosstalk"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must not be negative, got {getattr(self, name)}")
        if not (self.object_shininess > 0 and self.interreflection_radius_mm > 0 and self.object_patch_mm > 0):
            raise ValueError("object_shininess, interreflection_radius_mm and object_patch_mm must be positive")
        if self.colour_crosstalk > 0.5:
            raise ValueError(f"colour_crosstalk must be at most 0.5, got {self.colour_crosstalk}")
        if self.object_colour not in ("uniform", "patches"):
            raise ValueError(f"object_colour must be 'uniform' or 'patches', got {self.object_colour!r}")
        albedo = np.asarray(self.object_albedo, dtype=float)
        if albedo.shape not in ((), (3,)) or not ((albedo >= 0) & (albedo <= 1)).all():
            raise ValueError(f"object_albedo must be in [0, 1], one value or r,g,b; got {self.object_albedo!r}")

    def scaled(self, camera_width: int) -> SimRigConfig:
        """The same rig with the camera rendered ``camera_width`` pixels wide (same optics)."""
        return dataclasses.replace(self, camera_scale=camera_width / self.camera_width)

    # Models and poses.
    def camera_model(self) -> CameraModel:
        """The camera's true intrinsics at the rendered resolution."""
        native = CameraModel.from_fov(self.camera_width, self.camera_height,
                                      hfov_deg=self.camera_hfov_deg, dist=np.array(self.camera_dist))
        native.K[0, 2] += self.camera_principal_offset_px[0]
        native.K[1, 2] += self.camera_principal_offset_px[1]
        return native if self.camera_scale == 1.0 else native.scaled(self.camera_scale)

    def projector_model(self) -> CameraModel:
        """The projector's true intrinsics (an inverse camera)."""
        return CameraModel.from_fov(self.projector_width, self.projector_height,
                                    hfov_deg=self.projector_hfov_deg, dist=np.array(self.projector_dist))

    def target(self) -> np.ndarray:
        """The point on the axis both devices look at, in the rig frame."""
        return np.array([0.0, 0.0, self.target_height_m])

    def _rig_from_camera(self) -> np.ndarray:
        e = np.deg2rad(self.camera_elevation_deg)
        eye = self.target() + self.camera_distance_m * np.array([0.0, -np.cos(e), np.sin(e)])
        return frames.look_at(eye, self.target())

    def _rig_from_projector(self) -> np.ndarray:
        right = self._rig_from_camera()[:3, 0]
        eye = self._rig_from_camera()[:3, 3] + self.baseline_m * right
        return frames.look_at(eye, self.target())

    def _rig_from_right_camera(self) -> np.ndarray:
        right = self._rig_from_camera()[:3, 0]
        eye = self._rig_from_camera()[:3, 3] + self.stereo_baseline_m * right
        return frames.look_at(eye, self.target())

    def rig_from_camera(self, name: str = "camera") -> np.ndarray:
        """Pose of a camera ("camera", or "right" for the second one) in the rig frame."""
        if name == "right":
            return self._rig_from_right_camera()
        if name != "camera":
            raise ValueError(f"no camera {name!r}; the sim rig has 'camera' and (with stereo) 'right'")
        return self._rig_from_camera()

    def rig_from_projector(self) -> np.ndarray:
        """Pose of the projector in the rig frame."""
        return self._rig_from_projector()

    def right_from_camera(self) -> np.ndarray:
        """The main camera's frame to the second (right) camera's frame."""
        return frames.invert(self._rig_from_right_camera()) @ self._rig_from_camera()

    def stereo_pair(self) -> StereoPair:
        """The true second camera: model, ``right_from_camera`` and the E and F matrices."""
        model = self.camera_model()
        pose = self.right_from_camera()
        t = pose[:3, 3]
        tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
        e = tx @ pose[:3, :3]
        f = np.linalg.inv(model.K).T @ e @ np.linalg.inv(model.K)
        return StereoPair(right=model, right_from_camera=pose, E=e, F=f / f[2, 2])

    def camera_from_base(self) -> np.ndarray:
        """The rig frame (turntable at true angle 0) to the camera frame."""
        return frames.invert(self._rig_from_camera())

    def camera_from_projector(self) -> np.ndarray:
        return frames.invert(self._rig_from_camera()) @ self._rig_from_projector()

    def projector_working_distance_m(self) -> float:
        """Projector centre to target; the distance at which irradiance is ``projector_peak``."""
        return float(np.linalg.norm(self._rig_from_projector()[:3, 3] - self.target()))

    def true_calibration(self) -> RigCalibration:
        return RigCalibration(camera=self.camera_model(), projector=self.projector_model(),
                              camera_from_projector=self.camera_from_projector(),
                              camera_from_base=self.camera_from_base(), source="simulated-truth",
                              projector_gamma=float(self.projector_gamma),
                              stereo=self.stereo_pair() if self.stereo else None)

    # Photometry.
    def sensitivity_e_per_s(self) -> float:
        """Photo-electrons per second for unit relative radiance (albedo x irradiance)."""
        linear = self.reference_level ** (1.0 / self.gamma)
        return linear * self.full_well_e / (0.75 * (1.0 + self.ambient) * self.camera_exposure_s)
