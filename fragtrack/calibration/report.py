"""The calibration report: one plain mapping (YAML/JSON types) of every quality figure."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from fragtrack.calibration.intrinsics import IntrinsicCalibration
from fragtrack.calibration.rig import RigCalibration

REPORT_SCHEMA_VERSION = 1


def _plain(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


def calibration_report(
    intrinsics: Mapping[str, IntrinsicCalibration],
    rig: RigCalibration | Mapping[str, RigCalibration] | None = None,
    *,
    sources: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Report mapping.

    Parameters
    ----------
    intrinsics : mapping of camera id to IntrinsicCalibration
        Per camera: per-view errors, rejected views, σ0, parameter std, object-point RMS.
    rig : RigCalibration or mapping of camera id to RigCalibration, optional
        Rig orientation (of each camera against camera 0): method, epipolar residuals (px),
        reprojection RMS, scale check.
    sources : mapping, optional
        Where the inputs came from (file lists, experiment), copied into the report.
    """
    report: dict[str, Any] = {"schema_version": REPORT_SCHEMA_VERSION}
    if sources:
        report["sources"] = _plain(sources)
    report["cameras"] = {cid: _plain(result.to_dict()) for cid, result in intrinsics.items()}
    if isinstance(rig, RigCalibration):
        report["rig"] = _plain(rig.to_dict())
    elif rig is not None:
        report["rig"] = {cid: _plain(result.to_dict()) for cid, result in rig.items()}
    return report
