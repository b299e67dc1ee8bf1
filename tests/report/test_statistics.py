"""Fragment statistics recover the parameters of samples drawn from known distributions."""

from __future__ import annotations

import numpy as np
import pytest

from fragtrack.report.statistics import (
    cumulative,
    fit_exponential,
    fit_weibull,
    ks_distance,
    launch_directions,
    total,
)


@pytest.mark.parametrize(("shape", "scale"), [(0.7, 0.02), (1.5, 3.0), (4.0, 250.0)])
def test_weibull_fit_recovers_shape_and_scale_within_its_standard_errors(shape, scale):
    rng = np.random.default_rng(int(shape * 10))
    x = scale * rng.weibull(shape, 3000)
    fit = fit_weibull(x)
    assert fit is not None and fit.n == 3000
    assert abs(fit.shape - shape) < 3.5 * fit.shape_sigma
    assert abs(fit.scale - scale) < 3.5 * fit.scale_sigma
    assert fit.shape_sigma == pytest.approx(shape * np.sqrt(0.608 / 3000), rel=0.05)


def test_weibull_standard_errors_match_the_spread_of_repeated_fits():
    rng = np.random.default_rng(7)
    fits = [fit_weibull(2.0 * rng.weibull(1.3, 200)) for _ in range(300)]
    shapes = np.array([f.shape for f in fits])
    scales = np.array([f.scale for f in fits])
    assert np.std(shapes) == pytest.approx(np.mean([f.shape_sigma for f in fits]), rel=0.15)
    assert np.std(scales) == pytest.approx(np.mean([f.scale_sigma for f in fits]), rel=0.15)


def test_exponential_fit_is_the_mean_and_fits_grady_samples_better_than_a_wrong_model():
    rng = np.random.default_rng(3)
    x = rng.exponential(0.8, 2000)
    fit = fit_exponential(x)
    assert fit is not None
    assert abs(fit.mean - 0.8) < 3.5 * fit.mean_sigma
    assert fit.mean_sigma == pytest.approx(0.8 / np.sqrt(2000), rel=0.05)
    ordered = np.sort(x)
    assert ks_distance(ordered, fit.survival(ordered)) < 0.03
    wrong = np.exp(-((ordered / 0.8) ** 3.0))
    assert ks_distance(ordered, wrong) > 0.2
    # an exponential is a Weibull of shape 1
    weibull = fit_weibull(x)
    assert abs(weibull.shape - 1.0) < 3.5 * weibull.shape_sigma


def test_too_few_or_degenerate_values_give_no_fit():
    assert fit_weibull(np.array([1.0, np.nan, 2.0])) is None
    assert fit_weibull(np.array([2.0, 2.0, 2.0, 2.0])) is None
    assert fit_exponential(np.array([1.0, -1.0, 0.0])) is None


def test_cumulative_by_number_and_by_mass():
    dist = cumulative(np.array([3.0, 1.0, np.nan, 2.0, 4.0]))
    assert dist.values.tolist() == [1.0, 2.0, 3.0, 4.0]
    assert dist.number_below.tolist() == [0.25, 0.5, 0.75, 1.0]
    assert dist.mass_below.tolist() == pytest.approx([0.1, 0.3, 0.6, 1.0])
    sizes = cumulative(np.array([10.0, 5.0]), masses=np.array([8.0, 2.0]))
    assert sizes.values.tolist() == [5.0, 10.0] and sizes.mass_below.tolist() == [0.2, 1.0]


def test_total_adds_uncertainties_in_quadrature():
    result = total(np.array([1.0, 2.0, np.nan, 4.0]), np.array([0.3, 0.4, 9.0, 1.2]))
    assert (result.value, result.n) == (7.0, 3)
    assert result.sigma == pytest.approx(1.3)


def test_launch_directions_recover_known_azimuth_and_elevation():
    rng = np.random.default_rng(11)
    azimuth = rng.uniform(-179.0, 179.0, 50)
    elevation = rng.uniform(-80.0, 80.0, 50)
    speed = rng.uniform(1e3, 5e4, 50)
    # gravity along +Y of the rig (the camera's image down): up is −Y, X the reference
    up, east = np.array([0.0, -1.0, 0.0]), np.array([1.0, 0.0, 0.0])
    north = np.cross(up, east)
    a, e = np.radians(azimuth), np.radians(elevation)
    v = speed[:, None] * (
        np.cos(e)[:, None] * (np.cos(a)[:, None] * east + np.sin(a)[:, None] * north)
        + np.sin(e)[:, None] * up
    )
    got_azimuth, got_elevation = launch_directions(v, np.array([0.0, 9810.0, 0.0]))
    assert np.allclose(got_azimuth, azimuth, atol=1e-9)
    assert np.allclose(got_elevation, elevation, atol=1e-9)
    straight_up = launch_directions(np.array([[0.0, -5.0, 0.0]]), np.array([0.0, 9810.0, 0.0]))
    assert straight_up[1][0] == pytest.approx(90.0)
