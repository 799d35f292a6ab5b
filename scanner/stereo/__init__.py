"""Two-view stereo matching: a rectified pair in, a disparity map with a confidence out.

The matchers, selectable by name (:data:`MATCHERS`, imported only when used):

============  ===============================================================================
``sgm``       semi-global matching over a census + gradient cost, 8 or 16 paths, left-right
              check, sub-pixel, speckle removal, confidence, hole filling (the default)
``block``     window matching: SAD, SSD, NCC or census, winner-take-all
``dp``        scanline dynamic programming with an occlusion cost, in both directions
``graphcut``  alpha-expansion graph cuts (PyMaxflow), for small images and as the reference
``sgbm``      OpenCV's StereoSGBM, the baseline
============  ===============================================================================

:mod:`scanner.stereo.spacetime` matches sequences of pairs under changing projected light.
Conventions are in :mod:`scanner.stereo.disparity`; range scans from disparities are in
:mod:`scanner.geometry.disparity_scan`.
"""

from __future__ import annotations

import dataclasses
import importlib
from typing import Any

from calibration.errors import ScannerError
from scanner.stereo.disparity import DisparityMap

#: Matcher name -> (module, options class name).
MATCHERS: dict[str, tuple[str, str]] = {
    "sgm": ("scanner.stereo.sgm", "SGMOptions"),
    "block": ("scanner.stereo.block", "BlockOptions"),
    "dp": ("scanner.stereo.dp", "DPOptions"),
    "graphcut": ("scanner.stereo.graphcut", "GraphCutOptions"),
    "sgbm": ("scanner.stereo.sgbm", "SGBMOptions"),
}
DEFAULT = "sgm"


def matcher_names() -> list[str]:
    return list(MATCHERS)


def _module(name: str):
    if name not in MATCHERS:
        raise ScannerError(f"unknown stereo matcher {name!r}; valid: {', '.join(MATCHERS)}")
    return importlib.import_module(MATCHERS[name][0])


def options_class(name: str) -> type:
    """The frozen dataclass of matcher ``name``'s options."""
    return getattr(_module(name), MATCHERS[name][1])


def make_options(name: str, values: dict[str, Any] | None = None):
    """Matcher ``name``'s options with typed ``values`` replacing defaults."""
    cls = options_class(name)
    values = dict(values or {})
    unknown = sorted(set(values) - {f.name for f in dataclasses.fields(cls)})
    if unknown:
        raise ScannerError(f"unknown option(s) {', '.join(unknown)} for the {name} matcher; valid: "
                           f"{', '.join(f.name for f in dataclasses.fields(cls))}")
    try:
        return cls(**values)
    except (TypeError, ValueError) as e:
        raise ScannerError(f"bad option for the {name} matcher: {e}") from None


def match(left, right, *, method: str = DEFAULT, min_disp: int = 0, max_disp: int = 64,
          options: Any = None) -> DisparityMap:
    """Match a rectified pair with matcher ``method`` (``options``: its options object, a dict, or None)."""
    module = _module(method)
    if options is None or isinstance(options, dict):
        options = make_options(method, options)
    return module.match(left, right, min_disp=min_disp, max_disp=max_disp, options=options)


__all__ = ["DEFAULT", "MATCHERS", "DisparityMap", "make_options", "match", "matcher_names", "options_class"]
