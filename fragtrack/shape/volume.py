"""Volumes of a fragment from its hull: the bound, a corrected estimate with an interval, mass
and shape descriptors.

- **Bound**: the hull volume ``V_hull``, with its band ``[V_lo, V_hi]`` from contours offset
  by ∓ the pixel band (:mod:`fragtrack.shape.hull`). The true volume is ≤ ``V_hi``.
- **Estimate**: ``ρ₅₀ · V_hull`` with ``ρ`` the shape prior's median of ``V_true / V_hull``
  for the hull's features (:mod:`fragtrack.shape.prior`). The 90 % interval is
  ``[ρ₅ · V_lo, min(ρ₉₅ · V_hi, V_hi)]``: the prior's 5 %/95 % quantiles applied to the ends
  of the pixel band, and never above the bound. Where a feature lies outside the prior's
  calibration range (e.g. an aligned box, whose silhouettes are both rectangles) the prior is
  extrapolating: the estimate is kept but the interval reaches up to the bound ``V_hi``.
- **Mass** = density × volume (g/cm³ × mm³ / 1000 = g), for the estimate and both ends.
- **Descriptors** of the hull mesh: surface area, principal dimensions (extents along the
  principal axes of inertia, longest first), sphericity ``π^(1/3) (6V)^(2/3) / A``; the
  equivalent-sphere diameter ``(6 V / π)^(1/3)`` of the estimate. The hull's area and
  sphericity describe the hull (an upper bound's surface), not the fragment's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from fragtrack.errors import InputError
from fragtrack.shape.hull import STATUS_OK, HullResult
from fragtrack.shape.prior import ShapePrior, shipped_prior

MM3_PER_CM3 = 1000.0


@dataclass(frozen=True)
class VolumeEstimate:
    """The bound, the corrected estimate and their intervals (mm³).

    Attributes
    ----------
    status, reason : str
        The hull's status (``"ok"`` or why there is no volume) and its reason.
    volume_bound_mm3, volume_bound_lo_mm3, volume_bound_hi_mm3 : float
        Hull volume and its pixel band.
    volume_mm3, volume_lo_mm3, volume_hi_mm3 : float
        Corrected estimate and its 90 % interval.
    ratio_lo, ratio_median, ratio_hi : float
        The prior's quantiles of ``V_true / V_hull``.
    prior_version : int
    extrapolated : bool
        A hull feature lay outside the prior's calibration range (clipped to it).
    """

    status: str
    reason: str
    volume_bound_mm3: float
    volume_bound_lo_mm3: float
    volume_bound_hi_mm3: float
    volume_mm3: float
    volume_lo_mm3: float
    volume_hi_mm3: float
    ratio_lo: float
    ratio_median: float
    ratio_hi: float
    prior_version: int
    extrapolated: bool

    @property
    def ok(self) -> bool:
        return self.status == STATUS_OK


def estimate_volume(hull: HullResult, prior: ShapePrior | None = None) -> VolumeEstimate:
    """The corrected volume of a hull with its 90 % interval.

    Parameters
    ----------
    hull : HullResult
        From :func:`fragtrack.shape.hull.fragment_hull`.
    prior : ShapePrior, optional
        Default: the shipped prior.

    Returns
    -------
    VolumeEstimate
        NaN volumes and the hull's status when the hull is not ok.
    """
    if not isinstance(hull, HullResult):
        raise InputError(f"is {type(hull).__name__}", field="hull", expected="a HullResult")
    prior = prior or shipped_prior()
    nan = float("nan")
    if not hull.ok:
        return VolumeEstimate(
            hull.status, hull.reason, nan, nan, nan, nan, nan, nan, nan, nan, nan,
            prior.version, False,
        )  # fmt: skip
    ratios, extrapolated = prior.predict(hull.features)
    low, median, high = float(ratios[0]), float(ratios[len(ratios) // 2]), float(ratios[-1])
    bound = hull.volume_bound_mm3
    return VolumeEstimate(
        status=hull.status,
        reason=hull.reason,
        volume_bound_mm3=bound,
        volume_bound_lo_mm3=hull.volume_band_lo_mm3,
        volume_bound_hi_mm3=hull.volume_band_hi_mm3,
        volume_mm3=median * bound,
        volume_lo_mm3=low * hull.volume_band_lo_mm3,
        volume_hi_mm3=hull.volume_band_hi_mm3
        if extrapolated
        else min(high * hull.volume_band_hi_mm3, hull.volume_band_hi_mm3),
        ratio_lo=low,
        ratio_median=median,
        ratio_hi=high,
        prior_version=prior.version,
        extrapolated=extrapolated,
    )


def principal_dimensions(mesh: trimesh.Trimesh) -> np.ndarray:
    """(3,) extents of a closed mesh along its principal axes of inertia, longest first (mm)."""
    axes = mesh.principal_inertia_vectors
    projected = (mesh.vertices - mesh.center_mass) @ np.asarray(axes).T
    return np.sort(projected.max(axis=0) - projected.min(axis=0))[::-1]


def sphericity(volume_mm3: float, area_mm2: float) -> float:
    """Wadell's sphericity ``π^(1/3) (6 V)^(2/3) / A`` (1 for a sphere)."""
    return float(np.pi ** (1.0 / 3.0) * (6.0 * volume_mm3) ** (2.0 / 3.0) / area_mm2)


