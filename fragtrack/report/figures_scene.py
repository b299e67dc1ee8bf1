"""Plotly figures of what was seen: each fragment's mesh in 3D, and one frame of each camera
with its detections' contours and the fragments' tracks projected onto it."""

from __future__ import annotations

import base64
from collections.abc import Mapping

import cv2
import numpy as np
import pandas as pd
import plotly.graph_objects as go
import trimesh

from fragtrack.camera import project
from fragtrack.records import Camera
from fragtrack.report.style import colour, fragment_name
from fragtrack.segmentation.contours import contour_from_flat

POSITION = ["x_smooth_mm", "y_smooth_mm", "z_smooth_mm"]
CENTRE = ["x_centre_mm", "y_centre_mm", "z_centre_mm"]
GAP = 0.3
"""Space between meshes laid side by side, as a fraction of the largest one."""
STRETCH_PERCENTILES = (0.5, 99.5)


def meshes_3d(meshes: Mapping[int, trimesh.Trimesh]) -> go.Figure:
    """Every fragment's mesh (object frame, mm), side by side along x in track order."""
    figure = go.Figure()
    largest = max((float(np.max(m.extents)) for m in meshes.values()), default=1.0)
    offset = 0.0
    for track_id in sorted(meshes):
        mesh = meshes[track_id]
        vertices = np.asarray(mesh.vertices, np.float64)
        vertices = vertices - vertices.mean(axis=0)
        shift = offset - float(vertices[:, 0].min())
        faces = np.asarray(mesh.faces)
        figure.add_trace(
            go.Mesh3d(
                x=vertices[:, 0] + shift,
                y=vertices[:, 1],
                z=vertices[:, 2],
                i=faces[:, 0],
                j=faces[:, 1],
                k=faces[:, 2],
                color=colour(track_id),
                flatshading=True,
                name=fragment_name(track_id),
                showlegend=True,
                hovertemplate=f"{fragment_name(track_id)}<extra></extra>",
            )
        )
        offset = shift + float(vertices[:, 0].max()) + GAP * largest
    figure.update_layout(
        title="Meshes (two-view hull or SfM carving), side by side, mm",
        scene={
            "xaxis": {"title": {"text": "x (mm)"}},
            "yaxis": {"title": {"text": "y (mm)"}},
            "zaxis": {"title": {"text": "z (mm)"}},
            "aspectmode": "data",
        },
        height=550,
    )
    return figure


def image_data_uri(image: np.ndarray) -> str:
    """A frame (8 or 16 bit, grey or colour) as a contrast-stretched 8-bit PNG data URI."""
    values = np.asarray(image, np.float64)
    low, high = np.percentile(values, STRETCH_PERCENTILES)
    scaled = np.clip((values - low) / max(high - low, 1e-12), 0.0, 1.0) * 255.0
    ok, encoded = cv2.imencode(".png", scaled.astype(np.uint8))
    if not ok:
        raise ValueError("the frame could not be encoded as PNG")
    return "data:image/png;base64," + base64.b64encode(encoded.tobytes()).decode("ascii")


def camera_overlay(
    image: np.ndarray,
    camera: Camera,
    frame: int,
    detections: pd.DataFrame,
    tracks: pd.DataFrame,
    track_ids: list[int],
) -> go.Figure:
    """Frame ``frame`` of ``camera`` with its detections' contours (that frame) and every
    fragment's whole track projected into it (current position marked)."""
    height, width = image.shape[:2]
    figure = go.Figure()
    here = detections[
        (detections["camera_id"] == camera.camera_id) & (detections["frame"] == frame)
    ]
    for index, row in enumerate(here.itertuples()):
        contour = contour_from_flat(row.contour_uv_px)
        if len(contour) < 2:
            continue
        closed = np.vstack([contour, contour[:1]])
        figure.add_trace(
            go.Scatter(
                x=closed[:, 0],
                y=closed[:, 1],
                mode="lines",
                line={"color": "#00e5ff", "width": 1},
                name=f"detections of frame {frame}",
                legendgroup="detections",
                showlegend=index == 0,
            )
        )
    for track_id in track_ids:
        rows = tracks[tracks["track_id"] == track_id].sort_values("frame", kind="stable")
        points = rows[POSITION].to_numpy(np.float64)
        points = np.where(np.isfinite(points), points, rows[CENTRE].to_numpy(np.float64))
        usable = np.all(np.isfinite(points), axis=1)
        if not np.any(usable):
            continue
        uv, depth = project(camera, points[usable], return_depth=True)
        uv = np.where((depth > 0)[:, None], uv, np.nan)
        name = fragment_name(track_id)
        figure.add_trace(
            go.Scatter(
                x=uv[:, 0],
                y=uv[:, 1],
                mode="lines",
                line={"color": colour(track_id), "width": 2},
                name=f"{name} track",
                legendgroup=name,
            )
        )
        now = rows["frame"].to_numpy()[usable] == frame
        if np.any(now):
            figure.add_trace(
                go.Scatter(
                    x=uv[now, 0],
                    y=uv[now, 1],
                    mode="markers",
                    marker={"color": colour(track_id), "size": 9, "symbol": "x"},
                    name=f"{name} at frame {frame}",
                    legendgroup=name,
                )
            )
    figure.add_layout_image(
        source=image_data_uri(image),
        xref="x",
        yref="y",
        x=-0.5,
        y=-0.5,
        sizex=width,
        sizey=height,
        xanchor="left",
        yanchor="top",
        sizing="stretch",
        layer="below",
    )
    figure.update_layout(
        title=f"Camera {camera.camera_id}, frame {frame}: detections and projected tracks",
        xaxis={
            "title": {"text": "u (px)"},
            "range": [-0.5, width - 0.5],
            "showgrid": False,
            "constrain": "domain",
        },
        yaxis={
            "title": {"text": "v (px)"},
            "range": [height - 0.5, -0.5],
            "scaleanchor": "x",
            "showgrid": False,
            "constrain": "domain",
        },
        height=600,
    )
    return figure


def overlay_frame(tracks: pd.DataFrame) -> int | None:
    """The frame where the most fragments are measured (the earliest of equals); None when
    no track row is measured."""
    measured = tracks[tracks["status"] == "measured"]
    if measured.empty:
        return None
    counts = measured.groupby("frame")["track_id"].nunique()
    return int(counts[counts == counts.max()].index.min())
