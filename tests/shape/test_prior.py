"""Shape prior: quantile regression recovers known quantiles; the shipped prior loads."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fragtrack.errors import CalibrationError, InputError
from fragtrack.shape.prior import (
    PRIOR_VERSION,
    ShapePrior,
    calibrate,
    prior_from_json,
    prior_to_json,
    quantile_regression,
    shipped_prior,
)


def _population(rng: np.random.Generator, n: int) -> tuple[list[dict[str, float]], np.ndarray]:
    # log ρ = −0.35 + 0.2 (a − 0.5) + N(0, 0.1²): the 5 % and 95 % quantiles lie ∓1.645 σ
    a = rng.uniform(0.0, 1.0, n)
    b = rng.uniform(0.0, 1.0, n)  # a feature that does not matter
    log_ratio = -0.35 + 0.2 * (a - 0.5) + rng.normal(0.0, 0.1, n)
    return [{"a": x, "b": y} for x, y in zip(a, b, strict=True)], np.exp(log_ratio)


def test_quantile_regression_of_a_line():
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, 2000)
    y = 2.0 + 0.5 * x + rng.normal(0, 1.0, 2000)
    design = np.column_stack([np.ones_like(x), x])
    median = quantile_regression(design, y, 0.5)
    upper = quantile_regression(design, y, 0.95)
    # standard error of a median fit with n = 2000, σ = 1: ~1.25/√n ≈ 0.03 → 0.12 is 4 σ
    assert median == pytest.approx([2.0, 0.5], abs=0.12)
    assert upper[0] == pytest.approx(2.0 + 1.645, abs=0.15)


def test_calibrated_prior_covers_held_out_draws():
    rng = np.random.default_rng(1)
    rows, ratios = _population(rng, 600)
    prior = calibrate(rows, ratios, features=("a", "b"), provenance={"test": True})
    test_rows, test_ratios = _population(rng, 2000)
    predictions = np.array([prior.predict(row)[0] for row in test_rows])
    inside = (predictions[:, 0] <= test_ratios) & (test_ratios <= predictions[:, 2])
    # 90 % nominal; the fitted ends wander by ~±0.02 in level with 600 draws → 0.85–0.95
    assert 0.85 <= inside.mean() <= 0.95
    median_error = np.median(np.abs(predictions[:, 1] / test_ratios - 1))
    # |N(0, 0.1)| has median 0.0674 in log: ≈ 6.7 % with a little fitting noise
    assert median_error == pytest.approx(0.067, abs=0.012)
    again = prior_from_json(prior_to_json(prior))
    assert np.allclose(again.predict(test_rows[0])[0], prior.predict(test_rows[0])[0])
    assert again.provenance == {"test": True}


def test_prior_clips_and_flags_extrapolation():
    rng = np.random.default_rng(2)
    rows, ratios = _population(rng, 300)
    prior = calibrate(rows, ratios, features=("a", "b"))
    inside, flagged_inside = prior.predict({"a": 0.5, "b": 0.5})
    outside, flagged = prior.predict({"a": 7.0, "b": 0.5})
    edge, _ = prior.predict({"a": float(prior.high[0]), "b": 0.5})
    assert not flagged_inside and flagged
    assert np.allclose(outside, edge)
    assert np.all(np.diff(inside) > 0)
    with pytest.raises(InputError, match="lacks"):
        prior.predict({"a": 0.5})


def test_too_few_samples_is_a_calibration_error():
    rows, ratios = _population(np.random.default_rng(3), 12)
    with pytest.raises(CalibrationError):
        calibrate(rows, ratios, features=("a", "b"))


def test_shipped_prior_is_versioned_and_sane():
    prior = shipped_prior()
    assert isinstance(prior, ShapePrior)
    assert prior.version == PRIOR_VERSION == 3
    assert prior.quantiles == (0.05, 0.5, 0.95)
    assert prior.provenance["train_fragments"] >= 300
    assert prior.provenance["train_fragments_by_kind"]["box/aligned"] >= 30
    # every family of the generator is in the calibration
    assert {"flake", "shard", "lumpy", "concave"} <= set(
        prior.provenance["train_fragments_by_kind"]
    )
    assert 0.0 <= prior.interval_margin < 0.5
    # a two-view hull of a convex body in a random pose holds it at roughly 0.5–0.85
    middle = dict(zip(prior.features, (prior.low + prior.high) / 2, strict=True))
    low, median, high = prior.predict(middle)[0]
    assert 0.4 < low < median < high <= 1.05


def test_earlier_versions_stay_loadable():
    first = shipped_prior(1)
    assert first.version == 1 and first.provenance["train_fragments"] == 400
    second = shipped_prior(2)
    assert second.version == 2 and second.interval_margin == 0.0
    with pytest.raises(InputError, match="version"):
        shipped_prior(7)


def test_interval_margin_widens_only_the_ends_and_round_trips():
    rng = np.random.default_rng(3)
    rows, ratios = _population(rng, 300)
    prior = calibrate(rows, ratios, features=("a", "b"))
    wider = dataclasses.replace(prior, interval_margin=0.2)
    plain, _ = prior.predict({"a": 0.3, "b": 0.6})
    widened, _ = wider.predict({"a": 0.3, "b": 0.6})
    assert widened[0] == pytest.approx(plain[0] * np.exp(-0.2))
    assert widened[1] == pytest.approx(plain[1])  # the estimate does not move
    assert widened[2] == pytest.approx(plain[2] * np.exp(0.2))
    assert prior_from_json(prior_to_json(wider)).interval_margin == pytest.approx(0.2)
    with pytest.raises(InputError, match="interval_margin"):
        dataclasses.replace(prior, interval_margin=-0.1)
