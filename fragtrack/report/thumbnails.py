"""Small static PNGs of an experiment's key plots (matplotlib), for places that show images
but run no JavaScript: the dashboard's artifacts."""

from __future__ import annotations

import io
import threading

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from fragtrack.report.statistics import cumulative, fit_exponential, fit_weibull
from fragtrack.report.style import colour

DPI = 80
SIZE_IN = (5.0, 3.4)
M_PER_MM = 1e-3
_MATPLOTLIB = threading.Lock()
"""Matplotlib is not thread-safe (its mathtext parser is shared): experiments that publish at
once in one process's threads draw one at a time."""


def _png(figure: Figure) -> bytes:
    buffer = io.BytesIO()
    figure.tight_layout()
    figure.savefig(buffer, format="png", dpi=DPI)
    return buffer.getvalue()


def cumulative_mass_png(fragments: pd.DataFrame) -> bytes:
    """Fraction of fragments with mass ≥ m, and its Weibull and Grady fits."""
    figure = Figure(figsize=SIZE_IN)
    axes = figure.add_subplot()
    dist = cumulative(fragments["mass_g"].to_numpy(np.float64))
    n = len(dist.values)
    if n:
        axes.step(dist.values, 1.0 - dist.number_below + 1.0 / n, where="post", label="measured")
        grid = np.geomspace(dist.values[0] / 2.0, dist.values[-1] * 2.0, 100)
        weibull, grady = fit_weibull(dist.values), fit_exponential(dist.values)
        if weibull is not None:
            axes.plot(grid, weibull.survival(grid), label=f"Weibull k={weibull.shape:.2f}")
        if grady is not None:
            axes.plot(grid, grady.survival(grid), "--", label=f"Grady μ={grady.mean:.3g} g")
        axes.set_xscale("log")
        axes.legend(fontsize=8)
    axes.set_xlabel("mass m (g)")
    axes.set_ylabel("fraction with mass ≥ m (1)")
    return _png(figure)


def speed_mass_png(fragments: pd.DataFrame) -> bytes:
    """Launch speed against mass with standard uncertainties."""
    figure = Figure(figsize=SIZE_IN)
    axes = figure.add_subplot()
    for row in fragments.itertuples():
        axes.errorbar(
            row.mass_g,
            row.speed_launch_mm_s * M_PER_MM,
            xerr=row.mass_sigma_g,
            yerr=row.speed_launch_sigma_mm_s * M_PER_MM,
            fmt="o",
            color=colour(int(row.track_id)),
        )
    if np.any(fragments["mass_g"].to_numpy(np.float64) > 0):
        axes.set_xscale("log")
    axes.set_xlabel("mass (g)")
    axes.set_ylabel("launch speed (m/s)")
    return _png(figure)


def key_plots(fragments: pd.DataFrame) -> dict[str, bytes]:
    """The key plots of an experiment by name, as PNG bytes."""
    with _MATPLOTLIB:
        return {
            "cumulative mass": cumulative_mass_png(fragments),
            "launch speed against mass": speed_mass_png(fragments),
        }
