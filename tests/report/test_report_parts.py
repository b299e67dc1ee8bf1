"""The report's pure pieces: numbers with uncertainties, the free-flight path, store paths."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from fragtrack.report.figures_motion import flight_path
from fragtrack.report.figures_scene import overlay_frame
from fragtrack.report.html import number, table, with_uncertainty
from fragtrack.report.store_reports import archive_report_key, relative


@pytest.mark.parametrize(
    ("value", "sigma", "text"),
    [
        (9149.0, 1155.0, "9100 ± 1200"),
        (25.2345, 3.21, "25.2 ± 3.2"),
        (0.000269, 3.8e-5, "0.000269 ± 0.000038"),
        (4.31286, 0.00058, "4.31286 ± 0.00058"),
        (1.0, float("nan"), "1.000"),
        (float("nan"), 1.0, ""),
    ],
)
def test_a_value_is_written_to_the_place_of_its_uncertainty(value, sigma, text):
    assert with_uncertainty(value, sigma) == text


def test_numbers_keep_four_significant_digits_without_exponents():
    assert [number(v) for v in (14326.7, 0.76184, 544.0)] == ["14330", "0.7618", "544.0"]
    assert number(float("inf")) == ""


def test_table_cells_are_escaped():
    html = table(["a"], [["<script>x</script>"]])
    assert "<script>" not in html and "&lt;script&gt;" in html


def test_the_free_flight_path_integrates_the_fitted_velocity_exactly():
    t = np.linspace(0.0, 0.004, 40)
    v0, g, x0 = np.array([3000.0, -1500.0, 800.0]), np.array([0.0, 9810.0, 0.0]), np.ones(3)
    truth = x0 + v0 * t[:, None] + 0.5 * g * t[:, None] ** 2
    rows = pd.DataFrame(
        {
            "t_s": t,
            **{
                f"{a}_centre_mm": truth[:, i] + 0.01 * (-1) ** np.arange(40)
                for i, a in enumerate("xyz")
            },
            **{f"v{a}_flight_mm_s": v0[i] + g[i] * t for i, a in enumerate("xyz")},
        }
    )
    assert np.allclose(flight_path(rows), truth, atol=1e-9)
    assert flight_path(rows.assign(vx_flight_mm_s=np.nan)) is None


def test_overlay_frame_is_where_most_fragments_are_measured():
    tracks = pd.DataFrame(
        {
            "track_id": [1, 1, 2, 2, 3, 3],
            "frame": [4, 5, 5, 6, 5, 7],
            "status": ["measured", "measured", "measured", "measured", "coasted", "measured"],
        }
    )
    assert overlay_frame(tracks) == 5
    assert overlay_frame(tracks.assign(status="coasted")) is None


def test_report_paths_are_relative_within_the_store():
    assert relative("exp-1/report.html", "_assets/p.js") == "../_assets/p.js"
    assert relative("_archive/a/report.html", "exp-1/report.html") == "../../exp-1/report.html"
    assert archive_report_key("/data/shots 2026/") == "_archive/shots_2026/report.html"
    assert archive_report_key(None) == "_archive/rerun/report.html"


def test_key_plots_can_be_drawn_from_many_threads_at_once():
    # experiments of one archive publish in threads of one process; matplotlib is not
    # thread-safe (a log axis's mathtext tick labels failed to parse)
    from concurrent.futures import ThreadPoolExecutor

    from fragtrack.report.thumbnails import key_plots

    rng = np.random.default_rng(0)
    fragments = pd.DataFrame(
        {
            "track_id": np.arange(1, 9),
            "mass_g": rng.uniform(0.5, 40.0, 8),
            "mass_sigma_g": rng.uniform(0.01, 0.5, 8),
            "speed_launch_mm_s": rng.uniform(500.0, 5000.0, 8),
            "speed_launch_sigma_mm_s": rng.uniform(1.0, 20.0, 8),
        }
    )
    with ThreadPoolExecutor(8) as pool:
        plots = list(pool.map(lambda _: key_plots(fragments), range(32)))
    assert all(p.startswith(b"\x89PNG") for figure in plots for p in figure.values())
