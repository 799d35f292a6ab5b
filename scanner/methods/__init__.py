"""Scan methods as plug-ins, by name.

Each method is a :class:`~scanner.methods.base.ScanMethod` subclass in its own
module; adding one is one line in ``METHODS`` (``"name": "module:Class"``,
imported only when used).
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any

from calibration.errors import ScannerError
from scanner.methods.base import (
    DeviceNeeds,
    FrameSpec,
    MethodScan,
    ScanMethod,
    ScanPlan,
    SessionReader,
    Station,
    StationFrames,
)

#: Method name -> "module:Class" (modules under scanner.methods).
METHODS: dict[str, str] = {
    "gray": "scanner.methods.gray:GrayCodeMethod",
    "laser": "scanner.methods.laser:LaserLineMethod",
    "colour": "scanner.methods.colour:ColourStripeMethod",
    "phase": "scanner.methods.phase:PhaseShiftMethod",
    "active-stereo": "scanner.methods.active_stereo:ActiveStereoMethod",
    "sl-stereo": "scanner.methods.sl_stereo:StructuredLightStereoMethod",
}


def method_names() -> list[str]:
    return sorted(METHODS)


def method_class(name: str) -> type[ScanMethod]:
    if name not in METHODS:
        raise ScannerError(f"unknown scan method {name!r}; valid methods: {', '.join(method_names())}")
    module, _, cls = METHODS[name].partition(":")
    return getattr(importlib.import_module(module), cls)


def get_method(name: str, options: Mapping[str, Any] | None = None) -> ScanMethod:
    """The method ``name`` with ``options`` (typed values or strings) replacing its defaults."""
    return method_class(name).with_options(options)


__all__ = [
    "METHODS",
    "DeviceNeeds",
    "FrameSpec",
    "MethodScan",
    "ScanMethod",
    "ScanPlan",
    "SessionReader",
    "Station",
    "StationFrames",
    "get_method",
    "method_class",
    "method_names",
]
