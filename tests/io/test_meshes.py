"""GLB meshes: glTF's frame (metres, +Y up) in the file, rig-frame millimetres in memory,
names and extras, the animated scene, the Khronos validator, atomic writes."""

from __future__ import annotations

import io
import json
import struct

import numpy as np
import pytest
import trimesh

from fragtrack.errors import InputError
from fragtrack.io.glb import accessor_array, read_glb
from fragtrack.io.meshes import (
    SceneFragment,
    mesh_from_glb,
    mesh_to_glb,
    read_mesh_glb,
    scene_to_glb,
    write_mesh_glb,
)
from fragtrack.synth.shapes import rock
from tests.exports.validator import errors, validate


def _gltf_json(data: bytes) -> dict:
    # GLB: 12-byte header, then the JSON chunk (length, type, payload)
    length = struct.unpack("<I", data[12:16])[0]
    return json.loads(data[20 : 20 + length])


def test_round_trip_keeps_the_mesh_and_the_extras(tmp_path):
    shape = rock(np.random.default_rng(4), 2500.0)
    mesh = shape.mesh.copy()
    mesh.apply_translation([3.0, -2.0, 1.0])
    path = tmp_path / "meshes" / "7.glb"
    write_mesh_glb(
        path,
        mesh,
        fragment_id=7,
        experiment_id="exp-001",
        method="visual_hull_cones",
        extras={"volume_bound_mm3": np.float64(3100.0), "frames_used": (1, 2, 3)},
    )
    assert [p.name for p in path.parent.iterdir()] == ["7.glb"]  # no temporary left
    back, extras = read_mesh_glb(path)
    # float32 in metres: ~1e-9 m = 1e-6 mm of rounding on a 20 mm mesh
    assert np.abs(back.vertices - mesh.vertices).max() < 1e-5
    assert np.array_equal(back.faces, mesh.faces)
    assert back.is_watertight
    assert back.volume == pytest.approx(mesh.volume, rel=1e-6)
    assert extras["fragment_id"] == 7
    assert extras["experiment_id"] == "exp-001"
    assert extras["method"] == "visual_hull_cones"
    assert extras["units"] == "m" and extras["scale_from_mm"] == 1e-3
    assert extras["frames_used"] == [1, 2, 3]


