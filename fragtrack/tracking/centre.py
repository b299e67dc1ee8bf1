"""Centre of mass of a translating fragment from its hull: the silhouette-centroid bias removed.

Triangulating the two silhouette centroids of a fragment does not give its centre of mass: a
silhouette's centroid is not the projection of the 3D centroid, and the difference changes as
the fragment moves through the perspective views (0.03–1 mm over a track, which biases the
fitted acceleration by several % of g; ``benchmarks/RESULTS.md``). Once the fragment has a hull
(a fragment that does not rotate: the hull only translates), the bias can be predicted:

1. place the hull with its volume centroid at a trial centre ``X``;
2. project it into both cameras (perspective and lens distortion) and take the area centroid
   of each silhouette, the quantity the detections measure (coverage moments of the mask);
3. triangulate those two centroids: ``T(X)``; the bias of the silhouette-centroid
   triangulation for this shape at this place is ``b(X) = T(X) − X``;
4. the centre is the ``X`` with ``T(X) = r``, ``r`` the triangulated detection centroids:
   ``X ← r − b(X)`` from ``X = r``, a fixed-point iteration that converges at the rate of
   ``|∂b/∂X|`` (≈ 0.02 mm per mm here), so two rounds leave < 1e-4 mm.

The silhouette's moments come from the hull's contour edges, not from a raster of its faces:
the faces that see the camera cover every image point as many times as the surface has layers
there, so the edges between a facing and a non-facing face (oriented as in the facing one)
wind around every point of the silhouette at least once, more often where the surface folds
over itself in that view (visual hulls do: Green's theorem over those edges alone was off by
up to 7 px). :func:`silhouette_moments` distorts the edges' end points into pixels (the
straight-chord error over one mesh edge is < 1e-4 px for these rigs), cuts them with 4 scan
lines per pixel row and integrates, along each line, the intervals whose winding number is
not 0: the union, exact along each line. Faces whose facing cannot change over the places
asked for are settled once. All frames are done at once with numpy.

What remains is constant for a fragment that does not rotate and a hull of the right shape:
the hull's centroid is not the true centre of mass (the visual hull is larger than the
fragment), but that no longer varies along the track. A hull cut along the track's own
drifting positions, though, inherits part of the drift: :func:`registered_centres` re-cuts it
along its corrected path (``benchmarks/RESULTS.md``, "Centre of mass from the hull").
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd
import trimesh
from scipy.interpolate import CubicSpline

from fragtrack.camera import distort_normalized
from fragtrack.config import MotionConfig, ShapeConfig
from fragtrack.errors import GeometryError, InputError
from fragtrack.records import Camera
from fragtrack.schema import TRACKS, conform
from fragtrack.shape.hull import fragment_hull
from fragtrack.stereo.triangulation import triangulate_pixels
from fragtrack.tracking.frontier import frontier_centres
from fragtrack.tracking.motion import CENTRE, SOURCE_HULL, SOURCE_SILHOUETTE, smooth_tracks

_RAW = ["x_raw_mm", "y_raw_mm", "z_raw_mm"]
_SMOOTH = ["x_smooth_mm", "y_smooth_mm", "z_smooth_mm"]
LEVELS = ("silhouette", "hull")
DEFAULT_ITERATIONS = 2
DEFAULT_MAX_SAMPLES = 64
_CHUNK_FRAMES = 32
_KEY_SCALE_PX = 65536.0


@dataclass(frozen=True, eq=False)
class HullModel:
    """A closed mesh prepared for fast silhouette moments.

    Attributes
    ----------
    vertices_mm : (V, 3) ndarray
        Vertices relative to the mesh's volume centroid (mm).
    faces : (F, 3) ndarray of int
    edge_vertices : (E, 2) ndarray of int
        Every edge once, oriented as in its first face.
    edge_faces : (E, 2) ndarray of int
        The edge's first face (in which it runs ``a → b``) and second face (``b → a``).
    centroid_mm : (3,) ndarray
        The volume centroid in the mesh's own frame.
    face_normals : (F, 3) ndarray
        Outward (unnormalized) face normals ``n``.
    face_offsets : (F,) ndarray
        ``n · q`` for a vertex ``q`` of the face (relative to the centroid): a point ``P``
        sees the outside of a face of the hull centred at ``X`` when ``n · (P − X) > n · q``.
    """

    vertices_mm: np.ndarray
    faces: np.ndarray
    edge_vertices: np.ndarray
    edge_faces: np.ndarray
    centroid_mm: np.ndarray
    face_normals: np.ndarray
    face_offsets: np.ndarray

    @staticmethod
    def of(mesh: trimesh.Trimesh) -> HullModel:
        """Prepare a closed, consistently oriented mesh (mm); raises for one that is not."""
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) < 4:
            raise InputError("is not a closed triangle mesh", field="mesh")
        if not mesh.is_watertight or not mesh.is_winding_consistent:
            raise InputError(
                "is not watertight with consistent winding", field="mesh", expected="a hull"
            )
        faces = np.asarray(mesh.faces, dtype=np.int64)
        # directed edges a→b of every face; the reverse b→a belongs to the neighbouring face
        directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
        owner = np.tile(np.arange(len(faces)), 3)
        n = int(faces.max()) + 1
        key = directed[:, 0] * n + directed[:, 1]
        reverse = directed[:, 1] * n + directed[:, 0]
        order = np.argsort(key)
        position = np.searchsorted(key[order], reverse)
        position = np.clip(position, 0, len(key) - 1)
        partner = order[position]
        if not np.array_equal(key[partner], reverse):
            raise InputError("has an edge without a reversed twin", field="mesh")
        first = directed[:, 0] < directed[:, 1]
        centroid = np.asarray(mesh.center_mass, dtype=np.float64)
        vertices = np.asarray(mesh.vertices, dtype=np.float64) - centroid
        corners = vertices[faces]
        normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        return HullModel(
            vertices_mm=vertices,
            faces=faces,
            edge_vertices=directed[first],
            edge_faces=np.column_stack([owner[first], owner[partner[first]]]),
            centroid_mm=centroid,
            face_normals=normals,
            face_offsets=np.einsum("ij,ij->i", normals, corners[:, 0]),
        )


def silhouette_moments(
    model: HullModel, camera: Camera, centres_mm: np.ndarray, *, rows_per_px: int = 4
) -> dict[str, np.ndarray]:
    """Area and area centroid (distorted pixels) of the hull's silhouette at N places.

    Parameters
    ----------
    model : HullModel
    camera : Camera
    centres_mm : (N, 3) ndarray
        Where the hull's volume centroid is put (rig frame, mm); the hull only translates.
    rows_per_px : int
        Scan lines per pixel row (the silhouette is exact along each line).

    Returns
    -------
    dict
        ``centroid_px`` (N, 2): area centroid in distorted pixels (OpenCV convention, pixel
        centres at integers, as the detections' coverage moments); ``area_px`` (N,): area.
    """
    centres = np.asarray(centres_mm, dtype=np.float64)
    if centres.ndim != 2 or centres.shape[1] != 3 or not np.all(np.isfinite(centres)):
        raise InputError(f"has shape {centres.shape}", field="centres_mm", expected="finite (N, 3)")
    if int(rows_per_px) != rows_per_px or rows_per_px < 1:
        raise InputError(f"is {rows_per_px}", field="rows_per_px", expected="an integer ≥ 1")
    # Face k sees the camera centre C from the hull at X when n_k · (C − X − q_k) > 0: linear
    # in X, so faces whose sign cannot change over the box of all places are settled once.
    to_camera = camera.center_rig_mm - centres
    lo, hi = to_camera.min(axis=0), to_camera.max(axis=0)
    mid, half = (lo + hi) / 2.0, (hi - lo) / 2.0
    normals, offsets = model.face_normals, model.face_offsets
    score = normals @ mid - offsets
    slack = np.abs(normals) @ half
    changing = np.flatnonzero(np.abs(score) <= slack)
    facing_fixed = score > 0
    # edges whose weight may change: an adjacent face is changing
    f1, f2 = model.edge_faces[:, 0], model.edge_faces[:, 1]
    is_changing = np.zeros(len(normals), dtype=bool)
    is_changing[changing] = True
    variable = is_changing[f1] | is_changing[f2]
    fixed_weight = facing_fixed[f1].astype(np.int8) - facing_fixed[f2]
    fixed_edges = np.flatnonzero(~variable & (fixed_weight != 0))
    variable_edges = np.flatnonzero(variable)
    slot = np.full(len(normals), -1)
    slot[changing] = np.arange(len(changing))
    centroid = np.empty((len(centres), 2))
    area = np.empty(len(centres))
    for start in range(0, len(centres), _CHUNK_FRAMES):
        chunk = to_camera[start : start + _CHUNK_FRAMES]
        m = len(chunk)
        n_changing = normals[changing]
        facing = (
            chunk[:, 0:1] * n_changing[:, 0]
            + chunk[:, 1:2] * n_changing[:, 1]
            + chunk[:, 2:3] * n_changing[:, 2]
        ) > offsets[changing]  # (m, C); broadcasting, not BLAS: its threads stall here
        full = np.broadcast_to(facing_fixed, (m, len(normals))).copy()
        full[:, changing] = facing
        w_var = full[:, f1[variable_edges]].astype(np.int8) - full[:, f2[variable_edges]]
        frame_v, pick = np.nonzero(w_var)
        frame_index = np.concatenate([np.repeat(np.arange(m), len(fixed_edges)), frame_v])
        edges = np.concatenate([np.tile(fixed_edges, m), variable_edges[pick]])
        weights = np.concatenate(
            [np.tile(fixed_weight[fixed_edges], m), w_var[frame_v, pick]]
        ).astype(np.float64)
        centroid[start : start + m], area[start : start + m] = _scan_moments(
            model, camera, centres[start : start + m], frame_index, edges, weights, rows_per_px
        )
    return {"centroid_px": centroid, "area_px": area}


def _scan_moments(
    model: HullModel,
    camera: Camera,
    centres: np.ndarray,
    frame_index: np.ndarray,
    edges: np.ndarray,
    weights: np.ndarray,
    rows_per_px: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Moments of the region each frame's weighted contour edges wind around at least once."""
    m = len(centres)
    # camera-frame coordinates by addition (no small matrix products: BLAS threads stall)
    base = model.vertices_mm @ camera.rotation_cam_from_rig.T
    shift = centres @ camera.rotation_cam_from_rig.T + camera.translation_cam_from_rig_mm
    ends = []
    for column in (0, 1):
        points_cam = base[model.edge_vertices[edges, column]] + shift[frame_index]
        if np.any(points_cam[:, 2] <= 0):
            raise GeometryError(f"the hull reaches behind camera {camera.camera_id}")
        xy = distort_normalized(points_cam[:, :2] / points_cam[:, 2:3], camera.dist)
        ends.append((camera.fx * xy[:, 0] + camera.cx, camera.fy * xy[:, 1] + camera.cy))
    (u0, v0), (u1, v1) = ends
    s = rows_per_px
    # scan lines at the sub-row centres v = (k + 0.5) / s − 0.5, i.e. at integers of y
    y0, y1 = (v0 + 0.5) * s - 0.5, (v1 + 0.5) * s - 0.5
    k0 = np.ceil(np.minimum(y0, y1)).astype(np.int64)
    count = np.ceil(np.maximum(y0, y1)).astype(np.int64) - k0  # lines with lo ≤ k < hi
    keep = np.flatnonzero(count > 0)
    count = count[keep]
    edge = np.repeat(keep, count)
    line = k0[edge] + np.arange(len(edge)) - np.repeat(np.cumsum(count) - count, count)
    fraction = (line - y0[edge]) / (y1[edge] - y0[edge])
    x = u0[edge] + fraction * (u1[edge] - u0[edge])
    direction = np.where(y1[edge] > y0[edge], weights[edge], -weights[edge])
    frame = frame_index[edge]
    # one sort on (frame, line, x): lines are small integers, x < 2¹⁶ px, so the float key
    # keeps x to ~1e-6 px
    first_line = line.min()
    lines_span = int(line.max() - first_line) + 1
    key = (frame * lines_span + (line - first_line)).astype(np.float64) * _KEY_SCALE_PX
    key += x - x.min()
    order = np.argsort(key, kind="stable")
    x, line, frame, direction = x[order], line[order], frame[order], direction[order]
    winding = np.cumsum(direction)  # every scan line closes to 0, so no reset is needed
    inside = (np.abs(winding[:-1]) > 0.5) & (line[1:] == line[:-1]) & (frame[1:] == frame[:-1])
    left, right = x[:-1][inside], x[1:][inside]
    rows, owner = line[:-1][inside], frame[:-1][inside]
    length = right - left
    area = np.bincount(owner, length, m) / s
    if np.any(area <= 0):
        raise GeometryError(f"the hull has an empty silhouette in camera {camera.camera_id}")
    mu = np.bincount(owner, (right * right - left * left) / 2.0, m) / s
    mv = np.bincount(owner, length * ((rows + 0.5) / s - 0.5), m) / s
    return np.column_stack([mu / area, mv / area]), area


def triangulation_bias(
    model: HullModel, cam_a: Camera, cam_b: Camera, centres_mm: np.ndarray
) -> np.ndarray:
    """(N, 3) ``T(X) − X``: where the silhouette centroids of the hull at ``X`` triangulate.

    Parameters
    ----------
    model : HullModel
    cam_a, cam_b : Camera
    centres_mm : (N, 3) ndarray
        Places ``X`` of the hull's volume centroid (rig frame, mm).
    """
    centres = np.asarray(centres_mm, dtype=np.float64)
    uv_a = silhouette_moments(model, cam_a, centres)["centroid_px"]
    uv_b = silhouette_moments(model, cam_b, centres)["centroid_px"]
    points = triangulate_pixels(cam_a, uv_a, cam_b, uv_b, min_ray_angle_deg=0.0)["points"]
    return points - centres


def hull_centres(
    model: HullModel,
    cam_a: Camera,
    cam_b: Camera,
    raw_points_mm: np.ndarray,
    t_s: np.ndarray,
    *,
    iterations: int = DEFAULT_ITERATIONS,
    max_samples: int = DEFAULT_MAX_SAMPLES,
) -> np.ndarray:
    """Centres of mass (the hull's volume centroid) whose silhouettes triangulate to the points.

    Parameters
    ----------
    model : HullModel
        The fragment's hull.
    cam_a, cam_b : Camera
        The cameras whose detection centroids were triangulated.
    raw_points_mm : (N, 3) ndarray
        Triangulated silhouette centroids of one fragment (rig frame, mm), e.g. ``x_raw_mm…``
        of its measured rows. Rows with NaN stay NaN.
    t_s : (N,) ndarray
        Their times.
    iterations : int
        Rounds of ``X ← r − b(X)`` from ``X = r`` (see the module docstring).
    max_samples : int
        The bias is computed at most at this many of the points, evenly spaced in time (the
        first and last included), and interpolated in time with a cubic spline between them:
        it changes smoothly along a trajectory (< 1 mm over a track), so 64 samples leave
        interpolation errors far below the centroids' noise.

    Returns
    -------
    (N, 3) ndarray
        The corrected centres ``r − b`` (mm).
    """
    if int(iterations) != iterations or iterations < 1:
        raise InputError(f"is {iterations}", field="iterations", expected="an integer ≥ 1")
    if int(max_samples) != max_samples or max_samples < 4:
        raise InputError(f"is {max_samples}", field="max_samples", expected="an integer ≥ 4")
    raw = np.asarray(raw_points_mm, dtype=np.float64)
    t = np.asarray(t_s, dtype=np.float64)
    if raw.ndim != 2 or raw.shape[1] != 3:
        raise InputError(f"has shape {raw.shape}", field="raw_points_mm", expected="(N, 3)")
    if t.shape != (len(raw),) or not np.all(np.isfinite(t)):
        raise InputError(f"has shape {t.shape}", field="t_s", expected=f"({len(raw)},) finite")
    out = np.full_like(raw, np.nan)
    ok = np.flatnonzero(np.all(np.isfinite(raw), axis=1))
    if len(ok) == 0:
        return out
    ok = ok[np.argsort(t[ok], kind="stable")]
    times = t[ok]
    distinct = np.flatnonzero(np.diff(times, prepend=-np.inf) > 0)  # first of equal times
    if len(distinct) > max_samples:
        targets = np.linspace(times[distinct[0]], times[distinct[-1]], max_samples)
        nearest = np.searchsorted(times[distinct], targets).clip(0, len(distinct) - 1)
        distinct = np.unique(distinct[nearest])
    samples = ok[distinct]
    centres = raw[samples].copy()
    bias = np.zeros_like(centres)
    for _ in range(int(iterations)):
        bias = triangulation_bias(model, cam_a, cam_b, centres)
        centres = raw[samples] - bias
    if len(samples) == len(ok):
        out[samples] = centres
        return out
    spline = CubicSpline(t[samples], bias, axis=0) if len(samples) >= 4 else None
    out[ok] = raw[ok] - (spline(times) if spline is not None else bias.mean(axis=0))
    return out


def centre_track(
    rows: pd.DataFrame,
    mesh: trimesh.Trimesh,
    cam_a: Camera,
    cam_b: Camera,
    *,
    iterations: int = DEFAULT_ITERATIONS,
    max_samples: int = DEFAULT_MAX_SAMPLES,
    level: str = "silhouette",
) -> pd.DataFrame:
    """One track's rows with the hull centre on its measured rows.

    Parameters
    ----------
    rows : pandas.DataFrame
        :data:`~fragtrack.schema.TRACKS` rows of one track.
    mesh : trimesh.Trimesh
        The fragment's closed hull (mm; any object frame: only its shape matters).
    cam_a, cam_b : Camera
        Cameras a and b of the stereo pair whose centroids gave ``x_raw_mm…``.
    level : {"silhouette", "hull"}
        ``hull``: the centres are the hull's centroid, ``r − b``. ``silhouette``: only the
        change of the bias along the track is removed, ``r − (b − mean b)``, so that the mean
        offset stays the silhouette triangulation's: the two-view hull is ~1.5× the fragment
        and its centroid is further from the centre of mass than the triangulated silhouette
        centroids are (measured in ``benchmarks/RESULTS.md``), while the change of its bias
        along the track follows the fragment's.

    Returns
    -------
    pandas.DataFrame
        The rows (TRACKS) with ``x_centre_mm…`` = :func:`hull_centres` of the raw points and
        ``centre_source`` ``hull`` on measured rows; other rows (coasted, weak) keep the raw
        point and ``silhouette``. The ``*_smooth_*`` columns are left as they were (re-smooth
        with :func:`fragtrack.tracking.motion.smooth_tracks`).
    """
    if level not in LEVELS:
        raise InputError(f"is {level!r}", field="level", expected=f"one of {list(LEVELS)}")
    out = conform(rows, TRACKS)
    if out["track_id"].nunique() > 1:
        raise InputError("holds several tracks", field="rows", expected="the rows of one track")
    out[CENTRE] = out[_RAW].to_numpy(np.float64)
    out["centre_source"] = SOURCE_SILHOUETTE
    raw = out[_RAW].to_numpy(np.float64)
    measured = (out["status"].to_numpy() == "measured") & np.all(np.isfinite(raw), axis=1)
    if measured.sum() == 0:
        return out
    model = HullModel.of(mesh)
    centres = hull_centres(
        model,
        cam_a,
        cam_b,
        raw[measured],
        out["t_s"].to_numpy(np.float64)[measured],
        iterations=iterations,
        max_samples=max_samples,
    )
    if level == "silhouette":
        centres += np.nanmean(raw[measured] - centres, axis=0)
    index = np.flatnonzero(measured)
    out.loc[index, CENTRE] = centres
    out.loc[index, "centre_source"] = SOURCE_HULL
    return out


def registered_centres(
    rows: pd.DataFrame,
    contours_by_frame: Mapping[int, Mapping[str, np.ndarray]],
    positions_mm: Mapping[int, np.ndarray],
    cameras: Mapping[str, Camera],
    *,
    shape: ShapeConfig,
    motion: MotionConfig,
    rounds: int,
    relaxation: float,
    level: str = "silhouette",
    mesh: trimesh.Trimesh | None = None,
) -> tuple[pd.DataFrame, trimesh.Trimesh] | None:
    """Hull centres of one track, with the hull re-cut along its own corrected path.

    A hull cut along the track's positions inherits their drift: its silhouettes at those
    positions reproduce the observed ones nearly as well as the true shape's at the true
    positions, so :func:`centre_track` with it removes only part of the drift. Each round
    moves the positions towards the smoothed hull centres (less the hull centroid),
    ``p ← p + relaxation · (p' − p)``, and cuts the hull again; the misregistration shrinks
    by a roughly constant fraction per round (measured in ``benchmarks/RESULTS.md``).

    With ``shape.hull_centre == "frontier"`` the centres come from
    :func:`fragtrack.tracking.frontier.frontier_centres` instead (no re-cuts; ``level`` is not
    used); a registration it rejects (too few frames, or a correction that changes by more
    than a tenth of the hull's equivalent diameter along the track) leaves the track on its
    silhouette centres.

    Parameters
    ----------
    rows : pandas.DataFrame
        TRACKS rows of one track.
    contours_by_frame, positions_mm, cameras
        As for :func:`fragtrack.shape.hull.fragment_hull` (``cameras``: a and b, in order).
    shape, motion : ShapeConfig, MotionConfig
        The hull's and the smoothing's settings.
    rounds : int
        Hull re-cuts (0: the hull along the given positions only).
    relaxation : float
        Step factor of each round (1: plain fixed-point iteration, which converges slowly).
    level : {"silhouette", "hull"}
        As for :func:`centre_track`.
    mesh : trimesh.Trimesh, optional
        The hull already cut along ``positions_mm`` (saves cutting it again).

    Returns
    -------
    (pandas.DataFrame, trimesh.Trimesh) or None
        The rows re-smoothed from their centres, and the last hull; None without a hull.
    """
    if int(rounds) != rounds or rounds < 0:
        raise InputError(f"is {rounds}", field="shape.centre_rounds", expected="an integer ≥ 0")
    if not relaxation > 0:
        raise InputError(f"is {relaxation}", field="shape.centre_relaxation", expected="> 0")
    if len(cameras) < 2:
        raise InputError(f"has {len(cameras)} cameras", field="cameras", expected="two")
    if shape.hull_centre == "frontier" and shape.frontier_references < 3:
        raise InputError(
            f"is {shape.frontier_references}", field="shape.frontier_references", expected="≥ 3"
        )
    cam_a, cam_b = list(cameras.values())[:2]
    positions = {int(f): np.asarray(p, dtype=np.float64) for f, p in positions_mm.items()}
    if mesh is None:
        hull = fragment_hull(contours_by_frame, cameras, positions, shape)
        if not hull.ok:
            return None
        mesh = hull.mesh
    if shape.hull_centre == "frontier":  # displacements from the tangencies: no re-cuts
        size_mm = (6.0 * abs(float(mesh.volume)) / np.pi) ** (1.0 / 3.0)
        centred = frontier_centres(
            rows,
            contours_by_frame,
            positions,
            cameras,
            references=shape.frontier_references,
            max_correction_mm=0.1 * size_mm,
        )
        if centred is None:  # rejected: the silhouette centres, not a guess
            centred = conform(rows, TRACKS).assign(centre_source=SOURCE_SILHOUETTE)
        return smooth_tracks(centred, motion), mesh
    for _ in range(int(rounds)):
        centred = smooth_tracks(centre_track(rows, mesh, cam_a, cam_b, level="hull"), motion)
        smooth = centred[_SMOOTH].to_numpy(np.float64) - mesh.center_mass
        moved = {
            int(frame): positions[int(frame)] + relaxation * (smooth[i] - positions[int(frame)])
            for i, frame in enumerate(centred["frame"].to_numpy())
            if int(frame) in positions and np.all(np.isfinite(smooth[i]))
        }
        positions.update(moved)
        again = fragment_hull(contours_by_frame, cameras, positions, shape)
        if not again.ok:
            break
        mesh = again.mesh
    centred = centre_track(rows, mesh, cam_a, cam_b, level=level)
    return smooth_tracks(centred, motion), mesh
