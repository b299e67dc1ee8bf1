"""Standard uncertainties of a fragment's volume, mass and launch kinetic energy.

The rules (first-order propagation, independent inputs, GUM):

* volume: the estimate's 90 % interval read as a normal one, ``u(V) = (hi − lo) / (2 z₀.₉₅)``
  with ``z₀.₉₅ = 1.645``; an asymmetric interval gives the mean of its two half-widths;
* mass ``m = ρ V``: ``u(m)² = (ρ u(V))² + (V u(ρ))²``; the density is exact (``u(ρ) = 0``)
  unless an uncertainty is given;
* launch kinetic energy ``E = ½ m v²`` with the free-flight launch speed ``v``:
  ``u(E)² = (½ v² u(m))² + (m v u(v))²``, ``u(v)`` the speed's standard uncertainty (which
  carries the covariance of the velocity components); without it, from the components'
  ``u(v_i)`` as ``u(v)² = Σ (v_i / v)² u(v_i)²``.
"""

from __future__ import annotations

from collections.abc import Mapping
from statistics import NormalDist

import numpy as np

Z_90 = 1.6448536269514722
"""Standard-normal quantile of 0.95: a 90 % two-sided interval is ± ``Z_90`` σ."""
MM3_PER_CM3 = 1000.0
J_PER_G_MM2_S2 = 0.5e-9
"""½ g (mm/s)² in joules: ½ · 1e-3 kg · 1e-6 m²/s²."""

UNCERTAINTY_COLUMNS = (
    "volume_sigma_mm3",
    "mass_sigma_g",
    "kinetic_energy_launch_j",
    "kinetic_energy_launch_sigma_j",
)
"""The fragments-table columns of :func:`uncertainty_columns`."""

ArrayLike = np.ndarray | float


def volume_sigma_mm3(
    volume_lo_mm3: ArrayLike, volume_hi_mm3: ArrayLike, coverage: float = 0.90
) -> np.ndarray:
    """Standard uncertainty of a volume from its interval of ``coverage`` (read as normal).

    Raises
    ------
    ValueError
        ``coverage`` outside (0, 1).
    """
    if not 0.0 < coverage < 1.0:
        raise ValueError(f"coverage is {coverage}; expected a probability in (0, 1)")
    z = NormalDist().inv_cdf(0.5 + coverage / 2.0)
    return (np.asarray(volume_hi_mm3, np.float64) - np.asarray(volume_lo_mm3, np.float64)) / (
        2.0 * z
    )


def mass_sigma_g(
    volume_mm3: ArrayLike,
    volume_sigma: ArrayLike,
    density_g_cm3: ArrayLike,
    density_sigma_g_cm3: ArrayLike = 0.0,
) -> np.ndarray:
    """Standard uncertainty (g) of ``m = ρ V`` from those of the volume and the density."""
    volume = np.asarray(volume_mm3, np.float64)
    density = np.asarray(density_g_cm3, np.float64)
    return (
        np.hypot(density * np.asarray(volume_sigma, np.float64), volume * density_sigma_g_cm3)
        / MM3_PER_CM3
    )


def kinetic_energy_j(mass_g: ArrayLike, speed_mm_s: ArrayLike) -> np.ndarray:
    """``½ m v²`` in joules from a mass in g and a speed in mm/s."""
    return J_PER_G_MM2_S2 * np.asarray(mass_g, np.float64) * np.asarray(speed_mm_s, np.float64) ** 2


def kinetic_energy_sigma_j(
    mass_g: ArrayLike, mass_sigma: ArrayLike, speed_mm_s: ArrayLike, speed_sigma: ArrayLike
) -> np.ndarray:
    """Standard uncertainty (J) of ``½ m v²`` from those of the mass and the speed."""
    mass = np.asarray(mass_g, np.float64)
    speed = np.asarray(speed_mm_s, np.float64)
    by_mass = 0.5 * speed**2 * np.asarray(mass_sigma, np.float64)
    by_speed = mass * speed * np.asarray(speed_sigma, np.float64)
    return 2.0 * J_PER_G_MM2_S2 * np.hypot(by_mass, by_speed)


def speed_sigma_from_components(
    velocity_mm_s: np.ndarray, velocity_sigma_mm_s: np.ndarray
) -> np.ndarray:
    """``u(|v|)`` from independent components' ``u(v_i)`` (``(..., 3)`` arrays)."""
    velocity = np.asarray(velocity_mm_s, np.float64)
    sigma = np.asarray(velocity_sigma_mm_s, np.float64)
    speed = np.linalg.norm(velocity, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sqrt(np.sum((velocity * sigma) ** 2, axis=-1)) / speed


def uncertainty_columns(
    row: Mapping[str, object], density_sigma_g_cm3: float = 0.0
) -> dict[str, float]:
    """The :data:`UNCERTAINTY_COLUMNS` of one fragments-table row (NaN where an input is).

    ``row`` must hold ``volume_mm3``, ``volume_lo_mm3``, ``volume_hi_mm3``,
    ``density_g_cm3``, ``mass_g``, ``speed_launch_mm_s``, ``speed_launch_sigma_mm_s`` and the
    ``v*_launch_mm_s`` / ``v*_launch_sigma_mm_s`` components.
    """

    def value(name: str) -> float:
        return float(row[name])  # type: ignore[arg-type]

    sigma_v = float(volume_sigma_mm3(value("volume_lo_mm3"), value("volume_hi_mm3")))
    sigma_m = float(
        mass_sigma_g(value("volume_mm3"), sigma_v, value("density_g_cm3"), density_sigma_g_cm3)
    )
    mass, speed = value("mass_g"), value("speed_launch_mm_s")
    sigma_speed = value("speed_launch_sigma_mm_s")
    if not np.isfinite(sigma_speed):
        axes = ("vx", "vy", "vz")
        sigma_speed = float(
            speed_sigma_from_components(
                np.array([value(f"{a}_launch_mm_s") for a in axes]),
                np.array([value(f"{a}_launch_sigma_mm_s") for a in axes]),
            )
        )
    return {
        "volume_sigma_mm3": sigma_v,
        "mass_sigma_g": sigma_m,
        "kinetic_energy_launch_j": float(kinetic_energy_j(mass, speed)),
        "kinetic_energy_launch_sigma_j": float(
            kinetic_energy_sigma_j(mass, sigma_m, speed, sigma_speed)
        ),
    }
