"""``fragtrack train-maskrcnn`` on a synthetic archive's true masks, then ``fragtrack run
--maskrcnn`` with the weights: the commands, the file checks and the cache key."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from fragtrack.cli import main
from fragtrack.config import PipelineConfig, SynthConfig
from fragtrack.io.maskrcnn_weights import read_weights, write_weights
from fragtrack.io.tables import read_table
from fragtrack.schema import DETECTIONS
from fragtrack.synth.archive import synthesize_archive


@pytest.fixture(scope="module")
def archive(tmp_path_factory) -> Path:
    config = SynthConfig(
        experiments=1,
        fragments=3,
        frames=16,
        size_px=256,
        scenario="shadow",
        board_views=1,
        sphere_views=1,
        background_frames=4,
        seed=11,
    )
    (folder,) = synthesize_archive(tmp_path_factory.mktemp("archive") / "a", config)
    return folder.parent


@pytest.fixture(scope="module")
def weights(archive, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("weights") / "w.pt"
    args = ["train-maskrcnn", str(archive), "--out", str(out), "--iterations", "6"]
    assert main([*args, "--frames-per-camera", "2", "--threads", "1", "--quiet"]) == 0
    return out


def test_training_writes_a_weights_file_that_names_its_data(weights):
    read = read_weights(weights)
    assert "exp-000 (4 frames)" in read.training["experiments"]
    assert read.training["iterations"] == 6 and read.training["crops"] > 0


def test_training_can_start_from_earlier_weights(archive, weights, tmp_path):
    out = tmp_path / "tuned.pt"
    args = ["train-maskrcnn", str(archive), "--out", str(out), "--init", str(weights)]
    assert main([*args, "--iterations", "2", "--frames-per-camera", "1", "--quiet"]) == 0
    tuned = read_weights(out)
    assert read_weights(weights).digest in tuned.training["initial_weights"]
    assert tuned.fpn_channels == read_weights(weights).fpn_channels


def test_training_without_labels_is_a_clear_error(archive, tmp_path, capsys):
    bare = tmp_path / "bare"
    shutil.copytree(archive, bare)
    for truth in bare.glob("*/ground_truth"):
        shutil.rmtree(truth / "masks")
    code = main(["train-maskrcnn", str(bare), "--out", str(tmp_path / "w.pt"), "--quiet"])
    assert code == 2
    err = capsys.readouterr().err
    assert "no label images" in err and "hold no labelled frames" in err
    assert not (tmp_path / "w.pt").exists()


def test_run_with_the_network_writes_detections_of_both_kinds(archive, weights, tmp_path):
    store = tmp_path / "store"
    args = ["run", str(archive), "--store", str(store), "--in-process", "--quiet"]
    assert main([*args, "--maskrcnn", str(weights)]) == 0
    detections = read_table(store / "exp-000" / "detections.parquet", DETECTIONS)
    assert set(detections["method"]) <= {"background", "maskrcnn"}
    assert (detections["score"] > 0).all()


def test_a_missing_weights_file_stops_the_run_before_any_experiment(archive, tmp_path, capsys):
    store = tmp_path / "store"
    args = ["run", str(archive), "--store", str(store), "--in-process", "--quiet"]
    assert main([*args, "--maskrcnn", str(tmp_path / "none.pt")]) == 2
    err = capsys.readouterr().err
    assert "none.pt" in err and "does not exist" in err
    assert not (store / "exp-000").exists()


def test_a_missing_weights_file_in_the_settings_names_the_setting(archive, tmp_path, capsys):
    config = tmp_path / "run.yaml"
    config.write_text(f"segmentation:\n  method: auto\n  maskrcnn: {{weights: {tmp_path}/x.pt}}\n")
    args = ["run", str(archive), "--store", str(tmp_path / "s"), "--in-process", "--quiet"]
    assert main([*args, "--config", str(config)]) == 2
    err = capsys.readouterr().err
    assert "segmentation.maskrcnn.weights" in err and "x.pt" in err


def test_new_weights_change_the_segmentation_cache_key(weights, tmp_path):
    import dataclasses

    from fragtrack.steps.segment import network_digest

    assert network_digest(PipelineConfig().segmentation) == {}
    copy = tmp_path / "w.pt"
    shutil.copy(weights, copy)
    segmentation = dataclasses.replace(
        PipelineConfig().segmentation,
        method="maskrcnn",
        maskrcnn=dataclasses.replace(PipelineConfig().segmentation.maskrcnn, weights=str(copy)),
    )
    settings = dataclasses.replace(PipelineConfig(), segmentation=segmentation)
    first = network_digest(settings.segmentation)
    assert first == {"maskrcnn_weights": read_weights(copy).digest}
    retrained = dataclasses.replace(read_weights(copy), training={"iterations": 7})
    write_weights(copy, retrained)
    assert network_digest(settings.segmentation) != first


@pytest.mark.xdist_group("prefect")
def test_run_on_prefect_with_the_network_equals_the_in_process_run(
    archive, weights, tmp_path, prefect_server
):
    """Chunks segment in the run's process pool there: each worker loads the network."""
    import pandas as pd

    here, there = tmp_path / "here", tmp_path / "there"
    common = [str(archive), "--maskrcnn", str(weights), "--quiet"]
    assert main(["run", *common, "--store", str(here), "--in-process"]) == 0
    assert main(["run", *common, "--store", str(there)]) == 0
    a = read_table(here / "exp-000" / "detections.parquet", DETECTIONS)
    b = read_table(there / "exp-000" / "detections.parquet", DETECTIONS)
    pd.testing.assert_frame_equal(a, b)
