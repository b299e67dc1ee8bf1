"""A one-camera synthetic experiment runs end to end: image tracks, motion scaled by gravity,
no shape, and velocities that agree with the truth within their reported uncertainty."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fragtrack.config import PipelineConfig
from fragtrack.evaluate import evaluate_tracking
from fragtrack.io.ground_truth import read_ground_truth
from fragtrack.io.manifest import read_manifest
from fragtrack.io.store import ArtifactStore
from fragtrack.steps.archive import run_archive_in_process
from fragtrack.steps.one_camera import ONE_CAMERA
from fragtrack.synth.archive import synthesize_archive
from tests.synth_small import small_synth

EXPERIMENT = "exp-000"


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2-fragment, 100-frame, 256 px one-camera experiment at 2500 fps (40 ms: a track's
    fall under gravity spans pixels), run in process; the run's root folder."""
    root = tmp_path_factory.mktemp("one_camera")
    synth = small_synth(
        cameras=1,
        fragments=2,
        frames=100,
        size_px=256,
        fps=2500.0,
        speed_range_m_s=(0.5, 2.0),
        seed=21,
    )
    synthesize_archive(root / "archive", synth)
    (result,) = run_archive_in_process(
        root / "archive", ArtifactStore(root / "store"), PipelineConfig()
    )
    assert result.status == "completed", result
    return root


def test_fragments_have_motion_and_say_why_no_shape(run: Path) -> None:
    fragments = pd.read_parquet(run / "store" / EXPERIMENT / "fragments.parquet")
    assert len(fragments) == 2
    assert set(fragments["status"]) <= {"one_camera", "depth_unobservable"}
    assert (fragments["status"] == "one_camera").any()
    assert fragments["method"].eq("one_camera_gravity").all()
    assert fragments["error"].str.contains(ONE_CAMERA).all()
    assert fragments["error"].str.contains("two-view hull needs two cameras").all()
    for column in ("volume_bound_mm3", "volume_mm3", "mass_g", "equivalent_diameter_mm"):
        assert fragments[column].isna().all(), column
    ok = fragments[fragments["status"] == "one_camera"]
    launch = ok[["vx_launch_mm_s", "vy_launch_mm_s", "vz_launch_mm_s"]].to_numpy()
    sigma = ok[["vx_launch_sigma_mm_s", "vy_launch_sigma_mm_s", "vz_launch_sigma_mm_s"]]
    assert np.all(np.isfinite(launch)) and np.all(sigma.to_numpy() > 0)
    assert np.all(ok["speed_launch_sigma_mm_s"] > 0)


def test_tracks_hold_3d_only_where_the_depth_is_known(run: Path) -> None:
    fragments = pd.read_parquet(run / "store" / EXPERIMENT / "fragments.parquet")
    tracks = pd.read_parquet(run / "store" / EXPERIMENT / "tracks.parquet")
    for row in fragments.itertuples():
        rows = tracks[tracks["track_id"] == row.track_id]
        values = rows[["x_mm", "y_mm", "z_mm", "vx_flight_mm_s"]].to_numpy()
        assert np.all(np.isfinite(values)) == (row.status == "one_camera")
        assert np.all(np.isnan(values)) == (row.status != "one_camera")


def test_velocities_agree_with_the_truth_within_their_uncertainty(run: Path) -> None:
    """The launch velocity of every fragment with a depth lies within 3 of its standard
    uncertainties of the truth, component by component, and within 15 %."""
    truth = read_ground_truth(run / "archive" / EXPERIMENT)
    store = run / "store" / EXPERIMENT
    fragments = pd.read_parquet(store / "fragments.parquet")
    evaluation = evaluate_tracking(
        pd.read_parquet(store / "tracks.parquet"),
        truth.poses,
        truth.projections,
        truth.fragments,
        [0.0, 9810.0, 0.0],
        gate_mm=30.0,  # a tenth of the depth: a depth a few % off is still the same fragment
        results=fragments,
    )
    ok = set(fragments.loc[fragments["status"] == "one_camera", "track_id"].astype(int))
    figures = evaluation.fragments[evaluation.fragments["track_id"].isin(ok)]
    assert len(figures) == len(ok)
    assert np.all(figures["launch_z_max"] < 3.0), figures
    assert np.all(figures["launch_velocity_error_pct"] < 15.0), figures


def test_the_run_says_one_camera_scale_from_gravity(run: Path) -> None:
    store = ArtifactStore(run / "store")
    assert any(ONE_CAMERA in problem for problem in read_manifest(store, EXPERIMENT).problems)
    assert ONE_CAMERA in (run / "store" / EXPERIMENT / "report.md").read_text()
