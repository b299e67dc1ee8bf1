"""Synthetic fragment samples for the shape prior and the shape benchmark.

One sample is one fragment on a short straight track through a paper-like rig
(:func:`fragtrack.synth.rig.make_rig`, a new rig per sample): a Voronoi cell, a non-convex
rock or a box with or without cut corners (:mod:`fragtrack.synth.shapes`, volume log-uniform
100–20 000 mm³), not rotating, seen in ``frames`` evenly spaced frames of the track. Cells and
rocks are turned uniformly at random; a box is, by its ``orientation``, ``"aligned"`` (its
faces facing both cameras, as well as a rig that is not exactly 90° allows), ``"near_aligned"``
(that, turned 2–10° about a random axis) or ``"random"``. A box's ``rig`` may also be
``"precise"``, a rig like the paper's as set up with care: the same lenses without distortion
(images undistorted), camera 1 at exactly 90° about the vertical through the working point,
and tracks passing within 5 mm of the working point. The contours
are the 0.5 iso-lines of the mesh's exact pixel coverage in each camera
(:func:`fragtrack.shape.silhouette.silhouette_contour`), what sub-pixel segmentation measures
on a sharp image; the track positions given to the hull carry Gaussian noise
(``position_sigma_mm``, like smoothed triangulated points). A sample that leaves an image is
drawn again.

The samples of a seed are reproducible; the prior is calibrated on seeds ≥ 1000 and the
benchmark validates on seeds < 1000, so they never share a fragment.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from fragtrack.config import ShapeConfig
from fragtrack.errors import GeometryError, InputError
from fragtrack.shape.hull import HullResult, fragment_hull
from fragtrack.shape.silhouette import silhouette_contour
from fragtrack.synth.rig import make_rig, rotation_about, working_point
from fragtrack.synth.shapes import Shape, random_rotation, random_shape

VOLUME_RANGE_MM3 = (100.0, 20_000.0)
MAX_TRAVEL_MM = 60.0
POSITION_SIGMA_MM = 0.01
ORIENTATIONS = ("aligned", "near_aligned", "random")
RIGS = ("make_rig", "precise", "varied")
VARIED_DISTANCE_MM = (250.0, 1000.0)
"""Working distances of ``"varied"`` rigs (log-uniform)."""
VARIED_FIELD_MM = (80.0, 200.0)
"""Fields of view of ``"varied"`` rigs at the working distance (uniform); the lens follows."""
REFERENCE_FIELD_MM = 120.0
"""The field of view the track spread and travel are given for; they scale with it."""
PRECISE_SPREAD_MM = 5.0
NEAR_ALIGNED_DEG = (2.0, 10.0)


@dataclass(frozen=True, eq=False)
class Sample:
    """A synthetic fragment, its track, its contours and its hull."""

    seed: int
    shape: Shape
    rotation_rig_from_object: np.ndarray
    positions_mm: dict[int, np.ndarray]
    contours: dict[int, dict[str, np.ndarray]]
    cameras: dict
    hull: HullResult
    travel_mm: float
    orientation: str = "random"
    rig: str = "make_rig"
    working_distance_mm: float = 300.0
    field_of_view_mm: float = REFERENCE_FIELD_MM


def precise_cameras(cameras: dict) -> dict:
    """The paper's rig set up with care: ``cameras``' lenses without distortion, camera 1
    turned exactly 90° about the rig's vertical (Y) axis through the working point, at its
    distance."""
    cam0, cam1 = (cameras[cid] for cid in sorted(cameras)[:2])
    target = working_point(300.0)
    sign = np.sign(cam1.rotation_cam_from_rig[2, 0]) or 1.0  # which side cam1 was on
    rig_from_cam1 = rotation_about(np.array([0.0, 1.0, 0.0]), -sign * np.pi / 2.0)
    distance = float(np.linalg.norm(target - cam1.center_rig_mm))
    centre = target - distance * rig_from_cam1[:, 2]
    rotation = rig_from_cam1.T
    return {
        cam0.camera_id: dataclasses.replace(cam0, dist=np.zeros(5)),
        cam1.camera_id: dataclasses.replace(
            cam1,
            dist=np.zeros(5),
            rotation_cam_from_rig=rotation,
            translation_cam_from_rig_mm=-rotation @ centre,
        ),
    }


def _track(
    rng: np.random.Generator,
    frames: int,
    spread_mm: float = 25.0,
    centre_mm: np.ndarray | None = None,
    max_travel_mm: float = MAX_TRAVEL_MM,
) -> tuple[np.ndarray, float]:
    centre = working_point(300.0) if centre_mm is None else centre_mm
    start = centre + rng.uniform(-spread_mm, spread_mm, size=3)
    if frames == 1:
        return start[None, :], 0.0
    direction = rng.standard_normal(3)
    direction /= np.linalg.norm(direction)
    travel = rng.uniform(0.0, max_travel_mm)
    steps = np.linspace(-0.5, 0.5, frames)[:, None]
    return start + steps * travel * direction, float(travel)


def aligned_rotation(cameras: dict) -> np.ndarray:
    """(3, 3) rig-from-object rotation whose axes face both cameras: z along cam0's optical
    axis, x along the part of cam1's optical axis perpendicular to it."""
    cam0, cam1 = (cameras[cid] for cid in sorted(cameras)[:2])
    z = cam0.rotation_cam_from_rig[2]
    axis1 = cam1.rotation_cam_from_rig[2]
    x = axis1 - (axis1 @ z) * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _box_rotation(rng: np.random.Generator, cameras: dict, orientation: str) -> np.ndarray:
    if orientation == "random":
        return random_rotation(rng)
    # which box axis faces which camera, and which way: a proper signed permutation
    permutation = np.eye(3)[rng.permutation(3)]
    permutation[:, 0] *= rng.choice([-1.0, 1.0])
    permutation[:, 1] *= rng.choice([-1.0, 1.0])
    permutation[:, 2] *= np.linalg.det(permutation)
    rotation = aligned_rotation(cameras) @ permutation
    if orientation == "near_aligned":
        axis = rng.standard_normal(3)
        angle = np.deg2rad(rng.uniform(*NEAR_ALIGNED_DEG))
        rotation = rotation_about(axis / np.linalg.norm(axis), angle) @ rotation
    return rotation


