"""Reconstruction: decoding, triangulation, range scans, registration, fusion, meshing, sessions and the CLI.

This package sits on top: it imports :mod:`calibration` and the device
interfaces of :mod:`drivers`, never :mod:`sim` (simulated devices are found by
name through :mod:`drivers.registry`).
"""

__version__ = "0.1.0"
