from __future__ import annotations

import pytest
import yaml

from fragtrack.errors import CalibrationFileError
from fragtrack.io.rigfile import read_rig, rig_to_dict, write_rig
from tests.fixtures_cameras import asymmetric_rig


def test_rig_file_round_trip(tmp_path):
    rig = asymmetric_rig()
    path = write_rig(tmp_path / "rig.yaml", rig)
    back = read_rig(path)
    assert back.is_close(rig, atol=1e-12)
    assert back.camera_ids == ("cam0", "cam1")
    assert yaml.safe_load(path.read_text())["schema_version"] == 1


def _write(tmp_path, data):
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_rig_file_errors_name_file_and_field(tmp_path):
    data = rig_to_dict(asymmetric_rig())
    data["cameras"][1]["focal"] = 12.0
    with pytest.raises(CalibrationFileError, match=r"rig\.yaml.*cameras\[1\].*focal"):
        read_rig(_write(tmp_path, data))

    data = rig_to_dict(asymmetric_rig())
    del data["cameras"][0]["fx"]
    with pytest.raises(CalibrationFileError, match=r"cameras\[0\]\.fx.*missing"):
        read_rig(_write(tmp_path, data))

    data = rig_to_dict(asymmetric_rig())
    data["schema_version"] = 7
    with pytest.raises(CalibrationFileError, match="schema_version"):
        read_rig(_write(tmp_path, data))

    data = rig_to_dict(asymmetric_rig())
    data["cameras"][0]["cam_from_rig"]["R"] = [[1, 0, 0], [0, 1, 0], [0, 0, -1]]
    with pytest.raises(CalibrationFileError, match=r"cameras\[0\]\.rotation_cam_from_rig"):
        read_rig(_write(tmp_path, data))

    data = rig_to_dict(asymmetric_rig())
    data["cameras"][1]["id"] = "cam0"
    with pytest.raises(CalibrationFileError, match="duplicate"):
        read_rig(_write(tmp_path, data))


def test_missing_and_unparsable_rig_file(tmp_path):
    with pytest.raises(CalibrationFileError, match="not found"):
        read_rig(tmp_path / "absent.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("cameras: [unclosed")
    with pytest.raises(CalibrationFileError, match="not valid YAML"):
        read_rig(bad)


def test_write_is_atomic_on_failure(tmp_path):
    path = write_rig(tmp_path / "rig.yaml", asymmetric_rig())
    before = path.read_text()

    class BoomError(Exception):
        pass

    from fragtrack.io.atomic import atomic_path

    with pytest.raises(BoomError), atomic_path(path) as tmp:
        tmp.write_text("half a file")
        raise BoomError
    assert path.read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rig.yaml"]
