"""Tables as CSV: the column names carry their units (``x_mm``, ``t_s``, ``mass_g``), so the
header says them and no units row is needed.

A list column (a detection's flattened contour ``[u0, v0, u1, v1, ...]``) becomes one field of
space-separated numbers; missing numbers are empty fields, as spreadsheets expect.
"""

from __future__ import annotations

import io

import numpy as np
import pandas as pd


def _joined(value: object) -> str:
    if value is None:
        return ""
    array = np.asarray(value, dtype=np.float64).reshape(-1)
    return " ".join(f"{number:.6g}" for number in array)


def table_csv(frame: pd.DataFrame) -> bytes:
    """The table as UTF-8 CSV bytes (header row of column names, one row per table row)."""
    out = frame.copy()
    for name in out.columns:
        if out[name].dtype == object and any(
            isinstance(value, list | tuple | np.ndarray) for value in out[name]
        ):
            out[name] = [_joined(value) for value in out[name]]
    buffer = io.StringIO()
    out.to_csv(buffer, index=False, lineterminator="\n", float_format="%.10g")
    return buffer.getvalue().encode("utf-8")
