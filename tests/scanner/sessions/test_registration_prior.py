"""The pose refinement's turntable prior comes from the rig's calibration and rig file, never from the simulator."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from scanner.registration.turntable_prior import turntable_prior
from scanner.sessions.reconstruct import registration_options
from scanner.sessions.start import start_scan
from tests.scanner.sessions.test_session import write_rig


def test_two_rigs_whose_simulator_sigmas_differ_get_the_same_registration_options(tmp_path):
    options = []
    for k, (sigma, backlash) in enumerate([(0.01, 0.0), (0.5, 0.3)]):
        folder = tmp_path / f"rig{k}"
        folder.mkdir()
        rig = write_rig(folder, views=2, extra=f"[sim.options]\nangle_error_std_deg = {sigma}\nbacklash_deg = {backlash}")
        session = start_scan(rig, tmp_path / f"S{k}", progress=False).session
        assert session.manifest.turntable_repeatability_deg is None      # not the simulator's figure
        options.append(registration_options(session))
    assert options[0] == options[1]


def test_prior_from_the_calibration_quality_and_step():
    quality = {"turntable": {"angle_error_rms_deg": 0.05, "residual_rms_mm": 0.05}}
    p = turntable_prior(quality, step_deg=360 / 3200)
    step_sigma = 360 / 3200 / np.sqrt(12)
    assert p.turntable_sigma_deg == pytest.approx(np.sqrt(2) * np.hypot(0.05, step_sigma))
    assert p.turntable_sigma_m == pytest.approx(2e-4)                      # floored
    assert p.turntable_tilt_sigma_deg == pytest.approx(np.degrees(np.arctan(5e-5 / 0.1)))
    assert "calibration angle scatter" in p.source and "step" in p.source
    worse = turntable_prior({"turntable": {"angle_error_rms_deg": 0.3, "residual_rms_mm": 1.0}})
    assert worse.turntable_sigma_deg > p.turntable_sigma_deg and worse.turntable_sigma_m == pytest.approx(1e-3)
    stated = turntable_prior({}, repeatability_deg=0.1)
    assert stated.turntable_sigma_deg == pytest.approx(np.sqrt(2) * 0.1) and "rig file" in stated.source
    none = turntable_prior(None)
    assert "defaults" in none.source
    assert dataclasses.asdict(none.options())["turntable_sigma_deg"] == none.turntable_sigma_deg


def test_a_method_overrides_registration_options_for_its_scans_only():
    from types import SimpleNamespace

    from scanner.methods.active_stereo import ActiveStereoMethod

    def options(method):
        manifest = SimpleNamespace(method=method, devices={}, turntable_repeatability_deg=None)
        return registration_options(SimpleNamespace(manifest=manifest), SimpleNamespace(quality={}))

    gray, stereo = options("gray"), options("active-stereo")
    assert gray == turntable_prior({}).options()                       # the other methods: unchanged
    assert ActiveStereoMethod.registration_overrides
    for name, value in ActiveStereoMethod.registration_overrides.items():
        assert getattr(stereo, name) == value != getattr(gray, name)
    assert dataclasses.replace(stereo, **{k: getattr(gray, k) for k in ActiveStereoMethod.registration_overrides}) == gray
