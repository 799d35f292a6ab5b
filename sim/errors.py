"""Errors of the simulator that a user can act on."""

from calibration.errors import ScannerError


class SimObjectError(ScannerError):
    """The object mesh given to the simulator cannot be used (missing, unreadable, wrong size, ...)."""


class SimConfigError(ScannerError):
    """An option of the simulated rig is unknown or out of range."""