def test_file_is_in_metres_with_y_up():
    box = trimesh.creation.box((10.0, 20.0, 30.0))
    box.apply_translation([100.0, 40.0, 500.0])  # right of, below and in front of camera 0
    tree = _gltf_json(mesh_to_glb(box, fragment_id=1, experiment_id="e", method="m"))
    accessor = tree["accessors"][tree["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]
    # glTF: +Y up, the viewer looks along -Z: below camera 0 is -Y, in front of it is -Z
    assert accessor["min"] == pytest.approx([0.095, -0.050, -0.515])
    assert accessor["max"] == pytest.approx([0.105, -0.030, -0.485])
    assert tree["scenes"][0]["extras"]["units"] == "m"
    assert tree["meshes"][0]["extras"]["fragment_id"] == 1
    assert tree["nodes"][0]["name"] == tree["meshes"][0]["name"] == "e/fragment-1"
    rig_from_gltf = np.array(tree["nodes"][0]["extras"]["rig_from_gltf"]).reshape(4, 4)
    assert rig_from_gltf @ [0.1, -0.04, -0.5, 1.0] == pytest.approx([100.0, 40.0, 500.0, 1.0])
    assert np.linalg.det(rig_from_gltf[:3, :3]) > 0  # a rotation: right-handed stays so


def test_a_glb_written_before_the_gltf_frame_still_reads_in_rig_axes():
    box = trimesh.creation.box((10.0, 20.0, 30.0))
    box.apply_translation([0.0, 40.0, 0.0])
    old = trimesh.Trimesh(vertices=box.vertices * 1e-3, faces=box.faces, process=False)
    scene = trimesh.Scene()
    scene.add_geometry(old, geom_name="fragment", node_name="fragment")
    scene.metadata.update(units="m", scale_from_mm=1e-3, fragment_id=2, experiment_id="e")
    back, extras = mesh_from_glb(trimesh.exchange.gltf.export_glb(scene, include_normals=False))
    assert extras["fragment_id"] == 2
    assert back.bounds == pytest.approx(box.bounds, abs=1e-4)


def _scene_fragments() -> list[SceneFragment]:
    frames = np.arange(10, 16)
    one = SceneFragment(
        3,
        trimesh.creation.icosphere(subdivisions=2, radius=4.0),
        frames,
        np.column_stack([frames * 2.0, 50.0 + frames**2 * 0.1, np.full(6, 400.0)]),
    )
    two = SceneFragment(
        5, trimesh.creation.box((6.0, 6.0, 6.0)), np.array([12]), np.array([[-30.0, 0.0, 420.0]])
    )
    return [one, two]


def test_scene_places_fragments_at_the_reference_frame_and_animates_their_tracks(tmp_path):
    data = scene_to_glb(_scene_fragments(), experiment_id="exp-001", fps=12_500.0)
    tree = _gltf_json(data)
    assert [n["name"] for n in tree["nodes"]] == ["exp-001/fragment-3", "exp-001/fragment-5"]
    assert tree["scenes"][0]["extras"]["reference_frame"] == 12  # both tracked there, earliest
    # the node stands at the track's position at frame 12, in glTF axes, metres
    assert tree["nodes"][0]["translation"] == pytest.approx([0.024, -0.0644, -0.4])
    (animation,) = tree["animations"]
    channel = animation["channels"][0]
    assert channel["target"] == {"node": 0, "path": "translation"}
    sampler = animation["samplers"][channel["sampler"]]
    times = tree["accessors"][sampler["input"]]
    assert times["count"] == 6 and times["min"] == [0.0]
    assert times["max"] == pytest.approx([5 / 30.0])
    loaded = trimesh.load(io.BytesIO(data), file_type="glb", force="scene", process=False)
    transform, geometry = loaded.graph["exp-001/fragment-3"]
    world = trimesh.transform_points(loaded.geometry[geometry].vertices, transform)
    # where a viewer puts the sphere (radius 4 mm, centre 64.4 mm below camera 0's axis): up
    # is +Y, so its top is the rig's smallest y
    assert world[:, 1].max() == pytest.approx(-(64.4 - 4.0) / 1000, abs=1e-6)
    assert world[:, 2].mean() == pytest.approx(-0.4, abs=1e-6)
    path = tmp_path / "scene.glb"
    path.write_bytes(data)
    (report,) = validate(path)
    assert errors(report) == [] and report["issues"]["numWarnings"] == 0, report["issues"]
    assert report["info"]["animationCount"] == 1


def test_fragment_glb_passes_the_khronos_validator(tmp_path):
    shape = rock(np.random.default_rng(4), 2500.0)
    path = tmp_path / "4.glb"
    write_mesh_glb(
        path, shape.mesh, fragment_id=4, experiment_id="exp-001", method="visual_hull_cones"
    )
    (report,) = validate(path)
    assert errors(report) == [] and report["issues"]["numWarnings"] == 0, report["issues"]
    assert report["info"]["totalTriangleCount"] == len(shape.mesh.faces)


def test_a_textured_glb_carries_its_vertex_grey_and_passes_the_validator(tmp_path):
    shape = rock(np.random.default_rng(5), 2500.0)
    grey = np.linspace(0.0, 1.0, len(shape.mesh.vertices))
    data = mesh_to_glb(
        shape.mesh, fragment_id=5, experiment_id="exp-001", method="sfm_carving", vertex_grey=grey
    )
    path = tmp_path / "5.glb"
    path.write_bytes(data)
    (report,) = validate(path)
    assert errors(report) == [] and report["issues"]["numWarnings"] == 0, report["issues"]
    assert report["info"]["materialCount"] == 1
    document, binary = read_glb(data)
    colours = accessor_array(
        document, binary, document["meshes"][0]["primitives"][0]["attributes"]["COLOR_0"]
    )
    assert np.allclose(colours, np.repeat(grey[:, None], 3, axis=1), atol=1e-6)
    mesh, _ = mesh_from_glb(data)  # the mesh still reads back in the rig frame
    assert np.allclose(mesh.vertices, shape.mesh.vertices, atol=1e-4)
    with pytest.raises(InputError, match="vertex_grey"):
        mesh_to_glb(
            shape.mesh, fragment_id=5, experiment_id="e", method="m", vertex_grey=grey * 2.0
        )


def test_bad_input_is_a_clear_error(tmp_path):
    with pytest.raises(InputError, match="readable GLB"):
        mesh_from_glb(b"not a glb")
    foreign = trimesh.exchange.gltf.export_glb(trimesh.Scene(trimesh.creation.box()))
    with pytest.raises(InputError, match="unit extras"):
        mesh_from_glb(foreign)
    with pytest.raises(InputError, match="cannot be read"):
        read_mesh_glb(tmp_path / "missing.glb")
    with pytest.raises(InputError, match="experiment_id"):
        mesh_to_glb(trimesh.creation.box(), fragment_id=1, experiment_id="", method="m")
