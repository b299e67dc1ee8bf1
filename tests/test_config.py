from __future__ import annotations

import dataclasses

import pytest

from fragtrack.config import PipelineConfig, SynthConfig, config_from_dict, load_config
from fragtrack.errors import ConfigError


def test_defaults_and_partial_yaml(tmp_path):
    path = tmp_path / "config.yaml"
    path.write_text("synth:\n  fragments: 7\n  scenario: overlap\n  volume_range_mm3: [200, 900]\n")
    config = load_config(path)
    assert config.synth.fragments == 7
    assert config.synth.scenario == "overlap"
    assert config.synth.volume_range_mm3 == (200.0, 900.0)
    assert config.synth.frames == SynthConfig().frames
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.synth.fragments = 3  # type: ignore[misc]


@pytest.mark.parametrize(
    ("data", "pattern"),
    [
        ({"synth": {"fragmets": 3}}, r"config\.yaml.*synth\.fragmets"),
        ({"synth": {"fragments": "three"}}, r"synth\.fragments.*an integer"),
        ({"synth": {"scenario": "fog"}}, r"synth\.scenario.*one of"),
        ({"synth": {"volume_range_mm3": [1, 2, 3]}}, r"synth\.volume_range_mm3.*2 items"),
        ({"segmentation_typo": {}}, r"unknown keys \['segmentation_typo'\]"),
    ],
)
def test_bad_config_names_file_and_key(data, pattern):
    with pytest.raises(ConfigError, match=pattern):
        config_from_dict(PipelineConfig, data, source="config.yaml")
