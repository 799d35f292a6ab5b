"""The real desktop-turntable capture, end to end: ``scanner import`` then ``scanner reconstruct``, one closed mesh.

320 frames of a webcam (640x480) watching a green line laser sweep a figure on a stepper
turntable (github srv/desktop_3d_scanner). The camera, the laser plane and the turntable axis
are estimated here from the capture's own calibration images (40 of its 121 laser views, to keep
the test short); nothing of that project's ``stored_calib`` is used but as a comparison.

The figures pinned below were measured with this very configuration (``benchmarks/
real_laser_turntable.py --laser-views 40 --voxel-mm 1``, the voxel ``scanner import`` suggests);
each bound is about twice the measurement.

Half a turn: one laser and one camera see almost every surface point once per revolution (lit
by the sheet where it is in front of the axis), so range scans half a turn apart share almost
no surface (0.14% of their points, upward faces on the top of the head): on the object that
agreement is a figure of a few hundred points. What every view sees is the platform: the markers
the object leaves visible in the scan frames (frames the calibration did not use; those showing
three markers) put their corners in the turntable frame through the calibrated axis and the
reported angles, then registration's correction of the nearest range scan; frames half a turn
apart agree to 0.63 mm (median; 0.65 mm before registration), 2.1 mm (90th percentile), against
0.23 / 0.74 mm one step apart (one marker pose's noise); the spread is mostly around the axis
(the stepper's angles drift by +-0.3 deg over the turn, which registration between neighbouring
sectors cannot see).
Skipped when ``../shared/data`` is absent.
"""

from __future__ import annotations

import hashlib
import json

import pytest

from scanner.importers import import_capture
from scanner.sessions.consistency import self_consistency
from scanner.sessions.folder import Session
from scanner.sessions.reconstruct import default_options, reconstruct_session, registration_options
from tests.paths import SHARED_DATA

DATA = SHARED_DATA / "laser" / "desktop_turntable"
pytestmark = [pytest.mark.skipif(not DATA.is_dir(), reason="real data folder ../shared/data/laser absent"),
              pytest.mark.slow]


#: The module's reconstruction (its registration's corrections), beside what ``imported`` returns.
RECONSTRUCTION: list = []


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    out = tmp_path_factory.mktemp("desktop") / "session"
    result = import_capture(DATA, out, options={"laser_views": "40"})
    session = Session(out)
    assert default_options(session).voxel_m == 0.001          # the voxel the import suggests (1.5 px at the axis)
    RECONSTRUCTION.append(reconstruct_session(session, progress=False))
    return result, session, self_consistency(out)


def test_the_capture_calibrates_with_this_projects_estimators(imported):
    _, session, _ = imported
    q = session.calibration.quality
    assert q["camera"]["rms_px"] < 0.28 and q["camera"]["views_used"] >= 25            # 0.140 px, 27 views
    diff = json.loads((session.path / "import.json").read_text())["stored_calibration_difference"]
    assert all(abs(v) < 0.25 for v in diff["calibration4.yaml"].values())             # fx +0.11%, cy +0.03%
    assert q["laser"][0]["residual_mm"] < 0.8 and q["laser"][0]["views"] >= 20        # 0.39 mm, 28 views
    tt = q["turntable"]
    assert tt["sense"] == "counter-clockwise"
    assert tt["residual_rms_mm"] < 0.3 and tt["platform_normal_angle_deg"] < 0.15     # 0.141 mm, 0.054 deg
    assert 0.98 < tt["scale_factor"] < 1.005                                          # markers 29.8 of 30 mm


def test_the_axis_holds_on_the_scan_frames_markers(imported):
    check = imported[1].calibration.quality["turntable"]["check_on_scan_frames"]
    assert check["frames_with_markers"] > 110                              # 144 of 320 show three markers
    half, step = check["half_turn"], check["adjacent"]
    assert half["pairs"] > 40 and half["median_mm"] < 1.3 and half["p90_mm"] < 4.3    # 57 pairs: 0.66 / 2.13 mm
    assert step["median_mm"] < 0.5 and step["p90_mm"] < 1.5                           # 0.23 / 0.74 mm
    assert half["radial_mad_mm"] < 0.4 and half["tangential_mad_mm"] < 1.0            # 0.20 / 0.48 mm


