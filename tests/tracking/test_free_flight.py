"""The free-flight fit on tracks whose truth is known: a parabola under gravity, a centre that
wobbles at the spin rate and its harmonic, noise and outliers; uncertainties that cover."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from fragtrack.errors import InputError
from fragtrack.tracking.free_flight import fit_free_flight, flight_of_track, launch_columns

FPS = 12_500.0
GRAVITY = np.array([0.0, 9810.0, 0.0])  # rig frame: +Y down, as the generator's rig


def _track(rng: np.random.Generator, frames: int, spin: float, wobble_mm: float, noise_mm: float):
    t = np.arange(frames) / FPS + 0.002
    v0 = rng.normal(size=3)
    v0 *= rng.uniform(500.0, 5000.0) / np.linalg.norm(v0)
    phase = rng.uniform(0.0, 2.0 * np.pi)
    first, second = rng.normal(size=(2, 3)) * wobble_mm / np.sqrt(3.0)
    tau = t - t[0]
    wobble = np.outer(np.cos(spin * tau + phase), first) + np.outer(
        np.sin(2.0 * spin * tau + 2.0 * phase), 0.5 * second
    )
    centre = np.array([5.0, -3.0, 300.0]) + np.outer(tau, v0) + 0.5 * np.outer(tau**2, GRAVITY)
    noise = rng.normal(scale=noise_mm, size=centre.shape)
    return t, centre + wobble + noise, v0


def test_exact_parabola_gives_the_launch_velocity():
    t = np.arange(100) / FPS
    v0 = np.array([1200.0, -800.0, 300.0])
    positions = np.array([1.0, 2.0, 300.0]) + np.outer(t, v0) + 0.5 * np.outer(t**2, GRAVITY)
    fit = fit_free_flight(t, positions, GRAVITY, fps=FPS)
    np.testing.assert_allclose(fit.velocity_mm_s, v0, rtol=1e-9)
    np.testing.assert_allclose(fit.velocity(t[-1:])[0], v0 + GRAVITY * t[-1], rtol=1e-9)
    assert fit.residual_mm < 1e-9 and np.isnan(fit.wobble_rad_s)


@pytest.mark.parametrize("spin", [150.0, 300.0, 600.0])
def test_the_spin_wobble_is_modelled_not_followed(spin):
    """A 0.4 mm wobble (2 % of a 20 mm fragment) over 400 frames (32 ms): the whole-track fit
    that ignores it is off by tenths of a %; with the wobble modelled, by far less, and the
    wobble's frequency is the spin rate."""
    rng = np.random.default_rng(int(spin))
    errors, plain = [], []
    for _ in range(5):
        t, centres, v0 = _track(rng, 400, spin, 0.4, 0.01)
        fit = fit_free_flight(t, centres, GRAVITY, fps=FPS)
        errors.append(np.linalg.norm(fit.velocity_mm_s - v0) / np.linalg.norm(v0))
        tau = t - t[0]
        design = np.column_stack([np.ones_like(tau), tau])
        target = centres - 0.5 * np.outer(tau**2, GRAVITY)
        coefficients, *_ = np.linalg.lstsq(design, target, rcond=None)
        plain.append(np.linalg.norm(coefficients[1] - v0) / np.linalg.norm(v0))
        assert fit.wobble_rad_s == pytest.approx(spin, rel=0.05)
    assert np.median(errors) < 0.002  # 0.2 %
    assert np.median(errors) < 0.5 * np.median(plain)


def test_uncertainties_cover_the_truth():
    """Per component, the true launch velocity within ±2σ for about 95 % of tracks (noise,
    wobbles of any spin from 100 to 600 rad/s, tracks of 250 to 500 frames)."""
    rng = np.random.default_rng(7)
    inside = []
    for _ in range(60):
        t, centres, v0 = _track(
            rng, int(rng.integers(250, 500)), rng.uniform(100.0, 600.0), rng.uniform(0.0, 0.5), 0.02
        )
        fit = fit_free_flight(t, centres, GRAVITY, fps=FPS)
        inside.extend(np.abs(fit.velocity_mm_s - v0) <= 2.0 * fit.velocity_sigma_mm_s)
    assert 0.85 <= np.mean(inside) <= 1.0


def test_outliers_are_down_weighted():
    rng = np.random.default_rng(3)
    t, centres, v0 = _track(rng, 300, 0.0, 0.0, 0.01)
    spoiled = centres.copy()
    spoiled[rng.choice(len(t), 6, replace=False)] += rng.normal(scale=5.0, size=(6, 3))
    fit = fit_free_flight(t, spoiled, GRAVITY, fps=FPS)
    assert np.linalg.norm(fit.velocity_mm_s - v0) / np.linalg.norm(v0) < 0.002


def test_track_rows_get_the_flight_velocity_and_short_tracks_none():
    rng = np.random.default_rng(5)
    t, centres, v0 = _track(rng, 60, 0.0, 0.0, 0.005)
    rows = pd.DataFrame({"t_s": t, "status": "measured"})
    rows[["x_centre_mm", "y_centre_mm", "z_centre_mm"]] = centres
    rows[["x_raw_mm", "y_raw_mm", "z_raw_mm"]] = centres + rng.normal(scale=0.5, size=centres.shape)
    rows.loc[10, "status"] = "coasted"
    out, fit = flight_of_track(rows, GRAVITY, FPS)
    assert fit is not None and fit.frames == 59
    velocity = out[["vx_flight_mm_s", "vy_flight_mm_s", "vz_flight_mm_s"]].to_numpy()
    np.testing.assert_allclose(velocity[0], v0, rtol=2e-3)
    columns = launch_columns(fit)
    assert columns["speed_launch_mm_s"] == pytest.approx(np.linalg.norm(v0), rel=2e-3)
    assert columns["speed_launch_sigma_mm_s"] > 0
    short, none = flight_of_track(rows.iloc[:5], GRAVITY, FPS)
    assert none is None and short["vx_flight_mm_s"].isna().all()
    assert all(np.isnan(v) for v in launch_columns(None).values())


def test_too_few_frames_is_an_input_error():
    with pytest.raises(InputError, match="measured frames"):
        fit_free_flight(np.arange(4.0), np.zeros((4, 3)), GRAVITY)
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        fit_free_flight(np.arange(10.0), np.zeros((10, 2)), GRAVITY)
