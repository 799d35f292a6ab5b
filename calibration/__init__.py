"""Models and geometry shared by every other package.

The lowest layer of the distribution: camera and projector models, rigid
transforms and the named coordinate frames (see :mod:`calibration.frames`), the
rig calibration and its file format, and the error base class the command line
reports. It depends only on numpy, scipy and OpenCV.
"""

from calibration.camera_model import CameraModel
from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration

__all__ = ["CameraModel", "RigCalibration", "ScannerError"]
