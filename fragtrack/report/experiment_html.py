"""The HTML report of one experiment (``report.html``): results with uncertainties, motion,
camera views, meshes, statistics and problems, readable offline."""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import trimesh

from fragtrack.io.archive import Experiment
from fragtrack.records import Camera
from fragtrack.report import figures_motion, figures_scene, figures_statistics
from fragtrack.report.html import (
    bullet_list,
    figure,
    number,
    page,
    paragraph,
    section,
    table,
    with_uncertainty,
)
from fragtrack.report.statistics import fit_exponential, fit_weibull, total
from fragtrack.report.style import fragment_name, path_text

M_PER_MM = 1e-3
RESULT_HEADERS = (
    "fragment",
    "status",
    "method",
    "frames used",
    "volume bound (mm³)",
    "volume (mm³)",
    "volume 90 % interval (mm³)",
    "mass (g)",
    "equivalent diameter (mm)",
    "launch speed (m/s)",
    "launch kinetic energy (J)",
    "spin (rad/s)",
    "note",
)
NOTES = (
    "Uncertainties are standard uncertainties (±1σ). The volume's is its 90 % interval read "
    "as a normal one (width / 3.29); the mass's follows with the density taken as exact; the "
    "launch kinetic energy ½ m v² combines the mass's and the free-flight launch speed's "
    "(first order). The two-view hull volume is an upper bound; the estimate corrects it "
    "with the shape prior. Distribution fits are maximum likelihood on the fragment values."
)


@dataclass(frozen=True, eq=False)
class ExperimentReport:
    """What the HTML report of one experiment shows.

    Attributes
    ----------
    experiment : Experiment
    fragments, tracks, detections : pandas.DataFrame
        The FRAGMENTS, TRACKS (re-centred) and DETECTIONS tables.
    meshes : mapping of int to trimesh.Trimesh
        The fragments' meshes (object frame, mm) by track id.
    frames : mapping of str to (int, ndarray)
        Per camera id, a frame number and its image, for the overlay.
    cameras : mapping of str to Camera
        The calibrated cameras by id.
    problems : sequence of str
        What the stages found wrong but worked around, and the failed fragments.
    durations_s : mapping of str to float
        Seconds per step.
    status : str
        ``completed`` or ``partial``.
    """

    experiment: Experiment
    fragments: pd.DataFrame
    tracks: pd.DataFrame
    detections: pd.DataFrame
    meshes: Mapping[int, trimesh.Trimesh]
    frames: Mapping[str, tuple[int, np.ndarray]]
    cameras: Mapping[str, Camera]
    problems: Sequence[str] = ()
    durations_s: Mapping[str, float] = field(default_factory=dict)
    status: str = "completed"


def _f(row: pd.Series, name: str) -> float:
    return float(row[name])


def results_rows(fragments: pd.DataFrame) -> tuple[list[list[object]], list[str]]:
    """The results table's rows and their CSS classes (failed rows marked)."""
    rows, classes = [], []
    for _, row in fragments.iterrows():
        interval = (
            f"{number(_f(row, 'volume_lo_mm3'))} – {number(_f(row, 'volume_hi_mm3'))}"
            if np.isfinite(_f(row, "volume_lo_mm3"))
            else ""
        )
        rows.append(
            [
                fragment_name(int(row["track_id"])),
                row["status"],
                row["method"],
                int(row["frames_used"]),
                number(_f(row, "volume_bound_mm3")),
                with_uncertainty(_f(row, "volume_mm3"), _f(row, "volume_sigma_mm3")),
                interval,
                with_uncertainty(_f(row, "mass_g"), _f(row, "mass_sigma_g")),
                number(_f(row, "equivalent_diameter_mm")),
                with_uncertainty(
                    _f(row, "speed_launch_mm_s") * M_PER_MM,
                    _f(row, "speed_launch_sigma_mm_s") * M_PER_MM,
                ),
                with_uncertainty(
                    _f(row, "kinetic_energy_launch_j"), _f(row, "kinetic_energy_launch_sigma_j")
                ),
                number(_f(row, "spin_rad_s")),
                row["error"] or row.get("rotation_note", ""),
            ]
        )
        classes.append("failed" if row["status"] == "failed" else "")
    return rows, classes


