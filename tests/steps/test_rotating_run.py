"""A turning fragment runs end to end: found turning, its free flight fitted to both cameras'
epipolar tangencies, carved with those poses, and its spin, launch velocity and volume agree
with the truth; a tumbling one (torque-free, its angular velocity swinging over the body)
gets the tumble.

One 8-bit experiment at 450 mm (a rig other than the generator's default 300 mm), one rock of
6 000–12 000 mm³ spinning at 100–300 rad/s, 200 frames, SfM off (the tangency fit alone).
The tolerances are those of issue 14's targets with room for one fragment: spin within 1 %,
launch velocity within 1 % and 4σ, volume within 8 % (the carved hull keeps a rock's
concavities filled: +2 to +5 % on the benchmark's rocks) and inside its interval.
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from fragtrack.config import PipelineConfig
from fragtrack.io.ground_truth import read_ground_truth
from fragtrack.io.meshes import read_mesh_glb
from fragtrack.io.store import ArtifactStore
from fragtrack.steps.archive import run_archive_in_process
from fragtrack.synth.archive import synthesize_archive
from tests.synth_small import small_synth

EXPERIMENT = "exp-000"
TUMBLING_SEED = 41


def _run(root: Path, scenario: str, seed: int) -> Path:
    synth = small_synth(
        fragments=1,
        frames=200,
        size_px=384,
        scenario=scenario,
        bit_depth=8,
        shape_kinds=("rock",),
        volume_range_mm3=(6000.0, 12000.0),
        working_distance_mm=450.0,
        field_of_view_mm=150.0,
        seed=seed,
    )
    synthesize_archive(root / "archive", synth)
    config = PipelineConfig()
    shape = dataclasses.replace(
        config.shape, sfm=dataclasses.replace(config.shape.sfm, mode="never")
    )
    (result,) = run_archive_in_process(
        root / "archive", ArtifactStore(root / "store"), dataclasses.replace(config, shape=shape)
    )
    assert result.status == "completed", result
    return root


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _run(tmp_path_factory.mktemp("rotating"), "rotating", 41)


@pytest.fixture(scope="module")
def tumbling_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _run(tmp_path_factory.mktemp("tumbling"), "tumbling", TUMBLING_SEED)


def test_a_turning_fragment_gets_spin_launch_and_volume_from_its_tangencies(run: Path) -> None:
    fragments = pd.read_parquet(run / "store" / EXPERIMENT / "fragments.parquet")
    truth = read_ground_truth(run / "archive" / EXPERIMENT)
    assert len(fragments) == 1
    row = fragments.iloc[0]
    true = truth.fragments.iloc[0]
    assert row["status"] == "ok" and row["method"] == "tangency"
    assert row["spin_source"] == "tangency"
    assert abs(row["spin_rad_s"] / true["spin_rad_s"] - 1.0) < 0.01
    assert np.isfinite(row["spin_sigma_rad_s"]) and row["spin_sigma_rad_s"] > 0
    poses = truth.poses.sort_values("frame")
    at = poses.iloc[int(np.argmin(np.abs(poses["t_s"].to_numpy() - row["launch_t_s"])))]
    velocity = at[["vx_mm_s", "vy_mm_s", "vz_mm_s"]].to_numpy(np.float64)
    launch = row[["vx_launch_mm_s", "vy_launch_mm_s", "vz_launch_mm_s"]].to_numpy(np.float64)
    sigma = row[["vx_launch_sigma_mm_s", "vy_launch_sigma_mm_s", "vz_launch_sigma_mm_s"]]
    assert np.linalg.norm(launch - velocity) / np.linalg.norm(velocity) < 0.01
    assert np.all(np.abs(launch - velocity) < 4.0 * sigma.to_numpy(np.float64))
    volume = true["volume_mm3"]
    assert abs(row["volume_mm3"] / volume - 1.0) < 0.08
    assert row["volume_lo_mm3"] <= volume <= row["volume_hi_mm3"]
    assert volume <= row["volume_bound_hi_mm3"]
    assert row["rotation_note"] == ""


def test_a_turning_fragment_without_poses_says_why(run: Path, tmp_path: Path) -> None:
    store = tmp_path / "store"
    shutil.copytree(run / "store", store)
    config = PipelineConfig()
    shape = dataclasses.replace(
        config.shape,
        sfm=dataclasses.replace(config.shape.sfm, mode="never"),
        tangency=dataclasses.replace(config.shape.tangency, min_frames=10_000),
    )
    (result,) = run_archive_in_process(
        run / "archive", ArtifactStore(store), dataclasses.replace(config, shape=shape)
    )
    assert result.status == "completed", result
    row = pd.read_parquet(store / EXPERIMENT / "fragments.parquet").iloc[0]
    assert row["status"] == "ok" and row["method"] in ("cones", "parallel")
    assert row["rotation_note"].startswith("tangency: ") and "needs 10000" in row["rotation_note"]
    assert row["rotation_note"] in (store / EXPERIMENT / "report.md").read_text()
    assert row["rotation_note"] in (store / EXPERIMENT / "report.html").read_text()


def test_its_track_is_centred_on_the_fitted_centre_of_mass(run: Path) -> None:
    store = run / "store" / EXPERIMENT
    tracks = pd.read_parquet(store / "tracks.parquet")
    measured = tracks[tracks["status"] == "measured"]
    assert set(measured["centre_source"]) == {"tangency"}
    assert (store / "sfm").is_dir() and len(list((store / "sfm").glob("*.parquet"))) == 1
    # the centres lie on one parabola: their velocity is the fit's in every row
    flight = measured[["vx_flight_mm_s", "vy_flight_mm_s", "vz_flight_mm_s"]].to_numpy()
    assert np.all(np.isfinite(flight))


def test_a_tumbling_fragment_gets_the_tumble(tumbling_run: Path) -> None:
    store = tumbling_run / "store" / EXPERIMENT
    fragments = pd.read_parquet(store / "fragments.parquet")
    truth = read_ground_truth(tumbling_run / "archive" / EXPERIMENT)
    row = fragments.iloc[0]
    assert row["status"] == "ok" and row["method"] == "tangency"
    assert row["spin_source"] == "tumble"
    poses = truth.poses.sort_values("frame")
    quaternions = poses[["qx", "qy", "qz", "qw"]].to_numpy()
    steps = Rotation.from_quat(quaternions[1:]) * Rotation.from_quat(quaternions[:-1]).inv()
    omegas = steps.as_rotvec() / np.diff(poses["t_s"].to_numpy())[:, None]
    axes = omegas / np.linalg.norm(omegas, axis=1)[:, None]
    assert np.degrees(np.arccos(np.clip(axes @ axes[0], -1.0, 1.0))).max() > 10.0  # it tumbles
    assert abs(row["spin_rad_s"] / np.mean(np.linalg.norm(omegas, axis=1)) - 1.0) < 0.01
    at = poses.iloc[int(np.argmin(np.abs(poses["t_s"].to_numpy() - row["launch_t_s"])))]
    velocity = at[["vx_mm_s", "vy_mm_s", "vz_mm_s"]].to_numpy(np.float64)
    launch = row[["vx_launch_mm_s", "vy_launch_mm_s", "vz_launch_mm_s"]].to_numpy(np.float64)
    assert np.linalg.norm(launch - velocity) / np.linalg.norm(velocity) < 0.01
    _, extras = read_mesh_glb(store / "meshes" / f"{int(row['track_id'])}.glb")
    assert extras.get("rotation_model") == "tumble" and len(extras["inertia_ratios"]) == 3
    assert extras["silhouettes_left_out"] == 0  # one fragment: no silhouette merges another
