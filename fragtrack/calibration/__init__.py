"""Camera and rig calibration (issue 3): intrinsics from boards, rig from spheres or boards.

Compute only: functions take arrays and records and return records; files are read and written
by :mod:`fragtrack.io.calibration_report` and the ``fragtrack calibrate`` command.
"""

from fragtrack.calibration.boards import detect_board, parse_board
from fragtrack.calibration.intrinsics import IntrinsicCalibration, calibrate_intrinsics
from fragtrack.calibration.rig import RigCalibration, calibrate_rig_from_spheres
from fragtrack.calibration.rig_boards import calibrate_rig_from_boards
from fragtrack.calibration.spheres import SphereObservation, detect_spheres

__all__ = [
    "IntrinsicCalibration",
    "RigCalibration",
    "SphereObservation",
    "calibrate_intrinsics",
    "calibrate_rig_from_boards",
    "calibrate_rig_from_spheres",
    "detect_board",
    "detect_spheres",
    "parse_board",
]
