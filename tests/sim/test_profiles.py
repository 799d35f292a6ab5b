"""Rig profiles: ideal is the default design, each profile a set of the design's values, all usable."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from calibration import frames
from sim.errors import SimConfigError
from sim.profiles import PROFILES, profile_config
from sim.rig import open_simulated_rig
from sim.rig_config import SimRigConfig
from tests.sim.test_sim_rig_config import _working_volume


def test_ideal_is_the_default_design_and_every_profile_value_is_a_field():
    assert profile_config("ideal") == SimRigConfig()
    fields = {f.name for f in dataclasses.fields(SimRigConfig)}
    for name, values in PROFILES.items():
        assert set(values) <= fields, name
        profile_config(name)                              # valid values
    with pytest.raises(ValueError, match="unknown rig profile 'rough'"):
        profile_config("rough")


@pytest.mark.parametrize("name", ["realistic", "harsh"])
def test_the_working_volume_stays_in_view_of_camera_and_projector(name):
    cfg = profile_config(name)
    pts = _working_volume(cfg)
    uv, z = cfg.camera_lens().project(frames.apply(cfg.camera_from_base(), pts))
    assert (z > 0).all() and (uv >= 0).all() and (uv[:, 0] < cfg.camera_width).all()
    projector_from_base = frames.invert(cfg.camera_from_projector()) @ cfg.camera_from_base()
    uv, z = cfg.projector_lens().project(frames.apply(projector_from_base, pts))
    assert (z > 0).all() and (uv.min(axis=0) > 0).all() and (uv.max(axis=0) < [1024, 768]).all()


def test_profile_by_argument_or_option_and_settings_on_top():
    rig = open_simulated_rig(camera_width=64, profile="harsh", turntable_wobble_deg="0.01",
                             camera_prism="0,0,0,0.001")
    cfg = rig.ground_truth._world.config
    assert cfg.camera_f_number == PROFILES["harsh"]["camera_f_number"] and cfg.turntable_wobble_deg == 0.01
    assert cfg.camera_prism == (0.0, 0.0, 0.0, 0.001) and rig.description["rig_profile"] == "harsh"
    assert open_simulated_rig(camera_width=64, rig_profile="realistic").description["rig_profile"] == "realistic"
    with pytest.raises(SimConfigError, match="unknown rig profile"):
        open_simulated_rig(camera_width=64, profile="rough")
    with pytest.raises(SimConfigError, match="camera_prism=.*not a number"):
        open_simulated_rig(camera_width=64, camera_prism="a,b")


def test_the_true_calibration_is_the_best_fit_and_the_response_its_best_gamma():
    cal = profile_config("realistic").scaled(320).true_calibration()
    assert cal.camera.rms_px > 0.0 and cal.projector.rms_px > 0.0         # the fits' own residuals
    assert 1.9 < cal.projector_gamma < 2.3                                 # sRGB's exponent 2.4 ~ a 2.1 power
    assert SimRigConfig().true_calibration().camera.rms_px is None


@pytest.mark.parametrize("name, frames_", [("realistic", 1), ("harsh", 2)])
def test_projector_latency_is_measured_on_the_profiles(name, frames_):
    from scanner.rig_calibration.projector_latency import measure_latency

    with open_simulated_rig(camera_width=64, profile=name, seed=1) as rig:
        result = measure_latency(rig.camera, rig.projector, cycles=2, max_frames=6)
    assert result.frames == frames_
    assert np.isfinite(result.contrast) and result.contrast > 10
