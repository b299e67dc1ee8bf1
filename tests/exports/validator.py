"""The Khronos glTF validator, run as a person would: ``node tools/validate-gltf.mjs FILE...``."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "tools" / "validate-gltf.mjs"
PACKAGE = ROOT / "tools" / "node_modules" / "gltf-validator"


def validate(*paths: Path) -> list[dict]:
    """The validator's reports of ``paths`` (skips the test when node or the package is absent:
    ``make test`` installs both)."""
    node = shutil.which("node")
    if node is None or not PACKAGE.is_dir():
        pytest.skip("node or tools/node_modules/gltf-validator is missing (run `make tools`)")
    done = subprocess.run(
        [node, str(SCRIPT), *map(str, paths)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode in (0, 1), done.stderr
    return json.loads(done.stdout)


def errors(report: dict) -> list[dict]:
    """The messages of severity 0 (errors) in one report."""
    return [m for m in report["issues"]["messages"] if m["severity"] == 0]
