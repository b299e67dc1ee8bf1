"""Plotly figures of the fragment statistics (:mod:`fragtrack.report.statistics`): cumulative
mass and size with their fits, speed against mass, launch directions, kinetic-energy budget."""

from __future__ import annotations

import numpy as np
import pandas as pd
import plotly.graph_objects as go

from fragtrack.report.statistics import (
    cumulative,
    fit_exponential,
    fit_weibull,
    launch_directions,
    total,
)
from fragtrack.report.style import colour, fragment_name

M_PER_MM = 1e-3
LAUNCH = ["vx_launch_mm_s", "vy_launch_mm_s", "vz_launch_mm_s"]


def _curve(values: np.ndarray) -> np.ndarray:
    low, high = float(np.min(values)), float(np.max(values))
    return np.geomspace(low / 2.0, high * 2.0, 200)


def _per_fragment_markers(
    figure: go.Figure, x: np.ndarray, y: np.ndarray, ids: np.ndarray, **extra: object
) -> None:
    """One marker trace per fragment (named, coloured as in every figure)."""
    for index, track_id in enumerate(ids):
        errors = {k: {"type": "data", "array": [v[index]]} for k, v in extra.items()}
        figure.add_trace(
            go.Scatter(
                x=[x[index]],
                y=[y[index]],
                mode="markers",
                marker={"size": 9, "color": colour(int(track_id))},
                name=fragment_name(int(track_id)),
                **errors,
            )
        )


def cumulative_mass(fragments: pd.DataFrame) -> go.Figure:
    """Fraction of fragments heavier than m, with the Weibull and Grady fits."""
    masses = fragments["mass_g"].to_numpy(np.float64)
    ids = fragments["track_id"].to_numpy()
    dist = cumulative(masses)
    order = np.argsort(np.where(np.isfinite(masses), masses, np.inf), kind="stable")
    kept = [i for i in order if np.isfinite(masses[i]) and masses[i] > 0]
    figure = go.Figure()
    survival = 1.0 - dist.number_below + 1.0 / max(len(dist.values), 1)  # P(M ≥ m)
    _per_fragment_markers(figure, dist.values, survival, ids[kept])
    if len(dist.values):
        grid = _curve(dist.values)
        weibull = fit_weibull(dist.values)
        if weibull is not None:
            figure.add_trace(
                go.Scatter(
                    x=grid,
                    y=weibull.survival(grid),
                    mode="lines",
                    name=f"Weibull k={weibull.shape:.2f}±{weibull.shape_sigma:.2f}, "
                    f"λ={weibull.scale:.3g}±{weibull.scale_sigma:.2g} g",
                )
            )
        grady = fit_exponential(dist.values)
        if grady is not None:
            figure.add_trace(
                go.Scatter(
                    x=grid,
                    y=grady.survival(grid),
                    mode="lines",
                    line={"dash": "dash"},
                    name=f"Grady exponential μ={grady.mean:.3g}±{grady.mean_sigma:.2g} g",
                )
            )
    figure.update_layout(
        title="Cumulative mass distribution (maximum-likelihood fits to the masses)",
        xaxis={"title": {"text": "mass m (g)"}, "type": "log"},
        yaxis={"title": {"text": "fraction of fragments with mass ≥ m (1)"}, "range": [0, 1.05]},
        height=450,
    )
    return figure


