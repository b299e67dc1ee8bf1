"""Evaluation against ground truth on tables whose right answers are known by construction."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from fragtrack.evaluate import (
    detection_counts,
    evaluate_tracking,
    mot_summary,
    summarize_fragments,
)
from fragtrack.schema import GT_FRAGMENTS, GT_POSES, GT_PROJECTIONS, TRACKS, empty, from_records

FPS = 12_500.0
G = np.array([0.0, 9806.65, 0.0])
FRAMES = np.arange(200)


def _truth() -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    start = {1: np.array([-20.0, -10.0, 300.0]), 2: np.array([15.0, 5.0, 290.0])}
    velocity = {1: np.array([2000.0, -500.0, 300.0]), 2: np.array([-1500.0, 800.0, -200.0])}
    poses, projections = [], []
    for fid in (1, 2):
        for frame in FRAMES:
            t = frame / FPS
            p = start[fid] + velocity[fid] * t + 0.5 * G * t * t
            v = velocity[fid] + G * t
            poses.append(
                dict(
                    experiment_id="e", fragment_id=fid, frame=frame, t_s=t, tx_mm=p[0],
                    ty_mm=p[1], tz_mm=p[2], qw=1.0, qx=0.0, qy=0.0, qz=0.0,
                    vx_mm_s=v[0], vy_mm_s=v[1], vz_mm_s=v[2],
                )
            )  # fmt: skip
            for cam, u0 in (("cam0", 100.0), ("cam1", 400.0)):
                # Fragment 2 is too small to count in cam1 for frames 150–199.
                area = 10.0 if (fid == 2 and cam == "cam1" and frame >= 150) else 400.0
                projections.append(
                    dict(
                        experiment_id="e", fragment_id=fid, camera_id=cam, frame=frame,
                        area_px=area, full_area_px=area, u_px=u0 + 50 * fid + frame * 0.5,
                        v_px=200.0 + fid, u_com_px=0.0, v_com_px=0.0, bbox_u0=0, bbox_v0=0,
                        bbox_u1=1, bbox_v1=1, truncated=False,
                    )
                )  # fmt: skip
    fragments = from_records(
        [
            dict(
                experiment_id="e", fragment_id=fid, shape_kind="rock", volume_mm3=1000.0,
                surface_area_mm2=500.0, density_g_cm3=2.6, mass_g=2.6,
                equivalent_diameter_mm=12.41, spin_rad_s=0.0, mesh_file="x.ply",
            )
            for fid in (1, 2)
        ],
        GT_FRAGMENTS,
    )  # fmt: skip
    return from_records(poses, GT_POSES), from_records(projections, GT_PROJECTIONS), fragments


def _tracks(poses: pd.DataFrame, offset: np.ndarray, noise_mm: float, seed: int) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    for pose in poses.itertuples():
        true = np.array([pose.tx_mm, pose.ty_mm, pose.tz_mm])
        raw = true + offset + rng.normal(0.0, noise_mm, 3)
        # Track ids: fragment 1 is track 1 throughout; fragment 2 is track 2, then track 3 from
        # frame 100 on (one identity switch).
        track_id = 1 if pose.fragment_id == 1 else (2 if pose.frame < 100 else 3)
        v = np.array([pose.vx_mm_s, pose.vy_mm_s, pose.vz_mm_s]) * 1.01  # 1 % fast
        rows.append(
            dict(
                experiment_id="e", track_id=track_id, frame=pose.frame, t_s=pose.t_s,
                status="measured", detection_id_a=0, detection_id_b=0, x_raw_mm=raw[0],
                y_raw_mm=raw[1], z_raw_mm=raw[2], x_centre_mm=raw[0], y_centre_mm=raw[1],
                z_centre_mm=raw[2], centre_source="silhouette", x_mm=raw[0], y_mm=raw[1],
                z_mm=raw[2],
                vx_mm_s=v[0], vy_mm_s=v[1], vz_mm_s=v[2], position_sigma_mm=noise_mm,
                velocity_sigma_mm_s=1.0, x_smooth_mm=raw[0], y_smooth_mm=raw[1],
                z_smooth_mm=raw[2], vx_smooth_mm_s=v[0], vy_smooth_mm_s=v[1],
                vz_smooth_mm_s=v[2], ax_smooth_mm_s2=0.0, ay_smooth_mm_s2=0.0, az_smooth_mm_s2=0.0,
                vx_flight_mm_s=v[0], vy_flight_mm_s=v[1], vz_flight_mm_s=v[2],
            )
        )  # fmt: skip
    return from_records(rows, TRACKS)


def test_tracking_figures_match_the_construction():
    poses, projections, fragments = _truth()
    offset = np.array([0.3, -0.2, 0.1])
    tracks = _tracks(poses, offset, noise_mm=0.01, seed=1)
    result = evaluate_tracking(tracks, poses, projections, fragments, G)
    mot = mot_summary([result.accumulator], ["e"]).loc["e"]
    # Fragment 2 counts in both views for frames 0–149 only: 200 + 150 objects, all matched.
    assert mot["num_objects"] == 350
    assert mot["num_switches"] == 1
    # One switch, no misses, but the rows of fragment 2 after frame 149 are hypotheses
    # without an object: 50 false positives. MOTA = 1 − (50 + 1) / 350.
    assert mot["mota"] == pytest.approx(1 - 51 / 350)
    summary = summarize_fragments(result.fragments)
    # Jitter removes the constant offset: what is left is the noise, sqrt(3)·0.01 mm
    # (within 10 % for ≥ 100 samples per fragment).
    assert summary["position_jitter_mm"] == pytest.approx(np.sqrt(3) * 0.01, rel=0.1)
    expected_rmse = np.sqrt(np.sum(offset**2) + 3 * 0.01**2)
    assert summary["position_rmse_mm"] == pytest.approx(expected_rmse, rel=0.02)
    assert summary["centroid_offset_pct"] == pytest.approx(
        100 * np.linalg.norm(offset) / 12.41, rel=0.02
    )
    assert summary["velocity_error_pct"] == pytest.approx(1.0, abs=1e-9)
    assert summary["direction_error_deg"] == pytest.approx(0.0, abs=1e-6)
    # g fitted to N samples of noise σ over a span T: per axis σ_a = 2σ·sqrt(180/N)/T²
    # (the quadratic coefficient of a least-squares fit on a uniform grid). Each fragment's
    # 3D error must be below 4·sqrt(3)·σ_a.
    for line in result.fragments.itertuples():
        n = line.frames
        span = (n - 1) / FPS
        sigma_a = 2 * 0.01 * np.sqrt(180 / n) / span**2
        assert line.gravity_error_pct < 100 * 4 * np.sqrt(3) * sigma_a / np.linalg.norm(G)
    # Fragment 2's main track is the one that carried it longest.
    assert result.owner == {1: 1, 2: 2}


def test_no_tracks_means_everything_missed():
    poses, projections, fragments = _truth()
    result = evaluate_tracking(empty(TRACKS), poses, projections, fragments, G)
    mot = mot_summary([result.accumulator], ["e"]).loc["e"]
    assert mot["mota"] == 0.0
    assert np.isnan(summarize_fragments(result.fragments)["position_rmse_mm"])


def test_detection_precision_and_recall():
    _, projections, _ = _truth()
    truth = projections[projections["frame"] < 10]
    rows = []
    for r in truth.itertuples():
        if r.camera_id == "cam0" and r.fragment_id == 2 and r.frame < 5:
            continue  # 5 missed in cam0
        rows.append((r.camera_id, r.frame, r.u_px + 1.0, r.v_px))  # 1 px off: within the gate
    rows += [("cam0", 3, 900.0, 900.0), ("cam0", 4, 900.0, 900.0)]  # 2 false detections
    detections = pd.DataFrame(rows, columns=["camera_id", "frame", "u_px", "v_px"])
    counts = {c.camera_id: c for c in detection_counts(detections, truth)}
    assert counts["cam0"].recall == pytest.approx(15 / 20)
    assert counts["cam0"].precision == pytest.approx(15 / 17)
    assert counts["cam1"].recall == 1.0
    assert counts["cam1"].precision == 1.0
