"""Velocity, acceleration, interval averages and kinetic energy of tracked fragments.

* :func:`smooth_tracks`: per track and frame, a local least-squares polynomial in time (degree
  ``polyorder``, default 2, which is exact for ballistic motion) through the ``window_frames``
  nearest measured points (their centres ``x_centre_mm…``: the raw triangulated positions, or
  with a hull those less the silhouette-centroid bias (:mod:`fragtrack.tracking.centre`); not the
  causal Kalman output); its value, first and second derivative at the frame are the smoothed
  position, velocity and acceleration. Near a track's ends the window slides inwards instead
  of shrinking.
* :func:`fit_acceleration`: one quadratic per axis over a whole track: the fragment's mean
  acceleration with its standard error (≈ g for a free-flying fragment).
* :func:`interval_velocity`: the paper's average velocity between two frames,
  ``(x(t2) − x(t1)) / (t2 − t1)`` per component, and its magnitude.
* :func:`kinetic_energy_j`: ½ m v² in joules from mass in g and speed in mm/s.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from fragtrack.config import MotionConfig
from fragtrack.errors import InputError
from fragtrack.schema import TRACKS, conform

_RAW = ["x_raw_mm", "y_raw_mm", "z_raw_mm"]
CENTRE = ["x_centre_mm", "y_centre_mm", "z_centre_mm"]
SOURCE_SILHOUETTE = "silhouette"
SOURCE_HULL = "hull"
SOURCE_FRONTIER = "frontier"
SOURCE_SFM = "sfm"
SOURCE_TANGENCY = "tangency"
_SMOOTH_POSITION = ["x_smooth_mm", "y_smooth_mm", "z_smooth_mm"]
_SMOOTH_VELOCITY = ["vx_smooth_mm_s", "vy_smooth_mm_s", "vz_smooth_mm_s"]
_SMOOTH_ACCELERATION = ["ax_smooth_mm_s2", "ay_smooth_mm_s2", "az_smooth_mm_s2"]
_POSITION_COLUMNS = {
    "smooth": _SMOOTH_POSITION,
    "raw": _RAW,
    "centre": CENTRE,
    "filtered": ["x_mm", "y_mm", "z_mm"],
}


def local_polynomial(
    t_s: np.ndarray, values: np.ndarray, t_eval: np.ndarray, window: int, order: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local polynomial fit: value, first and second derivative at each evaluation time.

    Parameters
    ----------
    t_s : (N,) ndarray
        Sample times, increasing.
    values : (N, D) ndarray
        Samples.
    t_eval : (K,) ndarray
        Evaluation times.
    window : int
        Samples per fit (the ``window`` nearest in index, shifted inwards at the ends).
    order : int
        Polynomial degree (≥ 1; the second derivative is 0 for degree 1).

    Returns
    -------
    value, first, second : (K, D) ndarray
        NaN everywhere when ``N < order + 2`` (no redundancy to fit with).
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64).reshape(len(t_s), -1)
    t_eval = np.asarray(t_eval, dtype=np.float64)
    n, dims = values.shape
    out = [np.full((len(t_eval), dims), np.nan) for _ in range(3)]
    if n < order + 2:
        return out[0], out[1], out[2]
    width = min(window, n)
    half = width // 2
    centers = np.clip(np.searchsorted(t_s, t_eval), 0, n - 1)
    starts = np.clip(centers - half, 0, n - width)
    for start in np.unique(starts):
        chosen = np.flatnonzero(starts == start)
        ts = t_s[start : start + width]
        scale = max(float(ts[-1] - ts[0]), 1e-12)
        origin = float(ts.mean())
        design = np.vander((ts - origin) / scale, order + 1, increasing=True)
        coefficients, *_ = np.linalg.lstsq(design, values[start : start + width], rcond=None)
        tau = (t_eval[chosen] - origin) / scale
        powers = np.arange(order + 1)
        basis = tau[:, None] ** powers
        d1 = np.where(powers >= 1, powers * tau[:, None] ** np.maximum(powers - 1, 0), 0.0)
        d2 = np.where(
            powers >= 2, powers * (powers - 1) * tau[:, None] ** np.maximum(powers - 2, 0), 0.0
        )
        out[0][chosen] = basis @ coefficients
        out[1][chosen] = d1 @ coefficients / scale
        out[2][chosen] = d2 @ coefficients / scale**2
    return out[0], out[1], out[2]


def smooth_tracks(tracks: pd.DataFrame, config: MotionConfig) -> pd.DataFrame:
    """Fill the smoothed position, velocity and acceleration columns of a tracks table.

    Parameters
    ----------
    tracks : pandas.DataFrame
        The :data:`~fragtrack.schema.TRACKS` table (from :func:`fragtrack.tracking.track_points`).
    config : MotionConfig

    Returns
    -------
    pandas.DataFrame
        A copy with ``*_smooth_*`` columns computed for every row, coasted rows included (from
        the measured rows around them). Rows whose ``centre_source`` is not ``hull``,
        ``frontier``, ``sfm`` or ``tangency`` get the raw point as their centre and source
        ``silhouette``.
    """
    if config.window_frames < config.polyorder + 2:
        raise InputError(
            f"is {config.window_frames}",
            field="motion.window_frames",
            expected=f"at least polyorder + 2 = {config.polyorder + 2}",
        )
    if config.polyorder < 1:
        raise InputError(f"is {config.polyorder}", field="motion.polyorder", expected="≥ 1")
    out = conform(tracks, TRACKS).sort_values(["track_id", "frame"], kind="stable")
    out = out.reset_index(drop=True)
    source = out["centre_source"].to_numpy().astype(object)
    corrected = np.isin(source, (SOURCE_HULL, SOURCE_FRONTIER, SOURCE_SFM, SOURCE_TANGENCY))
    corrected &= np.all(np.isfinite(out[CENTRE].to_numpy(np.float64)), axis=1)
    out.loc[~corrected, CENTRE] = out.loc[~corrected, _RAW].to_numpy(np.float64)
    out["centre_source"] = np.where(corrected, source, SOURCE_SILHOUETTE)
    for _, index in out.groupby("track_id").indices.items():
        rows = out.iloc[index]
        measured = rows["status"].to_numpy() == "measured"
        measured &= np.all(np.isfinite(rows[CENTRE].to_numpy(np.float64)), axis=1)
        value, first, second = local_polynomial(
            rows["t_s"].to_numpy()[measured],
            rows[CENTRE].to_numpy(np.float64)[measured],
            rows["t_s"].to_numpy(),
            config.window_frames,
            config.polyorder,
        )
        out.loc[index, _SMOOTH_POSITION] = value
        out.loc[index, _SMOOTH_VELOCITY] = first
        out.loc[index, _SMOOTH_ACCELERATION] = second
    return out


def fit_acceleration(t_s: np.ndarray, positions_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Constant acceleration of a trajectory: a quadratic per axis, least squares.

    Parameters
    ----------
    t_s : (N,) ndarray
        Times (N ≥ 4).
    positions_mm : (N, 3) ndarray
        Positions.

    Returns
    -------
    acceleration_mm_s2 : (3,) ndarray
        Twice the quadratic coefficient.
    sigma_mm_s2 : (3,) ndarray
        Its standard error from the fit's residuals.
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    positions = np.asarray(positions_mm, dtype=np.float64).reshape(len(t_s), -1)
    if len(t_s) < 4:
        raise InputError(f"has {len(t_s)} samples", field="t_s", expected="at least 4")
    origin = t_s.mean()
    design = np.vander(t_s - origin, 3, increasing=True)
    coefficients, *_ = np.linalg.lstsq(design, positions, rcond=None)
    dof = len(t_s) - 3
    fitted = design @ coefficients
    variance = np.sum((positions - fitted) ** 2, axis=0) / max(dof, 1)
    unscaled = np.linalg.inv(design.T @ design)[2, 2]
    return 2.0 * coefficients[2], 2.0 * np.sqrt(variance * unscaled)


def interval_velocity(
    tracks: pd.DataFrame, frame_1: int, frame_2: int, *, position: str = "smooth"
) -> pd.DataFrame:
    """Average velocity of every track between two frames, as in the paper.

    Parameters
    ----------
    tracks : pandas.DataFrame
        A tracks table (smoothed by :func:`smooth_tracks` for ``position="smooth"``).
    frame_1, frame_2 : int
        The two frames, ``frame_1 < frame_2``.
    position : {"smooth", "raw", "centre", "filtered"}
        Which position columns to difference.

    Returns
    -------
    pandas.DataFrame
        One row per track present in both frames: ``track_id``, ``frame_1``, ``frame_2``,
        ``dt_s``, ``vx_mm_s``, ``vy_mm_s``, ``vz_mm_s``, ``speed_mm_s``.
    """
    if position not in _POSITION_COLUMNS:
        raise InputError(
            f"is {position!r}", field="position", expected=str(list(_POSITION_COLUMNS))
        )
    if not frame_2 > frame_1:
        raise InputError(f"is {frame_2}", field="frame_2", expected=f"> frame_1 = {frame_1}")
    columns = _POSITION_COLUMNS[position]
    keyed = tracks.set_index(["track_id", "frame"])
    rows = []
    for track_id in sorted(tracks["track_id"].unique()):
        try:
            first = keyed.loc[(track_id, frame_1)]
            second = keyed.loc[(track_id, frame_2)]
        except KeyError:
            continue
        dt = float(second["t_s"] - first["t_s"])
        velocity = (second[columns].to_numpy(np.float64) - first[columns].to_numpy(np.float64)) / dt
        rows.append(
            {
                "track_id": int(track_id),
                "frame_1": frame_1,
                "frame_2": frame_2,
                "dt_s": dt,
                "vx_mm_s": velocity[0],
                "vy_mm_s": velocity[1],
                "vz_mm_s": velocity[2],
                "speed_mm_s": float(np.linalg.norm(velocity)),
            }
        )
    columns_out = ["track_id", "frame_1", "frame_2", "dt_s", "vx_mm_s", "vy_mm_s", "vz_mm_s"]
    return pd.DataFrame(rows, columns=[*columns_out, "speed_mm_s"])


def kinetic_energy_j(mass_g: np.ndarray | float, speed_mm_s: np.ndarray | float) -> np.ndarray:
    """Kinetic energy ½ m v² in J of a mass in g moving at a speed in mm/s."""
    mass = np.asarray(mass_g, dtype=np.float64)
    if np.any(mass < 0):
        raise InputError("is negative", field="mass_g", expected="a mass ≥ 0 in grams")
    speed = np.asarray(speed_mm_s, dtype=np.float64)
    return 0.5 * (mass * 1e-3) * (speed * 1e-3) ** 2
