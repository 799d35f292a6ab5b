"""Building the simulated rig (the ``sim`` backend of the ``scanner.rigs`` entry points)."""

from __future__ import annotations

import dataclasses
import logging
import os

from drivers.rig import Rig
from sim.calibration_operator import attach_operator
from sim.clock import VirtualClock
from sim.devices.camera import SimCamera
from sim.devices.laser import SimLineLaser
from sim.devices.projector import SimProjector
from sim.devices.turntable import SimTurntable
from sim.errors import SimConfigError
from sim.ground_truth import SimGroundTruth
from sim.profiles import profile_config
from sim.render.laser_sheets import true_laser_planes
from sim.render.renderer import Renderer
from sim.rig_config import SimRigConfig
from sim.world.objects import builtin_object
from sim.world.placement import load_object_mesh, place_object
from sim.world.scene import World

log = logging.getLogger(__name__)

_BOOLEANS = {"true": True, "1": True, "yes": True, "on": True, "false": False, "0": False, "no": False,
             "off": False}
_TRIPLES = ("object_albedo",)   # fields that also take "r,g,b"
_OPTIONAL_NUMBERS = ("camera_focus_m", "projector_focus_m")   # None (the default: the target) or metres


def _convert(name: str, value, default):
    """A command-line string (or a TOML value) as the type of the field's ``default``."""
    if isinstance(value, (list, tuple)) and isinstance(default, tuple):
        return tuple(float(v) for v in value)
    if not isinstance(value, str):
        return value
    text = value.strip()
    if isinstance(default, bool):
        if text.lower() not in _BOOLEANS:
            raise SimConfigError(f"sim rig option {name}={value!r} is not a boolean; "
                                 f"give {name}=true or {name}=false")
        return _BOOLEANS[text.lower()]
    try:
        if isinstance(default, tuple):
            return tuple(float(v) for v in text.split(","))
        if name in _OPTIONAL_NUMBERS:
            return None if text.lower() in ("", "none") else float(text)
        if isinstance(default, (int, float)):
            return (tuple(float(v) for v in text.split(",")) if name in _TRIPLES and "," in text
                    else type(default)(text))
    except ValueError:
        example = ",".join(str(v) for v in default) if isinstance(default, tuple) else default
        raise SimConfigError(f"sim rig option {name}={value!r} is not a number; "
                             f"give e.g. {name}={example}") from None
    return value


