"""Uncertainties of volume, mass and launch kinetic energy against a Monte-Carlo propagation."""

from __future__ import annotations

import numpy as np
import pytest

from fragtrack.schema import FRAGMENTS, from_records
from fragtrack.shape.reconstruct import failed_row
from fragtrack.shape.uncertainty import (
    UNCERTAINTY_COLUMNS,
    kinetic_energy_j,
    kinetic_energy_sigma_j,
    mass_sigma_g,
    speed_sigma_from_components,
    uncertainty_columns,
    volume_sigma_mm3,
)

RNG_SAMPLES = 400_000


def test_volume_sigma_is_the_90_percent_interval_read_as_normal():
    rng = np.random.default_rng(1)
    draws = rng.normal(1000.0, 40.0, RNG_SAMPLES)
    lo, hi = np.quantile(draws, [0.05, 0.95])
    assert float(volume_sigma_mm3(lo, hi)) == pytest.approx(40.0, rel=0.01)
    lo68, hi68 = np.quantile(draws, [0.158655, 0.841345])
    assert float(volume_sigma_mm3(lo68, hi68, coverage=0.6827)) == pytest.approx(40.0, rel=0.01)
    with pytest.raises(ValueError, match="coverage"):
        volume_sigma_mm3(1.0, 2.0, coverage=1.0)


def test_mass_sigma_matches_monte_carlo_with_and_without_density_uncertainty():
    rng = np.random.default_rng(2)
    volume, sigma_v, density = 850.0, 30.0, 2.65
    v = rng.normal(volume, sigma_v, RNG_SAMPLES)
    assert float(mass_sigma_g(volume, sigma_v, density)) == pytest.approx(
        np.std(density * v / 1000.0), rel=0.01
    )
    rho = rng.normal(density, 0.1, RNG_SAMPLES)
    assert float(mass_sigma_g(volume, sigma_v, density, 0.1)) == pytest.approx(
        np.std(rho * v / 1000.0), rel=0.01
    )


@pytest.mark.parametrize(
    ("mass", "sigma_m", "speed", "sigma_s"),
    [(2.0, 0.1, 15_000.0, 300.0), (0.3, 0.03, 40_000.0, 200.0), (5.0, 0.01, 8_000.0, 400.0)],
)
def test_kinetic_energy_sigma_matches_monte_carlo(mass, sigma_m, speed, sigma_s):
    rng = np.random.default_rng(3)
    m = rng.normal(mass, sigma_m, RNG_SAMPLES)
    s = rng.normal(speed, sigma_s, RNG_SAMPLES)
    energy = 0.5 * (m / 1000.0) * (s / 1000.0) ** 2
    assert float(kinetic_energy_j(mass, speed)) == pytest.approx(0.5e-9 * mass * speed**2)
    assert float(kinetic_energy_j(mass, speed)) == pytest.approx(np.mean(energy), rel=0.005)
    # first order: within 2 % of the sampled spread at these relative uncertainties (≤ 10 %)
    assert float(kinetic_energy_sigma_j(mass, sigma_m, speed, sigma_s)) == pytest.approx(
        np.std(energy), rel=0.02
    )


def test_speed_sigma_from_independent_components_matches_monte_carlo():
    rng = np.random.default_rng(4)
    velocity = np.array([12_000.0, -3_000.0, 5_000.0])
    sigma = np.array([200.0, 350.0, 100.0])
    draws = rng.normal(velocity, sigma, (RNG_SAMPLES, 3))
    assert float(speed_sigma_from_components(velocity, sigma)) == pytest.approx(
        np.std(np.linalg.norm(draws, axis=1)), rel=0.01
    )


def _row(**changes: float) -> dict[str, object]:
    row = failed_row("exp-1", 1, 2.65, "", "cones")
    row.update(
        status="ok",
        volume_mm3=1000.0,
        volume_lo_mm3=900.0,
        volume_hi_mm3=1150.0,
        mass_g=2.65,
        vx_launch_mm_s=10_000.0,
        vy_launch_mm_s=0.0,
        vz_launch_mm_s=0.0,
        vx_launch_sigma_mm_s=100.0,
        vy_launch_sigma_mm_s=100.0,
        vz_launch_sigma_mm_s=100.0,
        speed_launch_mm_s=10_000.0,
        speed_launch_sigma_mm_s=120.0,
    )
    row.update(changes)
    return row


def test_row_columns_conform_and_propagate_the_whole_chain():
    row = _row()
    columns = uncertainty_columns(row)
    assert set(columns) == set(UNCERTAINTY_COLUMNS)
    assert columns["volume_sigma_mm3"] == pytest.approx(250.0 / 3.2897, rel=1e-4)
    assert columns["mass_sigma_g"] == pytest.approx(2.65 * columns["volume_sigma_mm3"] / 1000)
    assert columns["kinetic_energy_launch_j"] == pytest.approx(0.5 * 2.65e-3 * 10.0**2)
    rng = np.random.default_rng(5)
    m = rng.normal(2.65, columns["mass_sigma_g"], RNG_SAMPLES)
    s = rng.normal(10_000.0, 120.0, RNG_SAMPLES)
    energy = 0.5e-9 * m * s**2
    assert columns["kinetic_energy_launch_sigma_j"] == pytest.approx(np.std(energy), rel=0.02)
    row.update(columns)
    table = from_records([row], FRAGMENTS)
    assert list(table.columns) == FRAGMENTS.names


def test_without_speed_sigma_the_components_are_used_and_nan_stays_nan():
    row = _row(speed_launch_sigma_mm_s=float("nan"))
    # along x only vx's uncertainty counts
    energy_sigma = uncertainty_columns(row)["kinetic_energy_launch_sigma_j"]
    expected = float(kinetic_energy_sigma_j(2.65, 2.65 * 250 / 3.2897 / 1000, 10_000.0, 100.0))
    assert energy_sigma == pytest.approx(expected, rel=1e-4)
    failed = uncertainty_columns(failed_row("exp-1", 2, 2.65, "x", "cones"))
    assert all(np.isnan(value) for value in failed.values())
