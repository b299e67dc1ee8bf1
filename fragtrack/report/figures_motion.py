"""Plotly figures of the fragments' motion: 3D trajectories, x/y/z(t) and speed(t), each with
the free-flight model fitted to the whole track.

The model's velocity is stored in every track row (``v*_flight_mm_s``); its path is that
velocity integrated over the track's times (exact for a parabola under gravity), placed where
it fits the measured centres best in the least-squares sense.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from fragtrack.report.style import colour, fragment_name

CENTRE = ["x_centre_mm", "y_centre_mm", "z_centre_mm"]
SMOOTH_VELOCITY = ["vx_smooth_mm_s", "vy_smooth_mm_s", "vz_smooth_mm_s"]
FLIGHT_VELOCITY = ["vx_flight_mm_s", "vy_flight_mm_s", "vz_flight_mm_s"]
AXES = ("x", "y", "z")
MS_PER_S = 1e3
M_PER_MM = 1e-3


def _measured(tracks: pd.DataFrame, track_id: int) -> pd.DataFrame:
    rows = tracks[(tracks["track_id"] == track_id) & (tracks["status"] == "measured")]
    return rows.sort_values("frame", kind="stable")


def flight_path(rows: pd.DataFrame) -> np.ndarray | None:
    """The free-flight model's centre (``(N, 3)``, mm) at the rows' times, or None when the
    rows carry no fit: the velocity integrated by the trapezoid rule, offset to the mean of
    the measured centres' residuals."""
    velocity = rows[FLIGHT_VELOCITY].to_numpy(np.float64)
    centres = rows[CENTRE].to_numpy(np.float64)
    if len(rows) < 2 or not np.all(np.isfinite(velocity)):
        return None
    t = rows["t_s"].to_numpy(np.float64)
    steps = 0.5 * (velocity[1:] + velocity[:-1]) * np.diff(t)[:, None]
    path = np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])
    usable = np.all(np.isfinite(centres), axis=1)
    if not np.any(usable):
        return None
    return path + np.mean(centres[usable] - path[usable], axis=0)


def trajectories_3d(tracks: pd.DataFrame, track_ids: list[int]) -> go.Figure:
    """Every fragment's measured centres in the rig frame, and its free-flight path."""
    figure = go.Figure()
    for track_id in track_ids:
        rows = _measured(tracks, track_id)
        if rows.empty:
            continue
        centres = rows[CENTRE].to_numpy(np.float64)
        name = fragment_name(track_id)
        figure.add_trace(
            go.Scatter3d(
                x=centres[:, 0],
                y=centres[:, 1],
                z=centres[:, 2],
                mode="markers",
                marker={"size": 2.5, "color": colour(track_id)},
                name=name,
                legendgroup=name,
            )
        )
        path = flight_path(rows)
        if path is not None:
            figure.add_trace(
                go.Scatter3d(
                    x=path[:, 0],
                    y=path[:, 1],
                    z=path[:, 2],
                    mode="lines",
                    line={"color": colour(track_id), "width": 3},
                    name=f"{name} free flight",
                    legendgroup=name,
                )
            )
    figure.update_layout(
        title="Trajectories in the rig frame (points: measured centres; lines: free-flight fit)",
        scene={
            "xaxis": {"title": {"text": "x (mm)"}},
            "yaxis": {"title": {"text": "y (mm)"}},
            "zaxis": {"title": {"text": "z (mm)"}},
            "aspectmode": "data",
        },
        height=600,
    )
    return figure


def positions_vs_time(tracks: pd.DataFrame, track_ids: list[int]) -> go.Figure:
    """x(t), y(t), z(t) of every fragment: measured centres and the free-flight fit."""
    figure = make_subplots(rows=3, cols=1, shared_xaxes=True, vertical_spacing=0.04)
    for track_id in track_ids:
        rows = _measured(tracks, track_id)
        if rows.empty:
            continue
        t_ms = rows["t_s"].to_numpy(np.float64) * MS_PER_S
        centres = rows[CENTRE].to_numpy(np.float64)
        path = flight_path(rows)
        name = fragment_name(track_id)
        for axis in range(3):
            first = axis == 0
            figure.add_trace(
                go.Scatter(
                    x=t_ms,
                    y=centres[:, axis],
                    mode="markers",
                    marker={"size": 4, "color": colour(track_id)},
                    name=name,
                    legendgroup=name,
                    showlegend=first,
                ),
                row=axis + 1,
                col=1,
            )
            if path is not None:
                figure.add_trace(
                    go.Scatter(
                        x=t_ms,
                        y=path[:, axis],
                        mode="lines",
                        line={"color": colour(track_id)},
                        name=f"{name} free flight",
                        legendgroup=name,
                        showlegend=first,
                    ),
                    row=axis + 1,
                    col=1,
                )
    for axis, label in enumerate(AXES):
        figure.update_yaxes(title_text=f"{label} (mm)", row=axis + 1, col=1)
    figure.update_xaxes(title_text="t (ms)", row=3, col=1)
    figure.update_layout(
        title="Position against time (markers: measured centres; lines: free-flight fit)",
        height=750,
    )
    return figure


def speeds_vs_time(tracks: pd.DataFrame, track_ids: list[int]) -> go.Figure:
    """Speed against time: the smoothed track's and the free-flight fit's, per fragment."""
    figure = go.Figure()
    for track_id in track_ids:
        rows = _measured(tracks, track_id)
        if rows.empty:
            continue
        t_ms = rows["t_s"].to_numpy(np.float64) * MS_PER_S
        name = fragment_name(track_id)
        smooth = np.linalg.norm(rows[SMOOTH_VELOCITY].to_numpy(np.float64), axis=1)
        figure.add_trace(
            go.Scatter(
                x=t_ms,
                y=smooth * M_PER_MM,
                mode="markers",
                marker={"size": 4, "color": colour(track_id)},
                name=name,
                legendgroup=name,
            )
        )
        flight = np.linalg.norm(rows[FLIGHT_VELOCITY].to_numpy(np.float64), axis=1)
        if np.all(np.isfinite(flight)):
            figure.add_trace(
                go.Scatter(
                    x=t_ms,
                    y=flight * M_PER_MM,
                    mode="lines",
                    line={"color": colour(track_id)},
                    name=f"{name} free flight",
                    legendgroup=name,
                )
            )
    figure.update_layout(
        title="Speed against time (markers: smoothed track; lines: free-flight fit)",
        xaxis_title="t (ms)",
        yaxis_title="speed (m/s)",
        height=450,
    )
    return figure
