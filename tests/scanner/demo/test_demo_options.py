"""Demo options that are wrong are refused before anything is written, so the corrected command runs."""

import pytest

from calibration.errors import ScannerError
from scanner.demo.run import DemoOptions, run_demo


@pytest.mark.parametrize("field,value,needle", [
    ("rig_options", {"ambiant": "0.3"}, "ambiant"),
    ("method_options", {"subpixels": "false"}, "subpixels"),
])
def test_a_mistyped_option_leaves_no_demo_json(tmp_path, field, value, needle):
    out = tmp_path / "demo"
    options = DemoOptions(out_dir=out, views=3, camera_width=160, progress=False, true_calibration=True,
                          **{field: value})
    with pytest.raises(ScannerError, match=needle):
        run_demo(options)
    assert not (out / "demo.json").exists()
