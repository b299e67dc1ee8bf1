"""The Mask R-CNN weights that ship with fragtrack: small enough, described by their model card,
and what ``default`` (or no weights at all) means for methods ``maskrcnn`` and ``auto``."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest

from fragtrack.cli import main
from fragtrack.config import SegmentationConfig, SynthConfig
from fragtrack.io.maskrcnn_weights import default_weights_path, read_weights, resolve_weights
from fragtrack.io.tables import read_table
from fragtrack.schema import DETECTIONS
from fragtrack.segmentation.maskrcnn import ARCHITECTURE, network_from_weights
from fragtrack.steps.segment import network_digest
from fragtrack.synth.archive import synthesize_archive

MODEL_CARD = Path(__file__).resolve().parents[2] / "docs" / "maskrcnn.md"


def test_the_shipped_weights_are_small_and_readable():
    path = default_weights_path()
    assert path.is_file() and path.stat().st_size <= 30 * 2**20
    weights = read_weights(path)
    assert weights.architecture == ARCHITECTURE
    network_from_weights(weights)
    for key in ("command", "seed_first", "plans", "iterations", "scenarios"):
        assert key in weights.training


def test_the_model_card_names_the_shipped_file_by_its_digest():
    card = MODEL_CARD.read_text(encoding="utf-8")
    digests = re.findall(r"SHA-256 `([0-9a-f]{64})`", card)
    assert digests == [read_weights(default_weights_path()).digest]
    assert read_weights(default_weights_path()).training["command"] in card


def test_default_and_no_weights_both_mean_the_shipped_file():
    assert resolve_weights(None) == resolve_weights("default") == default_weights_path()
    for method in ("maskrcnn", "auto"):
        segmentation = dataclasses.replace(SegmentationConfig(), method=method)
        digest = network_digest(segmentation)
        assert digest == {"maskrcnn_weights": read_weights(default_weights_path()).digest}


@pytest.fixture(scope="module")
def archive(tmp_path_factory) -> Path:
    config = SynthConfig(
        experiments=1,
        fragments=2,
        frames=10,
        size_px=256,
        scenario="shadow",
        board_views=1,
        sphere_views=1,
        background_frames=4,
        seed=21,
    )
    (folder,) = synthesize_archive(tmp_path_factory.mktemp("archive") / "a", config)
    return folder.parent


@pytest.mark.parametrize(
    "options",
    [["--maskrcnn", "default"], ["--segmentation", "auto"]],
    ids=["maskrcnn-default", "auto"],
)
def test_a_run_with_the_shipped_weights(archive, tmp_path, options):
    store = tmp_path / "store"
    args = ["run", str(archive), "--store", str(store), "--in-process", "--quiet", *options]
    assert main(args) == 0
    detections = read_table(store / "exp-000" / "detections.parquet", DETECTIONS)
    assert len(detections) and set(detections["method"]) <= {"background", "maskrcnn"}


def test_a_yaml_method_without_weights_runs_with_the_shipped_ones(archive, tmp_path):
    config = tmp_path / "run.yaml"
    config.write_text("segmentation:\n  method: auto\n")
    store = tmp_path / "store"
    args = ["run", str(archive), "--store", str(store), "--in-process", "--quiet"]
    assert main([*args, "--config", str(config)]) == 0
    assert (store / "exp-000" / "detections.parquet").is_file()
