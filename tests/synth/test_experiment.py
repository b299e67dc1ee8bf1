"""Experiment plans: fragments enter and leave the view; ground-truth poses obey gravity."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fragtrack.camera import project
from fragtrack.config import SynthConfig
from fragtrack.synth.experiment import fragments_table, plan_experiment, poses_table

SMALL = SynthConfig(size_px=96)  # 500 frames, 5 fragments; small images keep the plans cheap


@pytest.fixture(scope="module")
def plans() -> list:
    return [plan_experiment(f"e{seed}", SMALL, seed) for seed in range(3)]


def test_fragments_enter_and_leave_the_view(plans: list) -> None:
    entering = leaving = 0
    for plan in plans:
        times = np.arange(plan.config.frames) / plan.config.fps
        for trajectory in plan.trajectories:
            centres = trajectory.position(times)
            for camera in plan.rig.cameras:
                uv = project(camera, centres)
                inside = (
                    (uv[:, 0] >= 0)
                    & (uv[:, 0] <= camera.width - 1)
                    & (uv[:, 1] >= 0)
                    & (uv[:, 1] <= camera.height - 1)
                )
                assert inside.any()  # every fragment is seen by every camera at some time
                entering += int(not inside[0])
                leaving += int(not inside[-1])
    assert entering >= 3 and leaving >= 3


def test_poses_table_obeys_gravity(plans: list) -> None:
    for plan in plans:
        poses = poses_table(plan)
        for _, track in poses.groupby("fragment_id"):
            t = track["t_s"].to_numpy()
            for axis, g in zip(("tx_mm", "ty_mm", "tz_mm"), (0.0, 9810.0, 0.0), strict=True):
                acceleration = 2.0 * np.polyfit(t, track[axis].to_numpy(), 2)[0]
                # exact parabolas: only rounding of mm positions over 40 ms remains
                assert acceleration == pytest.approx(g, abs=0.05)
            # the recorded velocity is the derivative of the recorded positions
            velocity = np.gradient(track["ty_mm"].to_numpy(), t)
            assert np.allclose(velocity[1:-1], track["vy_mm_s"].to_numpy()[1:-1], rtol=1e-6)
            speed = np.linalg.norm(track[["vx_mm_s", "vy_mm_s", "vz_mm_s"]].to_numpy(), axis=1)
            assert np.all((speed > 500.0 - 400.0) & (speed < 5000.0 + 400.0))


def test_fragments_table(plans: list) -> None:
    plan = plans[0]
    table = fragments_table(plan, [f"meshes/{i}.ply" for i in range(1, 6)])
    assert table["shape_kind"].isin(["voronoi_cell", "rock"]).all()
    assert (table["spin_rad_s"] == 0.0).all()  # clean: no spin
    assert table["density_g_cm3"].between(2.3, 2.8).all()
    diameters = (6.0 * table["volume_mm3"] / np.pi) ** (1.0 / 3.0)
    assert np.allclose(table["equivalent_diameter_mm"], diameters)


def test_rotating_scenario_spins_fast() -> None:
    plan = plan_experiment("r", dataclasses.replace(SMALL, scenario="rotating", cameras=1), 3)
    spins = [trajectory.spin_rad_s for trajectory in plan.trajectories]
    assert all(100.0 <= spin <= 300.0 for spin in spins)
    # it turns visibly within the recording: at least 4 rad in 500 frames
    assert min(spins) * plan.config.frames / plan.config.fps >= 4.0
