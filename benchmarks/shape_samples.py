"""Synthetic fragment samples for the shape prior and the shape benchmark.

One sample is one fragment on a short straight track through a paper-like rig
(:func:`fragtrack.synth.rig.make_rig`, a new rig per sample): a Voronoi cell or a non-convex
rock (:mod:`fragtrack.synth.shapes`, volume log-uniform 100–20 000 mm³) in a uniformly random
orientation, not rotating, seen in ``frames`` evenly spaced frames of the track. The contours
are the 0.5 iso-lines of the mesh's exact pixel coverage in each camera
(:func:`fragtrack.shape.silhouette.silhouette_contour`), what sub-pixel segmentation measures
on a sharp image; the track positions given to the hull carry Gaussian noise
(``position_sigma_mm``, like smoothed triangulated points). A sample that leaves an image is
drawn again.

The samples of a seed are reproducible; the prior is calibrated on seeds ≥ 1000 and the
benchmark validates on seeds < 1000, so they never share a fragment.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fragtrack.config import ShapeConfig
from fragtrack.errors import GeometryError
from fragtrack.shape.hull import HullResult, fragment_hull
from fragtrack.shape.silhouette import silhouette_contour
from fragtrack.synth.rig import make_rig, working_point
from fragtrack.synth.shapes import Shape, random_rotation, random_shape

VOLUME_RANGE_MM3 = (100.0, 20_000.0)
MAX_TRAVEL_MM = 60.0
POSITION_SIGMA_MM = 0.01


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


def _track(rng: np.random.Generator, frames: int) -> tuple[np.ndarray, float]:
    start = working_point(300.0) + rng.uniform(-25.0, 25.0, size=3)
    if frames == 1:
        return start[None, :], 0.0
    direction = rng.standard_normal(3)
    direction /= np.linalg.norm(direction)
    travel = rng.uniform(0.0, MAX_TRAVEL_MM)
    steps = np.linspace(-0.5, 0.5, frames)[:, None]
    return start + steps * travel * direction, float(travel)


def make_sample(
    seed: int,
    *,
    frames: int | None = None,
    kind: str | None = None,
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
        ``"voronoi_cell"`` or ``"rock"``; default: either, equally likely.
    config : ShapeConfig, optional
        Settings of the hull.
    """
    rng = np.random.default_rng(seed)
    rig = make_rig(rng)
    cameras = {camera.camera_id: camera for camera in rig.cameras}
    if frames is None:
        frames = 1 if rng.uniform() < 0.2 else 5
    shape = random_shape(rng, VOLUME_RANGE_MM3, kind)
    rotation = random_rotation(rng)
    for _ in range(50):
        track, travel = _track(rng, frames)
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
    return Sample(seed, shape, rotation, noisy, contours, cameras, hull, travel)


def sample_row(sample: Sample) -> dict[str, float | int | str]:
    """The numbers of a sample that the prior and the benchmark use."""
    hull = sample.hull
    row: dict[str, float | int | str] = {
        "seed": sample.seed,
        "kind": sample.shape.kind,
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
