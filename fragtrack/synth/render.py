"""Ray-cast rendering of fragments into one camera's image, with exact instance masks.

For each fragment the rays of the pixels inside its projected convex hull (grown by 2 px, within
its screen box) are cast against its mesh with Embree (``embreex``), in the fragment's object
frame (so that one BVH per fragment serves every frame and pose). Rays follow the camera's lens
distortion: they are the :func:`fragtrack.camera.pixels_to_normalized` directions of the
pixels. The nearest hit over all fragments gives the instance id (the mask, at pixel centres)
and the shading (Lambert, with the fragment's solid texture). Pixels on a silhouette or
instance edge (whose 3×3 neighbourhood is not one instance) are supersampled on an ``s × s``
grid, so that the rendered grey values carry the sub-pixel silhouette (coverage) honestly.
Behind the fragments is the camera's lit backdrop; in the ``shadow`` scenario backdrop pixels
whose ray to a light is blocked by a fragment lose that light. Not modelled: shadows cast by
one fragment on another (each fragment is shaded as if alone), self-shadowing of concave rocks
beyond the Lambert term, and motion blur (the recorded exposure of 2 µs makes it < 0.25 px).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from fragtrack.camera import pixels_to_normalized, project
from fragtrack.errors import InputError
from fragtrack.records import Camera
from fragtrack.synth.shading import Backdrop, Light, backdrop_irradiance, lambert
from fragtrack.synth.shapes import Shape
from fragtrack.synth.texture import SolidTexture

_BOX_PAD_PX = 2
_EMBREE_NO_HIT = -1


@dataclass(frozen=True, eq=False)
class CameraView:
    """A camera with the viewing rays of all its pixel centres, computed once.

    Attributes
    ----------
    camera : Camera
    normalized : (H, W, 2) ndarray of float64
        Undistorted normalized coordinates ``(X/Z, Y/Z)`` of each pixel centre.
    directions_cam : (H, W, 3) ndarray of float32
        Unit ray directions in the camera frame.
    """

    camera: Camera
    normalized: np.ndarray
    directions_cam: np.ndarray
    jacobian: np.ndarray

    @staticmethod
    def of(camera: Camera) -> CameraView:
        v, u = np.mgrid[0 : camera.height, 0 : camera.width].astype(np.float64)
        xy = pixels_to_normalized(camera, np.column_stack([u.ravel(), v.ravel()]))
        normalized = xy.reshape(camera.height, camera.width, 2)
        directions = np.concatenate([normalized, np.ones((*normalized.shape[:2], 1))], axis=2)
        directions /= np.linalg.norm(directions, axis=2, keepdims=True)
        d_dv, d_du = np.gradient(normalized, axis=(0, 1))
        jacobian = np.stack([d_du, d_dv], axis=-1)
        return CameraView(camera, normalized, directions.astype(np.float32), jacobian)

    def directions_near(self, u: np.ndarray, v: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """Unit camera-frame rays at sub-pixel offsets around pixel centres.

        The normalized coordinates are smooth in the pixel position: to first order
        ``xy(u + du, v + dv) = xy(u, v) + J (du, dv)`` with the per-pixel Jacobian ``J``
        (central differences); the neglected second-order term of Brown distortion is below
        1e-5 px at ±0.5 px, so this replaces the Newton undistortion of every sub-sample.

        Parameters
        ----------
        u, v : (N,) ndarray of int
            Pixel columns and rows.
        offsets : (S, 2) ndarray
            Sub-pixel offsets (du, dv) in pixels.

        Returns
        -------
        (N * S, 3) ndarray of float32
            Rays ordered pixel-major (the S sub-samples of pixel 0 first).
        """
        centre = self.normalized[v, u]
        jac = self.jacobian[v, u]
        xy = (
            centre[:, None, :]
            + jac[:, None, :, 0] * offsets[None, :, 0:1]
            + jac[:, None, :, 1] * offsets[None, :, 1:2]
        )
        xy = xy.reshape(-1, 2)
        directions = np.column_stack([xy, np.ones(len(xy))])
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        return directions.astype(np.float32)


@dataclass(eq=False)
class FragmentModel:
    """A fragment ready to render: its shape, texture and Embree scene (object frame).

    Parameters
    ----------
    fragment_id : int
        Instance id written into the masks (≥ 1).
    shape : Shape
    texture : SolidTexture
    """

    fragment_id: int
    shape: Shape
    texture: SolidTexture
    _scene: object = field(init=False, repr=False)
    _face_normals: np.ndarray = field(init=False, repr=False)
    _vertex_normals: np.ndarray = field(init=False, repr=False)
    _faces: np.ndarray = field(init=False, repr=False)
    _hull: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if int(self.fragment_id) != self.fragment_id or not 1 <= self.fragment_id <= 65535:
            raise InputError(
                f"is {self.fragment_id}", field="fragment_id", expected="an integer 1–65535"
            )
        mesh = self.shape.mesh
        self._scene = rtcore_scene.EmbreeScene()
        TriangleMesh(
            scene=self._scene,
            vertices=np.ascontiguousarray(mesh.vertices, dtype=np.float32),
            indices=np.ascontiguousarray(mesh.faces, dtype=np.int32),
        )
        self._faces = np.asarray(mesh.faces)
        self._face_normals = np.asarray(mesh.face_normals, dtype=np.float32)
        self._vertex_normals = np.asarray(mesh.vertex_normals, dtype=np.float32)
        self._hull = np.asarray(mesh.convex_hull.vertices, dtype=np.float64)

    @property
    def hull_vertices(self) -> np.ndarray:
        """(M, 3) vertices of the convex hull, object frame (mm)."""
        return self._hull

    def intersect(
        self, origin_obj: np.ndarray, directions_obj: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Nearest hits of rays from one origin.

        Parameters
        ----------
        origin_obj : (3,) or (N, 3) ndarray
            Ray origin(s) in the object frame.
        directions_obj : (N, 3) ndarray
            Unit directions in the object frame.

        Returns
        -------
        hit : (N,) bool
        distance : (N,) float32
            Distance to the hit along the ray (``inf`` where none).
        face : (N,) int32
            Triangle index (−1 where none).
        barycentric : (N, 2) float32
            Embree's ``(u, v)`` of the hit in its triangle.
        """
        directions = np.ascontiguousarray(directions_obj, dtype=np.float32)
        origins = np.ascontiguousarray(
            np.broadcast_to(np.asarray(origin_obj, dtype=np.float32), directions.shape)
        )
        result = self._scene.run(origins, directions, output=1)
        face = result["primID"].astype(np.int32)
        hit = result["geomID"] != _EMBREE_NO_HIT
        face[~hit] = -1
        distance = np.where(hit, result["tfar"], np.inf).astype(np.float32)
        barycentric = np.column_stack([result["u"], result["v"]]).astype(np.float32)
        return hit, distance, face, barycentric

    def occludes(self, origins_obj: np.ndarray, directions_obj: np.ndarray) -> np.ndarray:
        """(N,) whether rays from (N, 3) origins along (N, 3) directions hit the fragment."""
        directions = np.ascontiguousarray(directions_obj, dtype=np.float32)
        origins = np.ascontiguousarray(origins_obj, dtype=np.float32)
        return self._scene.run(origins, directions, query="OCCLUDED") != _EMBREE_NO_HIT

    def surface(
        self,
        origin_obj: np.ndarray,
        directions_obj: np.ndarray,
        distance: np.ndarray,
        face: np.ndarray,
        barycentric: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Albedo (N,) and unit object-frame normal (N, 3) at the hits of :meth:`intersect`."""
        points = origin_obj + directions_obj * distance[:, None]
        albedo = self.texture.sample(points)
        if self.shape.smooth:
            corners = self._faces[face]
            u, v = barycentric[:, 0:1], barycentric[:, 1:2]
            normals = (
                self._vertex_normals[corners[:, 0]] * (1 - u - v)
                + self._vertex_normals[corners[:, 1]] * u
                + self._vertex_normals[corners[:, 2]] * v
            )
            normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        else:
            normals = self._face_normals[face]
        return albedo, normals


@dataclass(frozen=True, eq=False)
class ViewRender:
    """One rendered view before sensor effects.

    Attributes
    ----------
    radiance : (H, W) ndarray of float32
        Scene radiance per pixel (backdrop and fragments, silhouettes anti-aliased).
    mask : (H, W) ndarray of uint16
        Instance id of the nearest fragment at each pixel centre, 0 for the backdrop.
    coverage : (H, W) ndarray of float32
        Fraction of each pixel covered by any fragment (0–1).
    full_area_px : dict of int to int
        Per fragment id, its pixel-centre silhouette area ignoring the other fragments.
    truncated : dict of int to bool
        Per fragment id, whether its silhouette touches the image border.
    boxes : dict of int to (int, int, int, int)
        Per fragment id, the inclusive pixel box ``(u0, v0, u1, v1)`` that holds its whole
        silhouette (its screen box, clipped to the image).
    """

    radiance: np.ndarray
    mask: np.ndarray
    coverage: np.ndarray
    full_area_px: dict[int, int]
    truncated: dict[int, bool]
    boxes: dict[int, tuple[int, int, int, int]]


def _rotate(vectors: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """(N, 3) float32 ``vectors @ rotation.T`` (column by column: several times faster than a
    BLAS call with an inner dimension of 3)."""
    r = np.asarray(rotation, dtype=np.float32)
    return vectors[:, 0:1] * r[:, 0] + vectors[:, 1:2] * r[:, 1] + vectors[:, 2:3] * r[:, 2]


def _screen_box(camera: Camera, points_rig: np.ndarray) -> tuple[int, int, int, int] | None:
    """Inclusive pixel box (u0, v0, u1, v1) around projected points, clipped; None if outside."""
    uv, depth = project(camera, points_rig, return_depth=True)
    if np.all(depth <= 1e-6):
        return None
    if np.any(depth <= 1e-6):
        u0, v0, u1, v1 = 0, 0, camera.width - 1, camera.height - 1
    else:
        u0 = int(np.floor(uv[:, 0].min())) - _BOX_PAD_PX
        v0 = int(np.floor(uv[:, 1].min())) - _BOX_PAD_PX
        u1 = int(np.ceil(uv[:, 0].max())) + _BOX_PAD_PX
        v1 = int(np.ceil(uv[:, 1].max())) + _BOX_PAD_PX
    u0, v0 = max(u0, 0), max(v0, 0)
    u1, v1 = min(u1, camera.width - 1), min(v1, camera.height - 1)
    if u0 > u1 or v0 > v1:
        return None
    return u0, v0, u1, v1


def _footprint(
    camera: Camera, points_rig: np.ndarray, box: tuple[int, int, int, int]
) -> np.ndarray:
    """(H_box, W_box) bool: the pixels of ``box`` inside the projected convex hull of the points.

    The hull of the projected vertices of a convex hull holds the silhouette up to the bow of
    its edges under lens distortion (< 0.1 px for the lenses here); it is grown by
    :data:`_BOX_PAD_PX` pixels, so no pixel whose ray can hit the object is left out.
    """
    u0, v0, u1, v1 = box
    shape = (v1 - v0 + 1, u1 - u0 + 1)
    uv, depth = project(camera, points_rig, return_depth=True)
    if np.any(depth <= 1e-6):
        return np.ones(shape, dtype=bool)
    hull = cv2.convexHull((uv - [u0, v0]).astype(np.float32))
    canvas = np.zeros(shape, dtype=np.uint8)
    cv2.fillConvexPoly(canvas, np.round(hull * 16).astype(np.int32), 1, cv2.LINE_8, shift=4)
    size = 2 * _BOX_PAD_PX + 1
    return cv2.dilate(canvas, np.ones((size, size), dtype=np.uint8)) > 0


def _edge_pixels(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels whose 3×3 neighbourhood holds more than one instance id."""
    padded = np.pad(mask, 1, mode="edge")
    height, width = mask.shape
    edge = np.zeros(mask.shape, dtype=bool)
    for dv in (0, 1, 2):
        for du in (0, 1, 2):
            if dv == 1 and du == 1:
                continue
            edge |= padded[dv : dv + height, du : du + width] != mask
    return edge


@dataclass(frozen=True)
class _Placed:
    model: FragmentModel
    box: tuple[int, int, int, int]
    footprint: np.ndarray
    origin_obj: np.ndarray
    obj_from_cam: np.ndarray
    rig_from_obj: np.ndarray


def _background(
    view: CameraView,
    backdrop: Backdrop,
    lights: tuple[Light, ...],
    placed: list[_Placed],
    shadows: bool,
) -> np.ndarray:
    """(H, W) backdrop radiance, with the fragments' cast shadows when ``shadows``."""
    ambient, parts = backdrop_irradiance(backdrop, lights)
    radiance = backdrop.albedo * np.float32(ambient + sum(parts))
    if not shadows:
        return radiance
    camera = view.camera
    rig_from_cam = camera.rig_from_cam
    centre = camera.center_rig_mm
    for light, part in zip(lights, parts, strict=True):
        if part <= 0.0:
            continue
        lit_cos = float(light.direction_rig @ backdrop.normal)
        shadowed = np.zeros(radiance.shape, dtype=bool)
        for item in placed:
            hull_rig = (
                item.model.hull_vertices @ item.rig_from_obj[:3, :3].T + item.rig_from_obj[:3, 3]
            )
            # the hull's shadow on the plane: move each vertex along -light to the plane
            along = ((backdrop.point_mm - hull_rig) @ backdrop.normal) / lit_cos
            on_plane = hull_rig + along[:, None] * light.direction_rig
            box = _screen_box(camera, on_plane)
            if box is None:
                continue
            u0, v0, u1, v1 = box
            inside = _footprint(camera, on_plane, box)
            rays = _rotate(
                view.directions_cam[v0 : v1 + 1, u0 : u1 + 1][inside], rig_from_cam[:3, :3]
            )
            reach = ((backdrop.point_mm - centre) @ backdrop.normal) / (rays @ backdrop.normal)
            points = centre + rays * reach[:, None]
            obj_from_rig = np.linalg.inv(item.rig_from_obj)
            origins = _rotate(points.astype(np.float32), obj_from_rig[:3, :3]) + obj_from_rig[:3, 3]
            toward = np.broadcast_to(obj_from_rig[:3, :3] @ light.direction_rig, origins.shape)
            blocked = np.zeros(inside.shape, dtype=bool)
            blocked[inside] = item.model.occludes(origins, toward)
            shadowed[v0 : v1 + 1, u0 : u1 + 1] |= blocked
        radiance = np.where(shadowed, radiance - backdrop.albedo * np.float32(part), radiance)
    return radiance.astype(np.float32)


def _shade(
    item: _Placed,
    directions_cam: np.ndarray,
    lights: tuple[Light, ...],
) -> tuple[np.ndarray, np.ndarray]:
    """Distance (N,) and radiance (N,) of camera rays (N, 3) on one fragment (inf/0 = miss)."""
    directions_obj = _rotate(directions_cam, item.obj_from_cam[:3, :3])
    hit, distance, face, barycentric = item.model.intersect(item.origin_obj, directions_obj)
    radiance = np.zeros(len(directions_cam), dtype=np.float32)
    if np.any(hit):
        albedo, normals = item.model.surface(
            item.origin_obj.astype(np.float32),
            directions_obj[hit],
            distance[hit],
            face[hit],
            barycentric[hit],
        )
        normals_rig = _rotate(normals, item.rig_from_obj[:3, :3])
        radiance[hit] = albedo * lambert(normals_rig, lights)
    return distance, radiance


def render_view(
    view: CameraView,
    fragments: list[FragmentModel],
    rig_from_object: list[np.ndarray],
    *,
    backdrop: Backdrop,
    lights: tuple[Light, ...],
    shadows: bool = False,
    supersampling: int = 4,
) -> ViewRender:
    """Render the fragments at their poses into one camera's view.

    Parameters
    ----------
    view : CameraView
        The camera and its pixel rays.
    fragments : list of FragmentModel
        The fragments (ids must be unique).
    rig_from_object : list of (4, 4) ndarray
        Each fragment's pose in this frame.
    backdrop : Backdrop
        The camera's backdrop.
    lights : tuple of Light
        Directional lights (shade the fragments and the backdrop).
    shadows : bool
        Cast the fragments' shadows on the backdrop.
    supersampling : int
        Sub-samples per pixel side on silhouette edges (``s²`` rays per edge pixel).

    Returns
    -------
    ViewRender
    """
    if len(fragments) != len(rig_from_object):
        raise InputError(
            f"has {len(rig_from_object)} poses for {len(fragments)} fragments",
            field="rig_from_object",
            expected="one pose per fragment",
        )
    if int(supersampling) != supersampling or supersampling < 1:
        raise InputError(f"is {supersampling}", field="supersampling", expected="an integer ≥ 1")
    camera = view.camera
    height, width = camera.height, camera.width
    placed: list[_Placed] = []
    for model, pose in zip(fragments, rig_from_object, strict=True):
        pose = np.asarray(pose, dtype=np.float64)
        hull_rig = model.hull_vertices @ pose[:3, :3].T + pose[:3, 3]
        box = _screen_box(camera, hull_rig)
        if box is None:
            continue
        footprint = _footprint(camera, hull_rig, box)
        obj_from_cam = np.linalg.inv(pose) @ camera.rig_from_cam
        placed.append(
            _Placed(model, box, footprint, obj_from_cam[:3, 3].copy(), obj_from_cam, pose)
        )

    background = _background(view, backdrop, lights, placed, shadows)
    radiance = background.copy()
    mask = np.zeros((height, width), dtype=np.uint16)
    depth = np.full((height, width), np.inf, dtype=np.float32)
    full_area: dict[int, int] = {}
    truncated: dict[int, bool] = {}
    for item in placed:
        u0, v0, u1, v1 = item.box
        inside = item.footprint
        rays = view.directions_cam[v0 : v1 + 1, u0 : u1 + 1][inside]
        hit_distance, hit_shade = _shade(item, rays, lights)
        distance = np.full(inside.shape, np.inf, dtype=np.float32)
        distance[inside] = hit_distance
        shade = np.zeros(inside.shape, dtype=np.float32)
        shade[inside] = hit_shade
        hits = np.isfinite(distance)
        fid = item.model.fragment_id
        full_area[fid] = int(hits.sum())
        truncated[fid] = bool(
            (v0 == 0 and hits[0].any())
            or (u0 == 0 and hits[:, 0].any())
            or (v1 == height - 1 and hits[-1].any())
            or (u1 == width - 1 and hits[:, -1].any())
        )
        closer = distance < depth[v0 : v1 + 1, u0 : u1 + 1]
        depth[v0 : v1 + 1, u0 : u1 + 1][closer] = distance[closer]
        mask[v0 : v1 + 1, u0 : u1 + 1][closer] = fid
        radiance[v0 : v1 + 1, u0 : u1 + 1][closer] = shade[closer]
    coverage = (mask > 0).astype(np.float32)
    if placed:
        _antialias(view, placed, lights, background, mask, radiance, coverage, supersampling)
    boxes = {item.model.fragment_id: item.box for item in placed}
    return ViewRender(radiance, mask, coverage, full_area, truncated, boxes)


def _antialias(
    view: CameraView,
    placed: list[_Placed],
    lights: tuple[Light, ...],
    background: np.ndarray,
    mask: np.ndarray,
    radiance: np.ndarray,
    coverage: np.ndarray,
    supersampling: int,
) -> None:
    """Supersample the edge pixels of ``mask`` and write their radiance and coverage."""
    u0 = min(item.box[0] for item in placed)
    v0 = min(item.box[1] for item in placed)
    u1 = max(item.box[2] for item in placed)
    v1 = max(item.box[3] for item in placed)
    edge = _edge_pixels(mask[v0 : v1 + 1, u0 : u1 + 1])
    ev, eu = np.nonzero(edge)
    if len(ev) == 0:
        return
    ev += v0
    eu += u0
    s = supersampling
    steps = (np.arange(s) + 0.5) / s - 0.5
    du, dv = np.meshgrid(steps, steps)
    offsets = np.column_stack([du.ravel(), dv.ravel()])
    count = len(ev)
    nearest = np.full(count * s * s, np.inf, dtype=np.float32)
    colour = np.repeat(background[ev, eu], s * s).astype(np.float32)
    covered = np.zeros(count * s * s, dtype=bool)
    for item in placed:
        bu0, bv0, bu1, bv1 = item.box
        inside = (eu >= bu0) & (eu <= bu1) & (ev >= bv0) & (ev <= bv1)
        inside[inside] = item.footprint[ev[inside] - bv0, eu[inside] - bu0]
        if not np.any(inside):
            continue
        rows = np.repeat(inside, s * s)
        rays = view.directions_near(eu[inside], ev[inside], offsets)
        distance, shade = _shade(item, rays, lights)
        index = np.nonzero(rows)[0]
        closer = distance < nearest[index]
        nearest[index[closer]] = distance[closer]
        colour[index[closer]] = shade[closer]
        covered[index[closer]] = True
    radiance[ev, eu] = colour.reshape(count, s * s).mean(axis=1)
    coverage[ev, eu] = covered.reshape(count, s * s).mean(axis=1)
