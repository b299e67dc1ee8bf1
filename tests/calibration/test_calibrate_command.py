"""``fragtrack calibrate rig EXPERIMENT_DIR`` on a small synthetic experiment written here.

A 512² version of the paper-like rig keeps the rendering short; the experiment holds one frame
per camera, 10 board images per camera and the sphere target in 2 positions, as docs/archive.md
lays them out. The command must calibrate both cameras, orient camera 1 from the spheres, write
the rig file that the archive reader then accepts, and the report.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from fragtrack.calibration.compare import direction_angle_deg, rotation_angle_deg
from fragtrack.camera import relative_pose
from fragtrack.cli import main
from fragtrack.io.archive import (
    experiment_layout,
    open_experiment,
    write_experiment_yaml,
    write_frame,
)
from fragtrack.io.rigfile import read_rig
from fragtrack.io.yamlfile import read_yaml_mapping, write_yaml
from fragtrack.synth import targets
from fragtrack.synth.rig import make_rig

BOARD = targets.BoardSpec("chessboard", 9, 6, 6.0)
DIAMETER = 13.09


@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    folder = tmp_path_factory.mktemp("calib-exp")
    rig = make_rig(np.random.default_rng(4), size_px=512)
    rng = np.random.default_rng(5)
    cameras = []
    for camera in rig.cameras:
        layout = experiment_layout(folder, camera.camera_id)
        write_frame(folder / layout.frames / "frame_000000.png", np.zeros((512, 512), np.uint8))
        for index, view in enumerate(targets.render_board_views(camera, BOARD, 10, rng)):
            write_frame(folder / layout.board / f"board_{index:03d}.png", view.image)
        cameras.append(
            {
                "id": camera.camera_id,
                "frames": layout.frames,
                "board_images": layout.board,
                "sphere_images": layout.spheres,
            }
        )
    centres = targets.sphere_target_layout(rng, rig=rig, volume_mm=(100.0, 100.0, 80.0))
    for index, position in enumerate(targets.sphere_target_positions(rig, centres, 2, rng)):
        for camera_id, image in targets.render_sphere_target(
            rig, position, DIAMETER, rng=rng
        ).items():
            layout = experiment_layout(folder, camera_id)
            write_frame(folder / layout.spheres / f"spheres_{index:03d}.png", image)
    layout_file = experiment_layout(folder, "cam0").sphere_layout
    (folder / layout_file).parent.mkdir(parents=True, exist_ok=True)
    write_yaml(
        folder / layout_file,
        {"diameter_mm": DIAMETER, "centres_mm": (centres - centres.mean(axis=0)).tolist()},
    )
    write_experiment_yaml(
        folder,
        {
            "id": "calib-test",
            "fps": 10000,
            "density_g_cm3": 2.6,
            "calibration": "rig.yaml",
            "targets": {
                "board": {"pattern": "chessboard", "cols": 9, "rows": 6, "square_mm": 6.0},
                "spheres": {"diameter_mm": DIAMETER, "layout": layout_file},
            },
            "cameras": cameras,
        },
    )
    return folder, rig


def test_calibrate_rig_writes_rig_and_report(experiment, capsys) -> None:
    folder, truth = experiment
    assert main(["calibrate", "rig", str(folder), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    rig = read_rig(folder / "rig.yaml")
    assert rig.camera_ids == ("cam0", "cam1")
    assert open_experiment(folder).rig is not None  # the reader accepts what we wrote
    for estimated, true in zip(rig.cameras, truth.cameras, strict=True):
        # 10 views at 512² (f ≈ 1300 px): focal within 0.2 %, principal point within a few px
        assert abs(estimated.fx / true.fx - 1) < 2e-3
        assert abs(estimated.cx - true.cx) < 4 and abs(estimated.cy - true.cy) < 4
    rotation, translation = relative_pose(*truth.cameras)
    r_est, t_est = relative_pose(*rig.cameras)
    # the rig's rotation error follows the principal-point error (≈ 1 px / 1300 px ≈ 0.05°)
    assert rotation_angle_deg(r_est, rotation) < 0.3
    assert direction_angle_deg(t_est, translation) < 0.3
    assert abs(np.linalg.norm(t_est) / np.linalg.norm(translation) - 1) < 3e-3
    assert set(report["cameras"]) == {"cam0", "cam1"}
    for section in report["cameras"].values():
        assert {"per_view_rms_px", "sigma0_px", "std", "object_point_rms_mm"} <= set(section)
    orientation = report["rig"]["cam1"]
    assert orientation["method"] == "spheres" and orientation["n_points"] == 24
    assert orientation["epipolar_rms_px"] < 0.1
    assert len(orientation["epipolar_residuals_px"]) == 24
    assert orientation["scale"]["distance_rms_mm"] < 0.05
    on_disk = read_yaml_mapping(folder / "calibration_report.yaml")
    assert on_disk["rig"]["cam1"]["epipolar_rms_px"] == pytest.approx(
        orientation["epipolar_rms_px"]
    )


def test_calibrate_rig_without_targets_is_a_clear_error(tmp_path, capsys) -> None:
    layout = experiment_layout(tmp_path, "cam0")
    write_frame(tmp_path / layout.frames / "frame_000000.png", np.zeros((64, 64), np.uint8))
    write_experiment_yaml(
        tmp_path,
        {
            "id": "x",
            "fps": 1000,
            "density_g_cm3": 2.6,
            "cameras": [{"id": "cam0", "frames": layout.frames}],
        },
    )
    assert main(["calibrate", "rig", str(tmp_path)]) == 1
    assert "no board images" in capsys.readouterr().err
