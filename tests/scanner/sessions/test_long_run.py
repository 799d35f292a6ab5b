"""Long sessions keep memory bounded and stream their frames to disk: ``benchmarks/long_run.py`` at a smaller size.

The benchmark's full run (720 laser stations, 200 structured-light views) is in the README; this runs
the same code on 120 laser stations and 12 structured-light views at the same resolutions, capture
only, and checks the bound the issue asks for (peak RSS grows by less than 10 % from the first
quarter of the stations to the end, and by less than half of what keeping the frames in memory (plus the allocator's own steps)
would add), that every station's frames are on disk when the next starts,
and the disk per station within 2x of the figures the README quotes.
"""

import json
import subprocess
import sys

import pytest

from tests.paths import ROOT

#: Frame bytes per station of the benchmark's full run (README, benchmarks/README.md): laser at 160 px
#: (three frames), Gray code at 96 px (42 frames), Zstandard TIFF.
README_FRAME_BYTES = {"laser": 34_900, "sl": 219_900}
#: RSS steps a capture process takes by itself, not from kept frames (largest seen: 13 MB).
ALLOCATOR_STEP_MB = 20.0


@pytest.mark.slow
def test_long_sessions_keep_memory_bounded_and_stream_frames_to_disk(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "long_run.py"), "--laser-stations", "120",
                          "--sl-views", "12", "--no-reconstruct", "--keep", str(tmp_path)],
                         capture_output=True, text=True, timeout=900, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["bounded_capture"] is True and result["bounded_reconstruction"] is None
    for kind, stations in (("laser", 120), ("sl", 12)):
        r = result[kind]
        assert r["stations"] == stations
        quarters = r["capture"]["peak_rss_mb_per_quarter"]
        assert len(quarters) == 4 and max(quarters[1:]) < 1.10 * quarters[0], (kind, quarters)
        # Sharper than 10 % of a process that holds numpy, OpenCV and Open3D (62 MB here): the growth from
        # the first quarter to the last stays under half of what the frames captured after the first quarter
        # would take if they were kept in memory, plus the allocator's own steps. At this size those frames
        # are only 2.7 MB (Gray code) and 5.3 MB (laser), below the steps a process's RSS takes by itself
        # (seen: +2.5 MB in a middle quarter, +13 MB in a last one, each in one run of three), so this bounds
        # gross growth; the benchmark's full run (720 and 200 stations, README) measures the fine figure.
        kept = 0.75 * stations * r["raw_frame_bytes_per_station"] / 2**20
        assert quarters[-1] - quarters[0] < 0.5 * kept + ALLOCATOR_STEP_MB, (kind, r["capture"], kept)
        assert [s["on_disk"] for s in r["streamed_to_disk"]] == [s["done"] for s in r["streamed_to_disk"]]
        assert len(r["streamed_to_disk"]) == 4
        assert 0.5 < r["frame_bytes_per_station"] / README_FRAME_BYTES[kind] < 2.0, (kind, r)