def cumulative_size(fragments: pd.DataFrame) -> go.Figure:
    """Cumulative mass fraction against equivalent diameter, with the Rosin–Rammler fit
    (a Weibull of the diameters by number)."""
    sizes = fragments["equivalent_diameter_mm"].to_numpy(np.float64)
    dist = cumulative(sizes, fragments["mass_g"].to_numpy(np.float64))
    figure = go.Figure(
        go.Scatter(
            x=dist.values,
            y=dist.number_below,
            mode="lines+markers",
            line={"shape": "hv"},
            name="fraction by number ≤ d",
        )
    )
    figure.add_trace(
        go.Scatter(
            x=dist.values,
            y=dist.mass_below,
            mode="lines+markers",
            line={"shape": "hv"},
            name="fraction of mass ≤ d",
        )
    )
    fit = fit_weibull(dist.values)
    if fit is not None:
        grid = _curve(dist.values)
        figure.add_trace(
            go.Scatter(
                x=grid,
                y=1.0 - fit.survival(grid),
                mode="lines",
                line={"dash": "dash"},
                name=f"Rosin–Rammler n={fit.shape:.2f}±{fit.shape_sigma:.2f}, "
                f"d₀={fit.scale:.3g}±{fit.scale_sigma:.2g} mm",
            )
        )
    figure.update_layout(
        title="Cumulative size distribution (equivalent diameter)",
        xaxis={"title": {"text": "equivalent diameter d (mm)"}, "type": "log"},
        yaxis={"title": {"text": "cumulative fraction (1)"}, "range": [0, 1.05]},
        height=450,
    )
    return figure


def speed_vs_mass(fragments: pd.DataFrame) -> go.Figure:
    """Launch speed against mass, with both standard uncertainties as error bars."""
    figure = go.Figure()
    _per_fragment_markers(
        figure,
        fragments["mass_g"].to_numpy(np.float64),
        fragments["speed_launch_mm_s"].to_numpy(np.float64) * M_PER_MM,
        fragments["track_id"].to_numpy(),
        error_x=fragments["mass_sigma_g"].to_numpy(np.float64),
        error_y=fragments["speed_launch_sigma_mm_s"].to_numpy(np.float64) * M_PER_MM,
    )
    figure.update_layout(
        title="Launch speed against mass (error bars: standard uncertainties)",
        xaxis={"title": {"text": "mass (g)"}, "type": "log"},
        yaxis={"title": {"text": "launch speed (m/s)"}},
        height=450,
    )
    return figure


def directions(fragments: pd.DataFrame, gravity_mm_s2: np.ndarray) -> go.Figure:
    """Launch directions: azimuth and elevation above the horizontal."""
    azimuth, elevation = launch_directions(
        fragments[LAUNCH].to_numpy(np.float64), np.asarray(gravity_mm_s2, np.float64)
    )
    figure = go.Figure()
    _per_fragment_markers(figure, azimuth, elevation, fragments["track_id"].to_numpy())
    figure.update_layout(
        title="Launch directions (azimuth from the rig's x axis in the horizontal plane)",
        xaxis={"title": {"text": "azimuth (deg)"}, "range": [-180, 180], "dtick": 45},
        yaxis={"title": {"text": "elevation (deg)"}, "range": [-90, 90], "dtick": 30},
        height=450,
    )
    return figure


def energy_budget(fragments: pd.DataFrame) -> go.Figure:
    """Launch kinetic energy per fragment and in total, with standard uncertainties."""
    energy = fragments["kinetic_energy_launch_j"].to_numpy(np.float64)
    sigma = fragments["kinetic_energy_launch_sigma_j"].to_numpy(np.float64)
    ids = fragments["track_id"].to_numpy()
    figure = go.Figure()
    for index, track_id in enumerate(ids):
        figure.add_trace(
            go.Bar(
                x=[fragment_name(int(track_id))],
                y=[energy[index]],
                error_y={"type": "data", "array": [sigma[index]]},
                marker_color=colour(int(track_id)),
                name=fragment_name(int(track_id)),
            )
        )
    budget = total(energy, sigma)
    figure.add_trace(
        go.Bar(
            x=["total"],
            y=[budget.value],
            error_y={"type": "data", "array": [budget.sigma]},
            marker_color="#444444",
            name=f"total of {budget.n}",
        )
    )
    figure.update_layout(
        title=f"Kinetic-energy budget at launch: {budget.value:.4g} ± {budget.sigma:.2g} J",
        xaxis={"title": {"text": "fragment"}},
        yaxis={"title": {"text": "kinetic energy ½ m v² (J)"}},
        showlegend=False,
        height=450,
    )
    return figure
