"""``fragtrack export``: every format from a real store into ``STORE/exports/<format>/``; CSV and
meshes read back equal to the store's; a broken experiment is reported by name and file while
the others are exported; the store's GLBs pass the Khronos validator."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import trimesh

from fragtrack import cli
from fragtrack.io.experiment_store import ExperimentStore
from fragtrack.io.glb import accessor_array, read_glb
from fragtrack.io.meshes import read_mesh_glb
from fragtrack.io.store import ArtifactStore
from tests.exports.small_store import EXPERIMENT
from tests.exports.validator import errors, validate


@pytest.fixture
def store_copy(small_store: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(small_store, tmp_path / "store"))


def test_all_formats_land_in_the_store_and_read_back(store_copy: Path, capsys) -> None:
    assert cli.main(["export", str(store_copy), "--format", "all"]) == 0
    out = store_copy / "exports"
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["csv", "dltdv", "coco", "colmap", "obj", "ply", "stl"]
    )
    folder = out / "csv" / EXPERIMENT
    assert {p.name for p in folder.iterdir()} == {
        "detections.csv",
        "matches.csv",
        "points.csv",
        "tracks.csv",
        "fragments.csv",
        "tracking-tracks.csv",
    }
    store = ArtifactStore(store_copy, create=False)
    keys = store.experiment(EXPERIMENT)
    for name in ("tracks", "fragments", "points"):
        table = store.read_table(keys.table(name))
        back = pd.read_csv(folder / f"{name}.csv")
        assert list(back.columns) == list(table.columns)  # the names carry the units
        numeric = table.select_dtypes("number").columns
        assert np.allclose(
            back[numeric].to_numpy(float), table[numeric].to_numpy(float), rtol=1e-9, equal_nan=True
        )
    detections = pd.read_csv(folder / "detections.csv")
    first = store.read_table(keys.detections)["contour_uv_px"].iloc[0]
    assert np.allclose(
        np.array(detections["contour_uv_px"].iloc[0].split(), float), first, atol=1e-4
    )
    assert (out / "dltdv" / EXPERIMENT / f"{EXPERIMENT}-xypts.csv").is_file()
    assert (out / "coco" / EXPERIMENT / "instances.json").is_file()
    assert (out / "colmap" / EXPERIMENT / "rig" / "points3D.txt").is_file()
    fragments = store.read_table(keys.fragments)
    for track_id in fragments["track_id"]:
        mesh, _ = read_mesh_glb(store_copy / EXPERIMENT / "meshes" / f"{track_id}.glb")
        for ext in ("obj", "ply", "stl"):
            back = trimesh.load(out / ext / EXPERIMENT / f"fragment-{track_id}.{ext}", process=True)
            assert back.volume == pytest.approx(mesh.volume, rel=1e-5)
            assert back.bounds == pytest.approx(mesh.bounds, abs=1e-4)  # rig frame, mm
    printed = capsys.readouterr().out
    assert f"csv {EXPERIMENT}: 6 file(s)" in printed


def test_a_broken_experiment_is_named_and_the_others_are_exported(store_copy, tmp_path, capsys):
    broken = "exp-001"
    shutil.copytree(store_copy / EXPERIMENT, store_copy / broken)
    (store_copy / broken / "tracks.parquet").write_bytes(b"not parquet")
    out = tmp_path / "out"
    code = cli.main(["export", str(store_copy), "--format", "dltdv", "--out", str(out)])
    assert code == 1
    message = capsys.readouterr().err
    assert f"{broken}: {broken}-xypts.csv" in message and "tracks.parquet" in message
    assert EXPERIMENT + ":" not in message
    assert (out / EXPERIMENT / f"{EXPERIMENT}-xyzpts.csv").is_file()
    assert not (out / broken).exists()
    # one experiment asked for: only it
    code = cli.main(
        ["export", str(store_copy), "--format", "csv", "--experiment", broken, "--out", str(out)]
    )
    assert code == 1  # its tracks.csv fails, its other tables are written
    assert (out / broken / "fragments.csv").is_file() and not (out / broken / "tracks.csv").exists()
    assert cli.main(["export", str(store_copy), "--format", "csv", "--experiment", "nope"]) == 2


def test_store_glbs_pass_the_khronos_validator_and_the_scene_is_animated(small_store: Path):
    folder = small_store / EXPERIMENT
    paths = [folder / "scene.glb", *sorted((folder / "meshes").glob("*.glb"))]
    assert len(paths) == 3
    reports = validate(*paths)
    for report in reports:
        assert errors(report) == [], report["issues"]
        assert report["issues"]["numWarnings"] == 0, report["issues"]
    assert reports[0]["info"]["animationCount"] == 1
    assert reports[0]["info"]["drawCallCount"] == 2


def test_scene_puts_each_fragment_where_it_truly_is_in_every_frame(small_store: Path) -> None:
    """The scene's meshes, taken back to the rig frame, stand on the true centres of mass at
    every keyframe of their animation (within the two-view hull's centroid offset)."""
    document, binary = read_glb((small_store / EXPERIMENT / "scene.glb").read_bytes())
    rig_from_gltf = np.array(document["asset"]["extras"]["rig_from_gltf"]).reshape(4, 4)
    extras = document["scenes"][0]["extras"]
    first, rate = extras["first_frame"], extras["animation_frames_per_second"]
    truth_dir = small_store.parent / "archive" / EXPERIMENT / "ground_truth"
    poses = pd.read_parquet(truth_dir / "poses.parquet")
    sizes = pd.read_parquet(truth_dir / "fragments.parquet").set_index("fragment_id")
    (animation,) = document["animations"]
    checked = 0
    for channel in animation["channels"]:
        node = document["nodes"][channel["target"]["node"]]
        primitive = document["meshes"][node["mesh"]]["primitives"][0]
        vertices = accessor_array(document, binary, primitive["attributes"]["POSITION"])
        faces = accessor_array(document, binary, primitive["indices"]).reshape(-1, 3)
        sampler = animation["samplers"][channel["sampler"]]
        times = accessor_array(document, binary, sampler["input"])
        translations = accessor_array(document, binary, sampler["output"])
        for time, translation in zip(times, translations, strict=True):
            frame = first + round(float(time) * rate)
            world = np.asarray(vertices, float) + translation
            rig = world @ rig_from_gltf[:3, :3].T + rig_from_gltf[:3, 3]
            centre = trimesh.Trimesh(rig, faces, process=False).center_mass
            at = poses[poses["frame"] == frame]
            distance = np.linalg.norm(at[["tx_mm", "ty_mm", "tz_mm"]].to_numpy() - centre, axis=1)
            nearest = int(np.argmin(distance))
            size = sizes.loc[int(at["fragment_id"].iloc[nearest]), "equivalent_diameter_mm"]
            assert distance[nearest] < 0.05 * size, (node["name"], frame, distance)
            checked += 1
    assert checked == 2 * 8


def test_a_stored_sfm_reconstruction_gets_its_own_colmap_model(store_copy: Path) -> None:
    # the poses a rotating fragment's shape step stores (ExperimentStore.write_sfm_poses)
    store = ArtifactStore(store_copy, create=False)
    outputs = ExperimentStore(store, EXPERIMENT)
    track_id = int(store.read_table(store.experiment(EXPERIMENT).fragments)["track_id"].iloc[0])
    frames = np.arange(5, 25, 4)
    poses = pd.DataFrame(
        {
            "experiment_id": EXPERIMENT,
            "track_id": track_id,
            "camera_id": "cam1",
            "frame": frames,
            "tx_mm": 1.0,
            "ty_mm": 2.0,
            "tz_mm": 300.0 + frames * 0.1,
            "qw": np.cos(frames * 0.01),
            "qx": 0.0,
            "qy": np.sin(frames * 0.01),
            "qz": 0.0,
        }
    )
    outputs.write_sfm_poses(track_id, poses)
    assert cli.main(["export", str(store_copy), "--format", "colmap"]) == 0
    folder = store_copy / "exports" / "colmap" / EXPERIMENT / f"fragment-{track_id}"
    pycolmap = pytest.importorskip("pycolmap")
    model = pycolmap.Reconstruction(str(folder))
    assert len(model.images) == len(frames) and len(model.cameras) == 1
    mesh, _ = read_mesh_glb(store_copy / EXPERIMENT / "meshes" / f"{track_id}.glb")
    assert len(model.points3D) == min(len(mesh.vertices), 5000)
