"""Two-view visual hull of a fragment: viewing cones of its contours, intersected (manifold3d).

One camera's *viewing cone* of a fragment is the set of points whose image falls inside the
fragment's contour: the generalized cone with its apex at the camera centre and the
distortion-corrected contour as its cross-section. We build it as a closed solid, exactly:
the contour's undistorted normalized polygon ``(X/Z, Y/Z)`` (a :class:`manifold3d.CrossSection`,
which also cleans self-intersections and keeps holes) is extruded from ``Z = near`` to
``Z = far`` and warped by ``(x, y, z) → (x·z, y·z, z)``. Each side quad of the extrusion then
lies in the plane through the camera centre and two neighbouring contour rays, so the warped
solid *is* the truncated cone, not an approximation. ``near`` and ``far`` bracket the object:
the tracked point's depth ∓ ``depth_margin`` × the largest silhouette radius; a hull that
touches a truncation plane is rebuilt with twice the margin.

The paper's parallel extrusion (method ``"parallel"``) is kept for comparison: the contour,
scaled at the tracked point's depth, extruded along the optical axis (an orthographic prism).
It ignores perspective and overestimates the volume off the optical axis (DESIGN.md).

Across the frames of a track the fragment translates without rotating (this method's
assumption), so each frame's cones are moved into the *object frame* by the track's position
in that frame (``x_object = x_rig − p_frame``: the origin is the tracked point) and all of them
are intersected. Intersection is only as good as its worst frame, so frames are screened
first (see :func:`screen_frames`): a contour that touches the image border (truncated), that is
degenerate, or whose silhouette area — in mm², i.e. pixel area × (depth / f)², which is nearly
constant along a track for a fragment that does not rotate — differs from the track's median
in that camera by more than ``area_tolerance`` (partly occluded, merged with a neighbour,
a shadow or dust) is left out. Up to ``max_frames`` of the remaining frames, evenly spaced, are
intersected.

The hull volume is an *upper bound* of the true volume (the object lies inside every cone).
Its band comes from the same construction with every contour offset by ∓ ``pixel_band_px``
(round joins, so the dilated contour is the Minkowski sum with a disk): the ``+`` hull is the
bound that holds when each contour may be up to that far inside the true silhouette.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import cv2
import manifold3d
import numpy as np
import trimesh

from fragtrack.camera import distort_normalized, pixels_to_normalized, rig_to_camera
from fragtrack.config import ShapeConfig
from fragtrack.errors import InputError
from fragtrack.records import Camera

METHODS = ("cones", "parallel")
STATUS_OK = "ok"
STATUS_SINGLE_VIEW = "single_view"
STATUS_DEGENERATE = "degenerate"
STATUS_NO_FRAMES = "no_frames"
_MAX_DEPTH_RETRIES = 3
_ROUND_SEGMENTS = 16
_MIN_NEAR_FRACTION = 0.05


@dataclass(frozen=True, eq=False)
class View:
    """One camera's contour of the fragment in one frame, prepared for the hull.

    Attributes
    ----------
    camera : Camera
    contour_px : (N, 2) ndarray
        Distorted sub-pixel contour (OpenCV pixels), counter-clockwise in ``(u, v)``.
    depth_mm : float
        Depth of the tracked point in this camera.
    radius_mm : float
        Largest lateral distance (at ``depth_mm``) of a contour ray from the tracked point's ray.
    area_mm2 : float
        Silhouette area scaled to the tracked point's depth: normalized area × depth².
    """

    camera: Camera
    contour_px: np.ndarray
    depth_mm: float
    radius_mm: float
    area_mm2: float


@dataclass(frozen=True, eq=False)
class HullResult:
    """The visual hull of one fragment (track) and how it was made.

    Attributes
    ----------
    status : str
        ``"ok"``; ``"single_view"`` (no frame with two usable views); ``"degenerate"`` (the
        cones do not intersect in a solid); ``"no_frames"`` (no usable frame at all).
    reason : str
        Why the status is not ``"ok"`` (empty when it is).
    method : str
        ``"cones"`` or ``"parallel"``.
    mesh : trimesh.Trimesh or None
        Closed hull in the object frame (mm): ``x_rig = x_object + positions_mm[frame]``.
    volume_bound_mm3 : float
        Volume of the hull from the contours as given (NaN unless ok).
    volume_band_lo_mm3, volume_band_hi_mm3 : float
        Hull volumes with every contour offset by −/+ ``pixel_band_px``. ``volume_band_hi_mm3``
        is the bound that holds for contours up to that far inside the true silhouette.
    reference_frame : int or None
        The used frame nearest the middle of the track (its contours give the features).
    frames_used : tuple of int
        Frames whose cones were intersected.
    frame_flags : mapping of int to str
        ``"ok"``, ``"skipped"`` (usable, not needed within ``max_frames``), or the reasons a
        frame was left out (``"truncated:cam0"``, ``"area_outlier:cam1"``, ``"missing:cam1"``,
        ``"degenerate:cam0"``, ``"no_position"``, ``"behind_camera:cam0"``), joined by ``;``.
    camera_ids : tuple of str
        Cameras that contributed.
    features : mapping of str to float
        Observable features of the silhouettes and the hull for the shape prior
        (see :mod:`fragtrack.shape.prior`).
    """

    status: str
    reason: str
    method: str
    mesh: trimesh.Trimesh | None
    volume_bound_mm3: float
    volume_band_lo_mm3: float
    volume_band_hi_mm3: float
    reference_frame: int | None
    frames_used: tuple[int, ...]
    frame_flags: Mapping[int, str]
    camera_ids: tuple[str, ...]
    features: Mapping[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == STATUS_OK


def signed_area(polygon: np.ndarray) -> float:
    """Shoelace area of a closed (N, 2) polygon: > 0 when counter-clockwise in its axes."""
    x, y = polygon[:, 0], polygon[:, 1]
    return float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) / 2.0


def _as_contour(contour: object, name: str) -> np.ndarray:
    array = np.asarray(contour, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 2:
        raise InputError(f"has shape {array.shape}", field=name, expected="shape (N, 2)")
    if not np.all(np.isfinite(array)):
        raise InputError("contains NaN or infinity", field=name, expected="finite pixels")
    return array


def _pixel_section(contour_px: np.ndarray, offset_px: float, simplify_px: float):
    """The contour as a clean CrossSection in pixels, offset by ``offset_px`` (round joins)."""
    polygon = contour_px if signed_area(contour_px) > 0 else contour_px[::-1]
    section = manifold3d.CrossSection([np.ascontiguousarray(polygon)], manifold3d.FillRule.Positive)
    if offset_px:
        section = section.offset(
            offset_px, manifold3d.JoinType.Round, circular_segments=_ROUND_SEGMENTS
        )
    if simplify_px > 0:
        section = section.simplify(simplify_px)
    return section


def _normalized_section(camera: Camera, section_px) -> manifold3d.CrossSection:
    """Undistort every vertex of a pixel CrossSection to normalized coordinates × fx.

    Scaling by fx keeps the numbers pixel-sized (CrossSection works to a fixed precision).
    Undistortion preserves orientation, so outer contours and holes stay what they were.
    """
    polygons = [
        np.ascontiguousarray(pixels_to_normalized(camera, np.asarray(p)) * camera.fx)
        for p in section_px.to_polygons()
        if len(p) >= 3
    ]
    return manifold3d.CrossSection(polygons, manifold3d.FillRule.Positive)


def viewing_solid(
    view: View,
    *,
    near_mm: float,
    far_mm: float,
    object_from_rig_shift_mm: np.ndarray,
    method: str = "cones",
    offset_px: float = 0.0,
    simplify_px: float = 0.01,
) -> manifold3d.Manifold:
    """One camera's viewing cone (or parallel prism) of a contour, in the object frame.

    Parameters
    ----------
    view : View
        The contour and its camera.
    near_mm, far_mm : float
        Truncation depths in the camera frame, ``0 < near < far``.
    object_from_rig_shift_mm : (3,) ndarray
        ``x_object = x_rig + shift`` (minus the tracked position of this frame).
    method : {"cones", "parallel"}
    offset_px : float
        Offset of the contour in pixels (> 0 dilates) before undistortion.
    simplify_px : float
        Simplification tolerance of the pixel contour.

    Returns
    -------
    manifold3d.Manifold
        Closed solid (empty when the offset contour vanishes).
    """
    if method not in METHODS:
        raise InputError(f"is {method!r}", field="method", expected=f"one of {list(METHODS)}")
    if not 0 < near_mm < far_mm:
        raise InputError(f"are {near_mm}, {far_mm}", field="near_mm, far_mm", expected="0<near<far")
    camera = view.camera
    section = _normalized_section(camera, _pixel_section(view.contour_px, offset_px, simplify_px))
    if section.is_empty():
        return manifold3d.Manifold()
    solid = section.extrude(far_mm - near_mm).translate((0.0, 0.0, near_mm))
    scale = 1.0 / camera.fx
    if method == "cones":

        def to_cone(points: np.ndarray) -> np.ndarray:
            out = np.array(points, dtype=np.float64)
            out[:, :2] *= out[:, 2:3] * scale
            return out

        solid = solid.warp_batch(to_cone)
    else:
        lateral = view.depth_mm * scale
        solid = solid.scale((lateral, lateral, 1.0))
    rig_from_cam = camera.rig_from_cam
    transform = np.column_stack(
        [rig_from_cam[:3, :3], rig_from_cam[:3, 3] + np.asarray(object_from_rig_shift_mm)]
    )
    return solid.transform(transform)


def manifold_to_trimesh(solid: manifold3d.Manifold) -> trimesh.Trimesh:
    """A trimesh of a manifold3d solid (double precision vertices, shared indices)."""
    mesh = solid.to_mesh64()
    vertices = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    faces = np.asarray(mesh.tri_verts, dtype=np.int64)
    return trimesh.Trimesh(vertices=vertices, faces=faces, process=False)


def _border_distance(contour: np.ndarray, camera: Camera) -> float:
    u, v = contour[:, 0], contour[:, 1]
    return float(
        min(
            u.min() + 0.5,
            v.min() + 0.5,
            camera.width - 0.5 - u.max(),
            camera.height - 0.5 - v.max(),
        )
    )


def _prepare_view(
    camera: Camera, contour: np.ndarray, position_mm: np.ndarray, config: ShapeConfig
) -> tuple[View | None, str]:
    """A View, or None and the reason the contour cannot be used."""
    cid = camera.camera_id
    if len(contour) < 3 or abs(signed_area(contour)) < config.min_area_px:
        return None, f"degenerate:{cid}"
    if _border_distance(contour, camera) < config.border_margin_px:
        return None, f"truncated:{cid}"
    point_cam = rig_to_camera(camera, position_mm[None, :])[0]
    depth = float(point_cam[2])
    if depth <= 0:
        return None, f"behind_camera:{cid}"
    # Screening works in pixels (undistorting every contour of a long track costs more than
    # the hull): the lens's local scale at the tracked point, |det| of the distortion's
    # Jacobian there (finite differences), turns pixel areas into normalized ones; the radius
    # gets a 10 % allowance for the scale's variation over the silhouette (the cones' depth
    # limits are checked after the intersection anyway).
    xy = point_cam[:2] / depth
    step = 1e-6
    probes = distort_normalized(xy + np.array([[0.0, 0.0], [step, 0.0], [0.0, step]]), camera.dist)
    jacobian = np.column_stack([probes[1] - probes[0], probes[2] - probes[0]]) / step
    local_scale = abs(float(np.linalg.det(jacobian)))
    uv = np.array([camera.fx * probes[0, 0] + camera.cx, camera.fy * probes[0, 1] + camera.cy])
    pixel_radius = float(np.max(np.linalg.norm(contour - uv, axis=1)))
    radius = 1.1 * pixel_radius / min(camera.fx, camera.fy) / np.sqrt(local_scale) * depth
    area = abs(signed_area(contour)) / (camera.fx * camera.fy * local_scale) * depth * depth
    oriented = contour if signed_area(contour) > 0 else contour[::-1]
    return View(camera, np.ascontiguousarray(oriented), depth, radius, area), ""


def screen_frames(
    contours_by_frame: Mapping[int, Mapping[str, np.ndarray]],
    cameras: Mapping[str, Camera],
    positions_mm: Mapping[int, np.ndarray],
    config: ShapeConfig,
) -> tuple[dict[int, dict[str, View]], dict[int, str]]:
    """Prepare every frame's views and leave out the frames that would spoil the hull.

    Returns
    -------
    usable : dict of int to dict of str to View
        Frames with at least two usable views, all within the area tolerance.
    flags : dict of int to str
        Every frame of ``contours_by_frame``: ``"ok"`` or why it was left out.
    """
    flags: dict[int, str] = {}
    candidates: dict[int, dict[str, View]] = {}
    for frame in sorted(contours_by_frame):
        position = positions_mm.get(frame)
        position = None if position is None else np.asarray(position, dtype=np.float64)
        if position is None or position.shape != (3,) or not np.all(np.isfinite(position)):
            flags[frame] = "no_position"
            continue
        views: dict[str, View] = {}
        reasons: list[str] = []
        given = contours_by_frame[frame]
        for cid, camera in cameras.items():
            contour = given.get(cid)
            if contour is None:
                reasons.append(f"missing:{cid}")
                continue
            try:
                array = _as_contour(contour, f"contours[{frame}][{cid}]")
            except InputError:
                reasons.append(f"degenerate:{cid}")
                continue
            view, reason = _prepare_view(camera, array, position, config)
            if view is None:
                reasons.append(reason)
            else:
                views[cid] = view
        if len(views) < 2:
            flags[frame] = ";".join(reasons) or "single_view"
            continue
        candidates[frame] = views
        flags[frame] = ";".join(reasons) or "ok"
    # area outliers, per camera, against the median over the candidate frames
    usable: dict[int, dict[str, View]] = {}
    medians = {
        cid: float(np.median([v[cid].area_mm2 for v in candidates.values() if cid in v]))
        for cid in cameras
        if any(cid in v for v in candidates.values())
    }
    for frame, views in candidates.items():
        kept = {
            cid: view
            for cid, view in views.items()
            if abs(view.area_mm2 / medians[cid] - 1.0) <= config.area_tolerance
        }
        outliers = [f"area_outlier:{cid}" for cid in views if cid not in kept]
        if outliers:
            previous = [] if flags[frame] == "ok" else [flags[frame]]
            flags[frame] = ";".join(previous + outliers)
        if len(kept) >= 2 and not outliers:
            usable[frame] = kept
    return usable, flags


def _select(frames: list[int], max_frames: int) -> list[int]:
    if len(frames) <= max_frames:
        return frames
    index = np.unique(np.round(np.linspace(0, len(frames) - 1, max_frames)).astype(int))
    return [frames[i] for i in index]


def _depth_limits(views: Mapping[str, View], margin: float) -> dict[str, tuple[float, float]]:
    half = margin * max(view.radius_mm for view in views.values())
    return {
        cid: (max(view.depth_mm - half, _MIN_NEAR_FRACTION * view.depth_mm), view.depth_mm + half)
        for cid, view in views.items()
    }


def _build(
    usable: Mapping[int, Mapping[str, View]],
    positions: Mapping[int, np.ndarray],
    limits: Mapping[int, Mapping[str, tuple[float, float]]],
    method: str,
    offset_px: float,
    simplify_px: float,
) -> manifold3d.Manifold:
    solids = [
        viewing_solid(
            view,
            near_mm=limits[frame][cid][0],
            far_mm=limits[frame][cid][1],
            object_from_rig_shift_mm=-positions[frame],
            method=method,
            offset_px=offset_px,
            simplify_px=simplify_px,
        )
        for frame, views in usable.items()
        for cid, view in views.items()
    ]
    if any(solid.is_empty() for solid in solids):
        return manifold3d.Manifold()
    return manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Intersect)


def _touches_limits(
    mesh: trimesh.Trimesh,
    usable: Mapping[int, Mapping[str, View]],
    positions: Mapping[int, np.ndarray],
    limits: Mapping[int, Mapping[str, tuple[float, float]]],
) -> bool:
    for frame, views in usable.items():
        for cid, view in views.items():
            depth = rig_to_camera(view.camera, mesh.vertices + positions[frame])[:, 2]
            near, far = limits[frame][cid]
            tolerance = 1e-6 * far
            if depth.min() <= near + tolerance or depth.max() >= far - tolerance:
                return True
    return False


def band_rate_mm3_per_px(
    mesh: trimesh.Trimesh,
    usable: Mapping[int, Mapping[str, View]],
    positions: Mapping[int, np.ndarray],
    method: str = "cones",
) -> float:
    """Rate of change of the hull volume with an outward offset of every contour (mm³/px).

    Each face of the hull lies on one frame's cone of one camera: the one whose ray through
    the face is most nearly in the face's plane. Offsetting that contour by δ pixels moves the
    cone's face along its normal by ``δ · z · |n_xy| / f`` (``z`` the face's depth, ``n_xy``
    the in-image part of its unit normal in camera coordinates, ``f`` the focal length), so
    ``dV/dδ = Σ A · z · |n_xy| / f`` over the cone faces (caps never reach the hull). Exact to
    first order in δ; the second-order term is of relative size (δ / silhouette size)².
    For ``method="parallel"`` the rays are the optical axes.
    """
    centres = mesh.triangles_center
    normals = mesh.face_normals
    areas = mesh.area_faces
    best_cos = np.full(len(areas), np.inf)
    rate = np.zeros(len(areas))
    for frame, views in usable.items():
        for view in views.values():
            camera = view.camera
            normals_cam = normals @ camera.rotation_cam_from_rig.T
            if method == "cones":
                points_cam = rig_to_camera(camera, centres + positions[frame])
                rays = points_cam / np.linalg.norm(points_cam, axis=1, keepdims=True)
                depth = points_cam[:, 2]
            else:
                rays = np.broadcast_to([0.0, 0.0, 1.0], normals_cam.shape)
                depth = np.full(len(areas), view.depth_mm)
            cos = np.abs(np.einsum("ij,ij->i", normals_cam, rays))
            closer = cos < best_cos
            best_cos[closer] = cos[closer]
            in_image = np.linalg.norm(normals_cam[:, :2], axis=1)
            rate[closer] = (areas * depth * in_image / camera.fx)[closer]
    return float(rate.sum())


def _silhouette_shape(contour: np.ndarray) -> tuple[float, float, float]:
    """Solidity (area / convex area), rectangularity (area / min-area box) and aspect
    (short / long side of that box) of a contour."""
    points = contour.astype(np.float32)
    area = abs(signed_area(contour))
    convex = cv2.contourArea(cv2.convexHull(points))
    (_, _), (w, h), _ = cv2.minAreaRect(points)
    return area / convex, area / max(w * h, 1e-12), min(w, h) / max(w, h, 1e-12)


def rectangularity_gap_log(rectangularity: float) -> float:
    """``ln(max(1 − rectangularity, 1e-4))`` (the floor: contour noise of a sub-pixel outline)."""
    return float(np.log(max(1.0 - rectangularity, 1e-4)))


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    cosine = np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))))


def hull_features(
    mesh: trimesh.Trimesh,
    usable: Mapping[int, Mapping[str, View]],
    positions: Mapping[int, np.ndarray],
) -> dict[str, float]:
    """Observable features of a hull and its silhouettes (inputs of the shape prior).

    - ``solidity``: silhouette area / its convex hull's, median over frames, mean over cameras
      (< 1 for dented, non-convex outlines);
    - ``rectangularity``: silhouette area / its minimum-area rectangle (π/4 for an ellipse,
      1 for a rectangle);
    - ``rectangularity_gap_log``: ``ln(max(1 − rectangularity, 1e-4))``, how far the
      silhouettes are from rectangles on a log scale (a box whose faces face both cameras is
      at −5…−9; its hull's excess over the box grows with the sliver of side faces each view
      sees, which is what keeps its silhouettes from being rectangles);
    - ``aspect``: short / long side of that rectangle;
    - ``hull_convexity``: hull volume / its convex hull's volume;
    - ``hull_sphericity``: π^(1/3) (6 V)^(2/3) / A of the hull;
    - ``view_angle_deg``: angle between the two first cameras' rays to the tracked point
      (median over frames);
    - ``view_spread_deg``: largest change of a camera's viewing direction over the used frames;
    - ``frames``: number of frames intersected.
    """
    per_camera: dict[str, list[tuple[float, float, float]]] = {}
    rays: dict[str, list[np.ndarray]] = {}
    angles = []
    for frame, views in usable.items():
        directions = []
        for cid, view in views.items():
            per_camera.setdefault(cid, []).append(_silhouette_shape(view.contour_px))
            ray = positions[frame] - view.camera.center_rig_mm
            rays.setdefault(cid, []).append(ray / np.linalg.norm(ray))
            directions.append(ray)
        angles.append(_angle_deg(directions[0], directions[1]))
    medians = np.array([np.median(np.array(v), axis=0) for v in per_camera.values()])
    spread = 0.0
    for directions in rays.values():
        d = np.array(directions)
        spread = max(spread, float(np.degrees(np.arccos(np.clip((d @ d.T).min(), -1, 1)))))
    volume, area = float(mesh.volume), float(mesh.area)
    return {
        "solidity": float(medians[:, 0].mean()),
        "rectangularity": float(medians[:, 1].mean()),
        "rectangularity_gap_log": rectangularity_gap_log(float(medians[:, 1].mean())),
        "aspect": float(medians[:, 2].mean()),
        "hull_convexity": volume / float(mesh.convex_hull.volume),
        "hull_sphericity": float(np.pi ** (1 / 3) * (6 * volume) ** (2 / 3) / area),
        "view_angle_deg": float(np.median(angles)),
        "view_spread_deg": spread,
        "frames": float(len(usable)),
    }


def _failed(
    status: str, reason: str, method: str, flags: dict[int, str], frames: tuple[int, ...] = ()
) -> HullResult:
    nan = float("nan")
    return HullResult(status, reason, method, None, nan, nan, nan, None, frames, flags, (), {})


def _check_config(config: ShapeConfig) -> None:
    if config.method not in METHODS:
        raise InputError(
            f"is {config.method!r}", field="shape.method", expected=f"one of {list(METHODS)}"
        )
    if config.band not in ("linear", "exact"):
        raise InputError(f"is {config.band!r}", field="shape.band", expected="linear or exact")
    checks = {
        "pixel_band_px": config.pixel_band_px >= 0,
        "depth_margin": config.depth_margin > 0,
        "max_frames": config.max_frames >= 1,
        "area_tolerance": config.area_tolerance > 0,
        "border_margin_px": config.border_margin_px >= 0,
        "min_area_px": config.min_area_px > 0,
        "simplify_px": config.simplify_px >= 0,
    }
    for name, ok in checks.items():
        if not ok:
            raise InputError(
                f"is {getattr(config, name)}", field=f"shape.{name}", expected="a positive value"
            )


def fragment_hull(
    contours_by_frame: Mapping[int, Mapping[str, np.ndarray]],
    cameras: Mapping[str, Camera],
    positions_mm: Mapping[int, np.ndarray],
    config: ShapeConfig | None = None,
) -> HullResult:
    """The visual hull of one fragment over the frames of its track.

    Parameters
    ----------
    contours_by_frame : mapping of int to mapping of str to (N, 2) array
        Per frame, per camera id, the fragment's distorted sub-pixel outer contour (pixels,
        OpenCV convention, closed implicitly). A camera may be absent in a frame.
    cameras : mapping of str to Camera
        The calibrated cameras (pose in the rig frame).
    positions_mm : mapping of int to (3,) array
        The track's position in the rig frame per frame (triangulated or smoothed, mm); the
        object frame's origin is this point.
    config : ShapeConfig, optional
        Method, pixel band, depth margin, frame screening.

    Returns
    -------
    HullResult
        The hull (status ``"ok"``) or a status and reason; never raises for data that does
        not make a hull (one view only, degenerate or non-overlapping contours).
    """
    config = config or ShapeConfig()
    _check_config(config)
    if len(cameras) < 2:
        flags = dict.fromkeys(sorted(contours_by_frame), "single_view")
        return _failed(STATUS_SINGLE_VIEW, "fewer than two cameras", config.method, flags)
    for cid, camera in cameras.items():
        if not isinstance(camera, Camera):
            raise InputError(f"is {type(camera).__name__}", field=f"cameras[{cid}]")
    usable, flags = screen_frames(contours_by_frame, cameras, positions_mm, config)
    if not usable:
        reasons = sorted(set(flags.values()))
        parts = {part.split(":")[0] for reason in reasons for part in reason.split(";")}
        if parts and parts <= {"missing", "single_view"}:
            status = STATUS_SINGLE_VIEW
        elif parts and parts <= {"missing", "single_view", "degenerate"}:
            status = STATUS_DEGENERATE
        else:
            status = STATUS_NO_FRAMES
        detail = "; ".join(reasons) if reasons else "no frames given"
        return _failed(status, f"no frame with two usable views ({detail})", config.method, flags)
    frames = _select(sorted(usable), config.max_frames)
    for frame in usable:
        if frame not in frames:
            flags[frame] = "skipped"
    usable = {frame: usable[frame] for frame in frames}
    positions = {f: np.asarray(positions_mm[f], dtype=np.float64) for f in frames}
    margin = config.depth_margin
    for _ in range(_MAX_DEPTH_RETRIES):
        limits = {f: _depth_limits(views, margin) for f, views in usable.items()}
        solid = _build(usable, positions, limits, config.method, 0.0, config.simplify_px)
        if solid.is_empty() or solid.volume() <= 0:
            return _failed(
                STATUS_DEGENERATE,
                "the viewing cones do not intersect in a solid (contours inconsistent "
                "with the track's positions?)",
                config.method,
                flags,
                tuple(frames),
            )
        mesh = manifold_to_trimesh(solid)
        if not _touches_limits(mesh, usable, positions, limits):
            break
        margin *= 2.0
    else:
        return _failed(
            STATUS_DEGENERATE,
            f"the hull still reaches the cones' truncation planes at {margin / 2:g}× the "
            "silhouette radius (positions inconsistent with the contours?)",
            config.method,
            flags,
            tuple(frames),
        )
    volume = float(solid.volume())
    band = config.pixel_band_px
    if config.band == "exact":
        hi = _build(usable, positions, limits, config.method, band, config.simplify_px)
        lo = _build(usable, positions, limits, config.method, -band, config.simplify_px)
        volume_hi = float(hi.volume())
        volume_lo = 0.0 if lo.is_empty() else float(lo.volume())
    else:
        rate = band_rate_mm3_per_px(mesh, usable, positions, config.method)
        volume_hi = volume + band * rate
        volume_lo = max(volume - band * rate, 0.0)
    cids = tuple(sorted({cid for views in usable.values() for cid in views}))
    reference = frames[len(frames) // 2]
    return HullResult(
        status=STATUS_OK,
        reason="",
        method=config.method,
        mesh=mesh,
        volume_bound_mm3=volume,
        volume_band_lo_mm3=volume_lo,
        volume_band_hi_mm3=volume_hi,
        reference_frame=reference,
        frames_used=tuple(frames),
        frame_flags=flags,
        camera_ids=cids,
        features=hull_features(mesh, usable, positions),
    )


def two_view_hull(
    contours: Mapping[str, np.ndarray],
    cameras: Mapping[str, Camera],
    position_mm: np.ndarray,
    config: ShapeConfig | None = None,
) -> HullResult:
    """The hull of one frame: :func:`fragment_hull` with a single frame (numbered 0)."""
    return fragment_hull({0: contours}, cameras, {0: np.asarray(position_mm)}, config)