def summary_rows(fragments: pd.DataFrame) -> list[list[str]]:
    """Totals and distribution parameters of an experiment's fragments."""
    mass = total(fragments["mass_g"].to_numpy(), fragments["mass_sigma_g"].to_numpy())
    energy = total(
        fragments["kinetic_energy_launch_j"].to_numpy(),
        fragments["kinetic_energy_launch_sigma_j"].to_numpy(),
    )
    rows = [
        ["fragments (with a mass)", f"{len(fragments)} ({mass.n})"],
        ["total mass (g)", with_uncertainty(mass.value, mass.sigma)],
        [
            f"total launch kinetic energy (J), {energy.n} fragments",
            with_uncertainty(energy.value, energy.sigma),
        ],
    ]
    weibull = fit_weibull(fragments["mass_g"].to_numpy())
    if weibull is not None:
        rows += [
            [
                "Weibull shape k of the masses (1)",
                with_uncertainty(weibull.shape, weibull.shape_sigma),
            ],
            [
                "Weibull scale λ of the masses (g)",
                with_uncertainty(weibull.scale, weibull.scale_sigma),
            ],
        ]
    grady = fit_exponential(fragments["mass_g"].to_numpy())
    if grady is not None:
        rows.append(["Grady mean mass μ (g)", with_uncertainty(grady.mean, grady.mean_sigma)])
    rosin = fit_weibull(fragments["equivalent_diameter_mm"].to_numpy())
    if rosin is not None:
        rows += [
            ["Rosin–Rammler exponent n (1)", with_uncertainty(rosin.shape, rosin.shape_sigma)],
            ["Rosin–Rammler size d₀ (mm)", with_uncertainty(rosin.scale, rosin.scale_sigma)],
        ]
    return rows


def experiment_html(report: ExperimentReport, plotly_src: str) -> str:
    """The whole HTML document of ``report``; plotly's script is loaded from ``plotly_src``."""
    experiment = report.experiment
    fragments = report.fragments.sort_values("track_id", kind="stable").reset_index(drop=True)
    track_ids = [int(t) for t in fragments["track_id"]]
    tracked = [t for t in track_ids if t in set(report.tracks["track_id"].astype(int))]
    rows, classes = results_rows(fragments)
    first, last = experiment.frame_range
    facts = bullet_list(
        [
            f"folder: {path_text(experiment.folder)}",
            f"frames {first}–{last} at {experiment.fps:g} fps, cameras "
            f"{', '.join(experiment.camera_ids)}",
            f"density {experiment.density_g_cm3:g} g/cm³",
            f"status: {report.status}",
            f"written {time.strftime('%Y-%m-%d %H:%M:%S %Z')}",
            *(f"{step}: {seconds:.2f} s" for step, seconds in report.durations_s.items()),
        ]
    )
    gravity = np.asarray(experiment.gravity_rig_mm_s2, np.float64)
    parts = [
        facts,
        section(
            "Results",
            table(
                RESULT_HEADERS,
                rows,
                table_id="results",
                text_columns=(0, 1, 2, 12),
                row_classes=classes,
            ),
            table(
                ("quantity", "value"), summary_rows(fragments), table_id="totals", text_columns=(0,)
            ),
            paragraph(NOTES, "note"),
            anchor="results",
        ),
        section(
            "Motion",
            figure(figures_motion.trajectories_3d(report.tracks, tracked), "trajectories-3d"),
            figure(figures_motion.positions_vs_time(report.tracks, tracked), "positions-t"),
            figure(figures_motion.speeds_vs_time(report.tracks, tracked), "speeds-t"),
            anchor="motion",
        ),
    ]
    views = [
        figure(
            figures_scene.camera_overlay(
                image, report.cameras[camera_id], frame, report.detections, report.tracks, tracked
            ),
            f"camera-{camera_id}",
        )
        for camera_id, (frame, image) in report.frames.items()
        if camera_id in report.cameras
    ]
    if views:
        parts.append(section("Camera views", *views, anchor="cameras"))
    if report.meshes:
        parts.append(
            section(
                "Meshes",
                figure(figures_scene.meshes_3d(report.meshes), "meshes-3d"),
                anchor="meshes",
            )
        )
    parts.append(
        section(
            "Statistics",
            figure(figures_statistics.cumulative_mass(fragments), "cumulative-mass"),
            figure(figures_statistics.cumulative_size(fragments), "cumulative-size"),
            figure(figures_statistics.speed_vs_mass(fragments), "speed-mass"),
            figure(figures_statistics.directions(fragments, gravity), "launch-directions"),
            figure(figures_statistics.energy_budget(fragments), "energy-budget"),
            anchor="statistics",
        )
    )
    problems = list(report.problems)
    parts.append(
        section(
            "Problems",
            bullet_list(problems, "problems") if problems else paragraph("None found."),
            anchor="problems",
        )
    )
    return page(f"Experiment {experiment.experiment_id}", "\n".join(parts), plotly_src)
