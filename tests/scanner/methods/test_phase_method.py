"""The phase-shifting scan method plug-in: stations, patterns and range scans against the simulator's truth."""

import numpy as np
import pytest

from calibration.errors import ScannerError
from drivers.registry import open_rig
from scanner.decoding.phase_shift import phase_shift_sequence
from scanner.demo.run import DemoOptions, run_demo
from scanner.geometry.working_volume import WorkingVolume
from scanner.methods import ScanPlan, StationFrames, get_method, method_names
from scanner.methods.phase import PhaseOptions, PhaseShiftMethod


class _Reader:
    """An in-memory session: frames by station and name."""

    def __init__(self, projector_size, stations):
        self.projector_size = projector_size
        self._stations = stations            # index -> (angle, {name: frame})

    def captured_stations(self):
        return [StationFrames(i, a, tuple(frames)) for i, (a, frames) in sorted(self._stations.items())]

    def load_frames(self, index, names):
        frames = self._stations[index][1]
        return np.stack([frames[n] for n in names])


def test_registry_and_options():
    assert "phase" in method_names()
    m = get_method("phase", {"unwrapping": "temporal", "steps": "6", "period_px": "12"})
    assert isinstance(m, PhaseShiftMethod)
    assert m.options == PhaseOptions(unwrapping="temporal", steps=6, period_px=12.0)
    assert set(m.options_dict(capture_only=True)) == set(PhaseShiftMethod.capture_options)
    with pytest.raises(ScannerError, match="even integer period"):
        get_method("phase", {"period_px": "7"})


def test_stations_hold_every_pattern_at_each_exposure():
    method = get_method("phase")
    size = (64, 48)
    seq = phase_shift_sequence(*size)
    stations = method.stations(ScanPlan.evenly(3), projector_size=size)
    assert [f.pattern for f in stations[0].frames] == [s.name for s in seq.specs]
    for i, spec in enumerate(seq.specs):
        assert np.array_equal(method.pattern_image(spec.name, size), seq.image(i))
    hdr = method.stations(ScanPlan.evenly(2, exposures_s=(0.01, 0.04)), projector_size=size)
    assert len(hdr[0].frames) == 2 * len(seq) and len({f.name for f in hdr[0].frames}) == 2 * len(seq)
    assert {f.exposure_s for f in hdr[0].frames} == {0.01, 0.04}
    with pytest.raises(ScannerError, match="needs a projector"):
        method.stations(ScanPlan.evenly(1), projector_size=None)
    with pytest.raises(ScannerError, match="no pattern"):
        method.pattern_image("col_p9_s0", size)


@pytest.mark.parametrize("exposures_s", [(), (0.01, 0.04)])
def test_range_scan_matches_the_true_surface(exposures_s):
    method = get_method("phase")
    rig = open_rig("sim", camera_width=192, seed=1)
    with rig:
        size = rig.projector.resolution
        (station,) = method.stations(ScanPlan.evenly(1, exposures_s=exposures_s), projector_size=size)
        frames = {}
        for spec in station.frames:
            if spec.exposure_s is not None:
                rig.camera.exposure_s = spec.exposure_s
            rig.projector.show(method.pattern_image(spec.pattern, size))
            frames[spec.name] = rig.camera.capture().image
        truth = rig.ground_truth.depth_map()
        on_object = rig.ground_truth.object_mask()
        calibration = rig.calibration
    reader = _Reader(size, {0: (0.0, frames)})
    (result,) = list(method.range_scans(reader, calibration, volume=WorkingVolume()))
    scan = result.scan
    # The working volume crops the platform away: compare with the object's pixels.
    assert result.label == "station_000" and scan.count > 0.8 * on_object.sum()
    z = scan.points[..., 2][scan.valid]
    err = np.abs(z - truth[scan.valid])
    assert np.median(err) < 5e-4 and np.mean(err > 5e-3) < 0.01


@pytest.mark.slow
def test_phase_demo_end_to_end(tmp_path):
    report = run_demo(DemoOptions(out_dir=tmp_path, methods=("phase",), views=4, camera_width=160, seed=1,
                                  method_options={"period_px": 16}, true_calibration=True, progress=False,
                                  rig_profile="ideal"))
    assert report["method"] == "phase" and report["methods"]["phase"]["method_options"]["period_px"] == 16
    assert all(n > 0 for n in report["points"]["per_scan"])
    assert (tmp_path / "mesh.ply").stat().st_size > 0
    # A 160-pixel camera and four views are coarse; the surface found must still lie on the object.
    assert report["accuracy"]["relative_to_diagonal"]["accuracy_median"] < 0.01