def equivalent_diameter(volume_mm3: float) -> float:
    """Diameter (mm) of the sphere of volume ``volume_mm3``."""
    return float((6.0 * volume_mm3 / np.pi) ** (1.0 / 3.0))


def mass_g(density_g_cm3: float, volume_mm3: float) -> float:
    """Mass in g of ``volume_mm3`` of material of ``density_g_cm3``."""
    return float(density_g_cm3 * volume_mm3 / MM3_PER_CM3)


def fragment_properties(
    mesh: trimesh.Trimesh | None, density_g_cm3: float, estimate: VolumeEstimate
) -> dict[str, float | int | bool | str]:
    """The shape columns of one row of the fragments table.

    Parameters
    ----------
    mesh : trimesh.Trimesh or None
        The hull mesh (mm); None when there is no hull.
    density_g_cm3 : float
        Material density.
    estimate : VolumeEstimate
        From :func:`estimate_volume`.

    Returns
    -------
    dict
        ``volume_bound_mm3``, ``volume_bound_lo_mm3``, ``volume_bound_hi_mm3``,
        ``volume_mm3``, ``volume_lo_mm3``, ``volume_hi_mm3``, ``density_g_cm3``, ``mass_g``,
        ``mass_lo_g``, ``mass_hi_g``, ``surface_area_mm2``, ``length_mm``, ``width_mm``,
        ``thickness_mm``, ``equivalent_diameter_mm``, ``sphericity``, ``prior_version``,
        ``prior_extrapolated``, ``status``, ``error`` (NaN numbers when not ok).
    """
    if not np.isfinite(density_g_cm3) or density_g_cm3 <= 0:
        raise InputError(f"is {density_g_cm3}", field="density_g_cm3", expected="> 0")
    nan = float("nan")
    row: dict[str, float | int | bool | str] = {
        "volume_bound_mm3": estimate.volume_bound_mm3,
        "volume_bound_lo_mm3": estimate.volume_bound_lo_mm3,
        "volume_bound_hi_mm3": estimate.volume_bound_hi_mm3,
        "volume_mm3": estimate.volume_mm3,
        "volume_lo_mm3": estimate.volume_lo_mm3,
        "volume_hi_mm3": estimate.volume_hi_mm3,
        "density_g_cm3": float(density_g_cm3),
        "mass_g": mass_g(density_g_cm3, estimate.volume_mm3),
        "mass_lo_g": mass_g(density_g_cm3, estimate.volume_lo_mm3),
        "mass_hi_g": mass_g(density_g_cm3, estimate.volume_hi_mm3),
        "surface_area_mm2": nan,
        "length_mm": nan,
        "width_mm": nan,
        "thickness_mm": nan,
        "equivalent_diameter_mm": nan,
        "sphericity": nan,
        "prior_version": int(estimate.prior_version),
        "prior_extrapolated": bool(estimate.extrapolated),
        "status": estimate.status,
        "error": estimate.reason,
    }
    if estimate.ok and mesh is not None:
        area = float(mesh.area)
        length, width, thickness = principal_dimensions(mesh)
        row.update(
            surface_area_mm2=area,
            length_mm=float(length),
            width_mm=float(width),
            thickness_mm=float(thickness),
            equivalent_diameter_mm=equivalent_diameter(estimate.volume_mm3),
            sphericity=sphericity(float(mesh.volume), area),
        )
    return row
