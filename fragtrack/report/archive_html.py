"""The HTML report of an archive run: one row per experiment, their distributions compared."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
import plotly.graph_objects as go

from fragtrack.report.html import (
    figure,
    link,
    number,
    page,
    paragraph,
    section,
    table,
    with_uncertainty,
)
from fragtrack.report.statistics import cumulative, fit_exponential, fit_weibull, total
from fragtrack.report.style import PALETTE

M_PER_MM = 1e-3
HEADERS = (
    "experiment",
    "status",
    "fragments (ok)",
    "total mass (g)",
    "total launch kinetic energy (J)",
    "Weibull k of masses (1)",
    "Weibull λ (g)",
    "Grady μ (g)",
    "median equivalent diameter (mm)",
    "median launch speed (m/s)",
    "report",
    "error",
)


@dataclass(frozen=True, eq=False)
class ArchiveExperiment:
    """One experiment of the archive report: its status and fragments table (None when it
    has none), and the relative link to its own report (empty without one)."""

    experiment_id: str
    status: str
    error: str
    fragments: pd.DataFrame | None
    report_href: str


def experiment_row(item: ArchiveExperiment) -> list[object]:
    """The archive table's row of one experiment."""
    report = link(item.report_href, "report.html") if item.report_href else ""
    frame = item.fragments
    if frame is None or frame.empty:
        return [
            item.experiment_id,
            item.status,
            "0",
            "",
            "",
            "",
            "",
            "",
            "",
            "",
            report,
            item.error,
        ]
    mass = total(frame["mass_g"].to_numpy(), frame["mass_sigma_g"].to_numpy())
    energy = total(
        frame["kinetic_energy_launch_j"].to_numpy(),
        frame["kinetic_energy_launch_sigma_j"].to_numpy(),
    )
    weibull = fit_weibull(frame["mass_g"].to_numpy())
    grady = fit_exponential(frame["mass_g"].to_numpy())
    ok = int((frame["status"] == "ok").sum())
    return [
        item.experiment_id,
        item.status,
        f"{len(frame)} ({ok})",
        with_uncertainty(mass.value, mass.sigma),
        with_uncertainty(energy.value, energy.sigma),
        with_uncertainty(weibull.shape, weibull.shape_sigma) if weibull else "",
        with_uncertainty(weibull.scale, weibull.scale_sigma) if weibull else "",
        with_uncertainty(grady.mean, grady.mean_sigma) if grady else "",
        number(_median(frame["equivalent_diameter_mm"])),
        number(_median(frame["speed_launch_mm_s"]) * M_PER_MM),
        report,
        item.error,
    ]


def _median(values: pd.Series) -> float:
    """The median of the finite values (NaN when there are none, without numpy's warning)."""
    finite = values.to_numpy(np.float64)
    finite = finite[np.isfinite(finite)]
    return float(np.median(finite)) if len(finite) else float("nan")


def _compared(items: Sequence[ArchiveExperiment]) -> list[go.Figure]:
    """Cumulative mass, cumulative size by mass, and speed against mass, one trace per
    experiment."""
    masses, sizes, speeds = go.Figure(), go.Figure(), go.Figure()
    for index, item in enumerate(i for i in items if i.fragments is not None):
        frame = item.fragments
        colour = PALETTE[index % len(PALETTE)]
        by_mass = cumulative(frame["mass_g"].to_numpy(np.float64))
        n = len(by_mass.values)
        masses.add_trace(
            go.Scatter(
                x=by_mass.values,
                y=1.0 - by_mass.number_below + 1.0 / max(n, 1),
                mode="lines+markers",
                line={"shape": "hv", "color": colour},
                name=item.experiment_id,
            )
        )
        by_size = cumulative(
            frame["equivalent_diameter_mm"].to_numpy(np.float64),
            frame["mass_g"].to_numpy(np.float64),
        )
        sizes.add_trace(
            go.Scatter(
                x=by_size.values,
                y=by_size.mass_below,
                mode="lines+markers",
                line={"shape": "hv", "color": colour},
                name=item.experiment_id,
            )
        )
        speeds.add_trace(
            go.Scatter(
                x=frame["mass_g"],
                y=frame["speed_launch_mm_s"] * M_PER_MM,
                error_y={"type": "data", "array": frame["speed_launch_sigma_mm_s"] * M_PER_MM},
                mode="markers",
                marker={"color": colour, "size": 8},
                name=item.experiment_id,
            )
        )
    masses.update_layout(
        title="Cumulative mass distributions",
        xaxis={"title": {"text": "mass m (g)"}, "type": "log"},
        yaxis={"title": {"text": "fraction of fragments with mass ≥ m (1)"}},
        height=450,
    )
    sizes.update_layout(
        title="Cumulative mass fraction by size",
        xaxis={"title": {"text": "equivalent diameter d (mm)"}, "type": "log"},
        yaxis={"title": {"text": "fraction of mass in fragments ≤ d (1)"}},
        height=450,
    )
    speeds.update_layout(
        title="Launch speed against mass",
        xaxis={"title": {"text": "mass (g)"}, "type": "log"},
        yaxis={"title": {"text": "launch speed (m/s)"}},
        height=450,
    )
    return [masses, sizes, speeds]


def archive_html(name: str, items: Sequence[ArchiveExperiment], plotly_src: str) -> str:
    """The whole HTML document of an archive run; plotly loaded from ``plotly_src``."""
    rows = [experiment_row(item) for item in items]
    classes = ["failed" if item.status == "failed" else "" for item in items]
    figures = [
        figure(fig, ident)
        for fig, ident in zip(
            _compared(items), ("archive-mass", "archive-size", "archive-speed"), strict=True
        )
    ]
    body = "\n".join(
        [
            paragraph(f"{len(items)} experiments; written {time.strftime('%Y-%m-%d %H:%M:%S %Z')}"),
            section(
                "Experiments",
                table(
                    HEADERS,
                    rows,
                    table_id="experiments",
                    text_columns=(0, 1, 10, 11),
                    row_classes=classes,
                ),
                paragraph(
                    "Totals are sums over the fragments with a value, ± their standard "
                    "uncertainties added in quadrature; fits are maximum likelihood on the "
                    "masses (three fragments at least).",
                    "note",
                ),
                anchor="experiments",
            ),
            section("Distributions compared", *figures, anchor="distributions"),
        ]
    )
    return page(f"Archive {name}", body, plotly_src)
