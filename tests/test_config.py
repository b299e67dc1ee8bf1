from __future__ import annotations

import dataclasses

import pytest

from fragtrack.config import PipelineConfig, SynthConfig, config_from_dict, load_config
from fragtrack.errors import ConfigError


def test_defaults_and_partial_yaml(tmp_path):
    path = tmp_path / "config.yaml"
    path.write_text("orchestration:\n  frame_chunk: 7\nshape:\n  sfm:\n    views: 24\n")
    config = load_config(path)
    assert config.orchestration.frame_chunk == 7 and config.shape.sfm.views == 24
    assert config.orchestration.retries == PipelineConfig().orchestration.retries
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.orchestration.frame_chunk = 3  # type: ignore[misc]
    synth = config_from_dict(SynthConfig, {"fragments": 7, "volume_range_mm3": [200, 900]})
    assert synth.fragments == 7 and synth.volume_range_mm3 == (200.0, 900.0)
    with pytest.raises(ConfigError, match="unknown keys"):  # the generator is not a run setting
        config_from_dict(PipelineConfig, {"synth": {"fragments": 7}})


@pytest.mark.parametrize(
    ("data", "pattern"),
    [
        ({"tracking": {"gate_mmm": 3}}, r"config\.yaml.*tracking\.gate_mmm"),
        ({"tracking": {"birth_hits": "three"}}, r"tracking\.birth_hits.*an integer"),
        ({"shape": {"method": "fog"}}, r"shape\.method.*one of"),
        ({"segmentation_typo": {}}, r"unknown keys \['segmentation_typo'\]"),
        (
            {"orchestration": {"frame_chunk": 0}},
            r"config\.yaml: field 'orchestration\.frame_chunk'",
        ),
        ({"orchestration": {"retries": -1}}, r"orchestration\.retries.*is -1.*≥ 0"),
        ({"shape": {"sfm": {"views": 2}}}, r"field 'shape\.sfm\.views': is 2 \(expected ≥ 3\)"),
        ({"segmentation": {"contour_level": 1.5}}, r"contour_level.*from 0\.01 to 0\.99"),
    ],
)
def test_bad_config_names_file_and_key(data, pattern):
    with pytest.raises(ConfigError, match=pattern):
        config_from_dict(PipelineConfig, data, source="config.yaml")
