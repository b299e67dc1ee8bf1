"""Comparing a reconstructed mesh with the true one: volume IoU and Chamfer distance.

Both meshes must be closed and in the same frame (mm). The IoU of the solids is exact up to
manifold3d's boolean precision (no voxels); the Chamfer distance is the mean of the two
directed mean distances between area-uniform surface samples and the other surface.
"""

from __future__ import annotations

import manifold3d
import numpy as np
import trimesh

from fragtrack.errors import InputError


def _solid(mesh: trimesh.Trimesh, name: str) -> manifold3d.Manifold:
    if not isinstance(mesh, trimesh.Trimesh) or not mesh.is_watertight:
        raise InputError("is not a closed trimesh", field=name, expected="a watertight mesh")
    solid = manifold3d.Manifold(
        manifold3d.Mesh64(
            np.array(mesh.vertices, dtype=np.float64, order="C"),
            np.array(mesh.faces, dtype=np.uint64, order="C"),
        )
    )
    if solid.is_empty():
        raise InputError(f"is not a manifold ({solid.status()})", field=name)
    return solid


def volume_iou(mesh_a: trimesh.Trimesh, mesh_b: trimesh.Trimesh) -> float:
    """Volume of the intersection over volume of the union of two closed meshes."""
    a, b = _solid(mesh_a, "mesh_a"), _solid(mesh_b, "mesh_b")
    inter = (a ^ b).volume()
    union = a.volume() + b.volume() - inter
    return float(inter / union) if union > 0 else 0.0


def chamfer_distance(
    mesh_a: trimesh.Trimesh, mesh_b: trimesh.Trimesh, *, samples: int = 5000, seed: int = 0
) -> float:
    """Symmetric mean surface distance (mm) between two meshes, from ``samples`` points each."""
    if samples < 1:
        raise InputError(f"is {samples}", field="samples", expected="≥ 1")
    rng = np.random.default_rng(seed)
    points_a, _ = trimesh.sample.sample_surface(mesh_a, samples, seed=rng)
    points_b, _ = trimesh.sample.sample_surface(mesh_b, samples, seed=rng)
    _, a_to_b, _ = trimesh.proximity.closest_point(mesh_b, points_a)
    _, b_to_a, _ = trimesh.proximity.closest_point(mesh_a, points_b)
    return float((np.mean(a_to_b) + np.mean(b_to_a)) / 2.0)


def volume_scores(
    true_mm3: np.ndarray,
    bound_mm3: np.ndarray,
    bound_hi_mm3: np.ndarray,
    estimate_mm3: np.ndarray,
    low_mm3: np.ndarray,
    high_mm3: np.ndarray,
) -> dict[str, float]:
    """The volume figures of ``fragtrack evaluate`` over fragments (all arrays (N,), mm³).

    Fragments with a NaN bound or estimate (no hull) are left out of every figure.

    Returns
    -------
    dict
        ``bound_coverage`` (fraction with true ≤ the bound's upper band end),
        ``bound_median_error_pct`` (median of bound / true − 1, %),
        ``estimate_median_abs_error_pct`` (median |estimate / true − 1|, %),
        ``interval_coverage`` (fraction with low ≤ true ≤ high) and ``fragments`` (used).
    """
    arrays = [
        np.asarray(a, dtype=np.float64)
        for a in (true_mm3, bound_mm3, bound_hi_mm3, estimate_mm3, low_mm3, high_mm3)
    ]
    if len({a.shape for a in arrays}) != 1 or arrays[0].ndim != 1:
        raise InputError("have different shapes", field="volumes", expected="equal (N,) arrays")
    true, bound, bound_hi, estimate, low, high = arrays
    if np.any(true <= 0):
        raise InputError("holds volumes ≤ 0", field="true_mm3", expected="positive volumes")
    keep = np.isfinite(bound) & np.isfinite(estimate)
    if not np.any(keep):
        nan = float("nan")
        return {
            "fragments": 0,
            "bound_coverage": nan,
            "bound_median_error_pct": nan,
            "estimate_median_abs_error_pct": nan,
            "interval_coverage": nan,
        }
    true, bound, bound_hi = true[keep], bound[keep], bound_hi[keep]
    estimate, low, high = estimate[keep], low[keep], high[keep]
    return {
        "fragments": int(keep.sum()),
        "bound_coverage": float(np.mean(true <= bound_hi)),
        "bound_median_error_pct": float(np.median(bound / true - 1.0) * 100.0),
        "estimate_median_abs_error_pct": float(np.median(np.abs(estimate / true - 1.0)) * 100.0),
        "interval_coverage": float(np.mean((low <= true) & (true <= high))),
    }