def _with_overrides(config: SimRigConfig, overrides: dict) -> SimRigConfig:
    """``config`` with fields replaced; numbers given as strings (from a command line) are converted."""
    if not overrides:
        return config
    names = {f.name for f in dataclasses.fields(SimRigConfig)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise SimConfigError(f"unknown option(s) {', '.join(unknown)} for the sim rig; "
                             f"valid options: {', '.join(sorted(names))}")
    values = {name: _convert(name, value, getattr(config, name)) for name, value in overrides.items()}
    try:
        return dataclasses.replace(config, **values)
    except (TypeError, ValueError) as e:
        raise SimConfigError(f"bad option for the sim rig: {e}") from None


def open_simulated_rig(*, object_path: str | os.PathLike | None = None, up: str = "z", seed: int = 0,
                       camera_width: int | None = None, config: SimRigConfig | None = None,
                       serial_name: str | None = None, profile: str | None = None, **overrides) -> Rig:
    """A simulated structured-light turntable rig (devices not yet opened).

    Parameters
    ----------
    object_path : path-like, optional
        A .ply, .obj or .stl mesh in metres; the built-in vase when omitted.
    up : {"z", "y"}
        The mesh's up axis.
    seed : int
        Seeds sensor noise and turntable errors; equal seeds give identical runs.
    serial_name : str, optional
        Also make this world reachable by the emulated serial boards as
        ``sim-horus://NAME`` / ``sim-fabscan://NAME`` (:mod:`sim.firmware`), so a
        real Horus or FabScan driver turns this rig's platform and lasers.
    camera_width : int, optional
        Render the camera at this width (same optics, e.g. 320 for tests).
    config : SimRigConfig, optional
        The rig design; defaults to :class:`SimRigConfig` () (the ideal rig).
    profile : {"ideal", "realistic", "harsh"}, optional
        A rig profile (:mod:`sim.profiles`): its realism values over ``config``, before
        ``overrides`` (also accepted as the override ``rig_profile``).
    **overrides
        Fields of :class:`SimRigConfig` to change (e.g. ``ambient=0.1``, ``stereo=True`` for a
        second camera ``rig.cameras["right"]``, ``camera_colour=True``, ``object_specular=0.8``).
        Strings (from a command line) are converted to the field's type: numbers, booleans
        (true/false/1/0/yes/no) and ``r,g,b`` triples (e.g. ``object_albedo=0.8,0.3,0.2``).

    Returns
    -------
    Rig
        ``calibration`` is the true calibration standing in for a factory
        calibration; ``ground_truth`` is a :class:`SimGroundTruth`.

    Raises
    ------
    SimObjectError
        The object mesh cannot be loaded or does not fit the working volume.
    SimConfigError
        An override is not a field of :class:`SimRigConfig` or has a bad value.
    """
    profile = overrides.pop("rig_profile", profile)
    if profile is not None:
        try:
            config = profile_config(str(profile), config)
        except ValueError as e:
            raise SimConfigError(str(e)) from None
    config = _with_overrides(config or SimRigConfig(), overrides)
    if not (isinstance(seed, int) and seed >= 0):
        raise SimConfigError(f"seed must be a non-negative integer, got {seed!r}")
    if camera_width is not None:
        if int(camera_width) < 16:
            raise SimConfigError(f"camera_width must be at least 16 pixels, got {camera_width}")
        config = config.scaled(int(camera_width))
    if object_path is None:
        vertices, triangles = builtin_object()
    else:
        vertices, triangles = load_object_mesh(object_path)
    vertices, triangles, object_from_input = place_object(
        vertices, triangles, up=up, working_radius_m=config.working_radius_m,
        working_height_m=config.working_height_m,
        source=None if object_path is None else str(object_path))
    world = World(vertices, triangles, config)
    clock = VirtualClock()
    if serial_name is not None:
        import sim.firmware
        sim.firmware.register_world(str(serial_name), world, clock, seed=seed)
    renderer = Renderer(world)
    turntable = SimTurntable(world, clock, seed=seed)
    camera = SimCamera(renderer, clock, seed=seed, exposure_s=config.camera_exposure_s,
                       gain=config.camera_gain)
    cameras, renderers = {}, {"camera": renderer}
    if config.stereo:
        renderers["right"] = Renderer(world, camera_model=config.camera_lens(),
                                      rig_from_camera=config.rig_from_camera("right"), noise_stream=3)
        cameras["right"] = SimCamera(renderers["right"], clock, seed=seed, exposure_s=config.camera_exposure_s,
                                     gain=config.camera_gain, name="SimCamera-right")
    description = {
        "backend": "sim",
        "object": "builtin vase" if object_path is None else str(object_path),
        "object_triangles": len(triangles),
        "seed": int(seed),
        "camera": f"{renderer.camera.width}x{renderer.camera.height}",
        "projector": f"{config.projector_width}x{config.projector_height}",
        "cameras": ["camera", *cameras],
        # What a rig file states about the hardware (a datasheet's figures, not ground truth):
        "working_radius_m": config.working_radius_m,
        "working_height_m": config.working_height_m,
        "turntable_repeatability_deg": config.angle_error_std_deg,
        # How fast it captures (a rig file's [timing] section; the simulator shows one pattern a frame).
        "timing": {"projector_rate_hz": 60.0, "projector_latency_s": config.projector_latency_s,
                   "turntable_speed_deg_s": config.turntable_speed_deg_s,
                   "turntable_settle_s": config.turntable_settle_s},
    }
    if profile is not None:
        description["rig_profile"] = str(profile)
    log.info("simulated rig: %s", description)
    laser = SimLineLaser(world, seed=seed)
    world.true_laser_planes = true_laser_planes(config, laser.config)
    calibration = config.true_calibration()
    calibration.laser_planes = list(world.true_laser_planes)
    rig = Rig(camera=camera, projector=SimProjector(world, clock, seed=seed), turntable=turntable,
              laser=laser, calibration=calibration,
              ground_truth=SimGroundTruth(world, renderer, turntable, object_from_input, renderers=renderers),
              description=description, cameras=cameras)
    return attach_operator(rig, world, seed=seed)   # moves the simulated calibration board