def make_sample(
    seed: int,
    *,
    frames: int | None = None,
    kind: str | None = None,
    orientation: str | None = None,
    rig: str = "make_rig",
    config: ShapeConfig | None = None,
) -> Sample:
    """Draw sample ``seed``.

    Parameters
    ----------
    seed : int
        Seeds the rig, the shape, its orientation and its track.
    frames : int, optional
        Frames of the track; default: 1 for one sample in five, else 5.
    kind : str, optional
        One of :data:`fragtrack.synth.shapes.SHAPE_KINDS`; default: a cell or a rock, equally
        likely.
    orientation : str, optional
        A box's orientation, one of :data:`ORIENTATIONS`; default: drawn, equally likely.
        Cells and rocks are always turned at random.
    rig : str
        ``"make_rig"`` (default: 300 mm, 120 mm field), ``"precise"`` (:func:`precise_cameras`,
        tracks near the working point) or ``"varied"`` (working distance and field of view
        drawn from :data:`VARIED_DISTANCE_MM` and :data:`VARIED_FIELD_MM`, the track's spread
        and travel scaled with the field).
    config : ShapeConfig, optional
        Settings of the hull.
    """
    if rig not in RIGS:
        raise InputError(f"is {rig!r}", field="rig", expected=str(list(RIGS)))
    rng = np.random.default_rng(seed)
    distance, field = 300.0, REFERENCE_FIELD_MM
    if rig == "varied":
        distance = float(np.exp(rng.uniform(*np.log(VARIED_DISTANCE_MM))))
        field = float(rng.uniform(*VARIED_FIELD_MM))
    rig_cameras = make_rig(rng, working_distance_mm=distance, field_of_view_mm=field).cameras
    cameras = {camera.camera_id: camera for camera in rig_cameras}
    spread = 25.0 * field / REFERENCE_FIELD_MM
    if rig == "precise":
        cameras, spread = precise_cameras(cameras), PRECISE_SPREAD_MM
    if frames is None:
        frames = 1 if rng.uniform() < 0.2 else 5
    shape = random_shape(rng, VOLUME_RANGE_MM3, kind)
    if shape.kind == "box":
        if orientation is None:
            orientation = ORIENTATIONS[int(rng.integers(len(ORIENTATIONS)))]
        if orientation not in ORIENTATIONS:
            raise InputError(
                f"is {orientation!r}", field="orientation", expected=str(list(ORIENTATIONS))
            )
        rotation = _box_rotation(rng, cameras, orientation)
    else:
        orientation = "random"
        rotation = random_rotation(rng)
    for _ in range(50):
        track, travel = _track(
            rng,
            frames,
            spread,
            working_point(distance),
            MAX_TRAVEL_MM * field / REFERENCE_FIELD_MM,
        )
        try:
            contours = {
                f: {
                    cid: silhouette_contour(camera, shape.mesh, rotation, track[f])
                    for cid, camera in cameras.items()
                }
                for f in range(frames)
            }
        except GeometryError:
            continue
        inside = all(
            c[:, 0].min() > 2
            and c[:, 1].min() > 2
            and c[:, 0].max() < cameras[cid].width - 3
            and c[:, 1].max() < cameras[cid].height - 3
            for views in contours.values()
            for cid, c in views.items()
        )
        if inside:
            break
    else:
        raise GeometryError(f"sample {seed}: no track inside both images in 50 draws")
    noisy = {f: track[f] + rng.normal(0.0, POSITION_SIGMA_MM, size=3) for f in range(frames)}
    hull = fragment_hull(contours, cameras, noisy, config)
    return Sample(
        seed,
        shape,
        rotation,
        noisy,
        contours,
        cameras,
        hull,
        travel,
        orientation,
        rig,
        distance,
        field,
    )


def sample_row(sample: Sample) -> dict[str, float | int | str]:
    """The numbers of a sample that the prior and the benchmark use."""
    hull = sample.hull
    row: dict[str, float | int | str] = {
        "seed": sample.seed,
        "kind": sample.shape.kind,
        "orientation": sample.orientation,
        "rig": sample.rig,
        "working_distance_mm": sample.working_distance_mm,
        "field_of_view_mm": sample.field_of_view_mm,
        "status": hull.status,
        "volume_true_mm3": sample.shape.volume_mm3,
        "volume_bound_mm3": hull.volume_bound_mm3,
        "volume_band_lo_mm3": hull.volume_band_lo_mm3,
        "volume_band_hi_mm3": hull.volume_band_hi_mm3,
        "travel_mm": sample.travel_mm,
        "frames_used": len(hull.frames_used),
    }
    row.update({f"feature_{k}": v for k, v in hull.features.items()})
    return row
