"""GLB meshes: metres in the file, millimetres in memory, extras, atomic writes."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
import trimesh

from fragtrack.errors import InputError
from fragtrack.io.meshes import mesh_from_glb, mesh_to_glb, read_mesh_glb, write_mesh_glb
from fragtrack.synth.shapes import rock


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


def test_file_is_in_metres():
    box = trimesh.creation.box((10.0, 20.0, 30.0))
    tree = _gltf_json(mesh_to_glb(box, fragment_id=1, experiment_id="e", method="m"))
    accessor = tree["accessors"][tree["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]
    assert accessor["max"] == pytest.approx([0.005, 0.010, 0.015])
    assert tree["scenes"][0]["extras"]["units"] == "m"
    assert tree["meshes"][0]["extras"]["fragment_id"] == 1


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