def test_markers_half_a_turn_apart_agree_within_a_millimetre_after_registration(imported):
    markers = imported[2]["markers_half_turn"]
    assert markers["frames_with_markers"] > 110                                        # 144
    before, after = markers["turntable"], markers["registered"]
    assert after["pairs"] > 40 and after["corners"] > 300                              # 57 pairs, 456 corners
    assert after["median_mm"] < 1.0 and after["p90_mm"] < 4.2                          # 0.63 / 2.09 mm
    assert after["median_mm"] < 1.1 * before["median_mm"]                              # 0.65 mm before
    assert after["radial_mad_mm"] < 0.4 and after["tangential_mad_mm"] < 0.9           # 0.19 / 0.45 mm
    assert after["vertical_mad_mm"] < 2 * 0.18                                         # the README's 0.18 mm


def test_one_closed_mesh_and_what_was_made_up(imported):
    _, _, figures = imported
    mesh = figures["mesh"]
    # One closed surface of genus 0 (scanner/fusion/topology: Euler characteristic 2 on one piece).
    assert mesh["watertight"] and mesh["components"] == 1
    assert mesh["euler_characteristic"] == 2 and mesh["genus"] == 0
    assert 200e-6 < mesh["volume_m3"] < 300e-6                                         # 248 cm^3
    assert 33_000 < mesh["triangles"] < 135_000                                        # 67,302
    assert figures["points"] > 60_000                                                  # 125,775
    made_up = figures["unsupported"]
    # The underside of the block is the closure on the platform (44 cm^2); elsewhere 4.5 cm^2 of fills.
    assert 30 < made_up["on_platform_cm2"] < 60 and made_up["elsewhere_cm2"] < 9
    assert made_up["share"] < 0.3                                                      # 16%


def test_views_half_a_turn_apart_share_almost_no_surface(imported):
    _, _, figures = imported
    for poses in ("turntable", "registered"):
        half = figures["half_turn"][poses]
        assert half["pairs"] == 8 and half["overlap_fraction"] < 0.003                 # 0.14%
        assert half["median_mm"] < 0.3 and half["p90_mm"] < 4.7                        # 0.13-0.14 / 2.3 mm
        far = figures["far_views_90deg"][poses]
        assert far["median_mm"] < 1.15 and far["p90_mm"] < 6.8                         # 0.57 / 3.4 mm
        assert far["overlap_fraction"] < 2 * 0.0019                                    # the README's 0.19%


def test_frames_are_the_sources_bytes(imported):
    _, session, _ = imported
    for k in (0, 159, 319):
        rec = session.read_record(k)
        src = DATA / "scan_frames" / f"step_num{k + 1}.jpg"
        assert rec.frames[0].sha256 == hashlib.sha256(src.read_bytes()).hexdigest()
        assert rec.angle_deg == pytest.approx(1.125 * k)


def test_the_turntable_prior_is_the_calibrations_and_icp_moves_the_sectors_little(imported):
    # The README's registration row: the prior from the calibration, 1.01 deg about the axis (the
    # markers' angle scatter, 0.72 deg), 0.08 deg tilt and 0.2 mm from the axis fit's 0.14 mm residual;
    # ICP between the 16 laser sectors moves them by at most 0.09 deg / 0.17 mm. Pinned within 2x.
    _, session, _ = imported
    assert 0.36 < session.calibration.quality["turntable"]["angle_error_rms_deg"] < 1.44
    prior = registration_options(session)
    assert 0.5 < prior.turntable_sigma_deg < 2.0
    assert 0.04 < prior.turntable_tilt_sigma_deg < 0.16 and 0.1e-3 < prior.turntable_sigma_m < 0.4e-3
    views = RECONSTRUCTION[0].registration.views
    assert len(views) == 16
    assert max(v.angle_deg for v in views) < 2 * 0.09 and max(v.translation_mm for v in views) < 2 * 0.17
