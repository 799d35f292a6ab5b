"""Errors raised by devices.

All are :class:`calibration.ScannerError`, so the command line reports them as
one line with a way out.
"""

from calibration.errors import ScannerError


class DeviceError(ScannerError):
    """A device failed or refused a request."""


class DeviceNotOpenError(DeviceError):
    """A device was used outside its ``with`` block (or before ``open()``)."""


class DeviceTimeoutError(DeviceError):
    """A device did not answer within the allowed time."""
