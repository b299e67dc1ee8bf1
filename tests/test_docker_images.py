"""The worker images install exactly pyproject's dependencies (no Docker engine here: the
Dockerfiles and the requirements they generate are read and checked)."""

from __future__ import annotations

import fnmatch
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from packaging.specifiers import SpecifierSet

REPO = Path(__file__).resolve().parents[1]
DOCKER = REPO / "docker"
IMAGES = {
    "worker-cpu": r"https://download\.pytorch\.org/whl/cpu",
    "worker-gpu": r"https://download\.pytorch\.org/whl/cu1\d\d",
}
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())
DEPENDENCIES = PYPROJECT["project"]["dependencies"]


def instructions(dockerfile: Path) -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) pairs, continuation lines joined, comments dropped."""
    result: list[tuple[str, str]] = []
    pending = ""
    for raw in dockerfile.read_text().splitlines():
        line = raw.strip()
        if not pending and (not line or line.startswith("#")):
            continue
        if line.endswith("\\"):
            pending += line[:-1] + " "
            continue
        line = pending + line
        pending = ""
        keyword, _, arguments = line.partition(" ")
        result.append((keyword.upper(), arguments.strip()))
    assert not pending, f"{dockerfile}: ends inside a continued line"
    return result


def shell_commands(run: str) -> list[list[str]]:
    """The simple commands of a RUN line, split at && and ; (enough for these files)."""
    commands: list[list[str]] = [[]]
    for token in shlex.split(run):
        if token in ("&&", ";", "||"):
            commands.append([])
        else:
            commands[-1].append(token)
    return [command for command in commands if command]


def requirements(*args: str, pyproject: Path = REPO / "pyproject.toml") -> list[str]:
    done = subprocess.run(
        [sys.executable, str(DOCKER / "requirements.py"), str(pyproject), *args],
        capture_output=True,
        text=True,
        check=True,
    )
    return done.stdout.splitlines()


def test_generated_requirements_are_pyprojects_dependencies(tmp_path):
    assert requirements() == DEPENDENCIES
    torch = [d for d in DEPENDENCIES if re.match(r"torch(vision)?\b", d)]
    assert requirements("--only", "torch,torchvision") == torch
    # the script reads the file it is given (no list of its own)
    other = tmp_path / "pyproject.toml"
    other.write_text('[project]\nname = "x"\ndependencies = ["numpy>=2", "Torch_Vision==1.0"]\n')
    assert requirements(pyproject=other) == ["numpy>=2", "Torch_Vision==1.0"]
    assert requirements("--only", "torch.vision", pyproject=other) == ["Torch_Vision==1.0"]
    failed = subprocess.run(
        [sys.executable, str(DOCKER / "requirements.py"), str(other), "--only", "scipy"],
        capture_output=True,
        text=True,
    )
    assert failed.returncode == 1 and "scipy" in failed.stderr


@pytest.mark.parametrize("image", sorted(IMAGES))
def test_image_installs_exactly_the_project(image):
    dockerfile = DOCKER / f"{image}.Dockerfile"
    steps = instructions(dockerfile)
    # pinned base: an exact Python release that pyproject's requires-python accepts
    bases = [arguments for keyword, arguments in steps if keyword == "FROM"]
    assert len(bases) == 1
    match = re.fullmatch(r"python:(\d+\.\d+\.\d+)-slim-[a-z]+(@sha256:[0-9a-f]{64})?", bases[0])
    assert match, f"{dockerfile}: base {bases[0]!r} is not an exact python release"
    assert SpecifierSet(PYPROJECT["project"]["requires-python"]).contains(match.group(1))

    generated: dict[str, list[str]] = {}
    installs: list[list[str]] = []
    copied: list[str] = []
    for keyword, arguments in steps:
        if keyword == "COPY":
            copied += shlex.split(arguments)[:-1]
        if keyword != "RUN":
            continue
        for command in shell_commands(arguments):
            if command[:2] == ["python", "requirements.py"]:
                assert ">" in command, f"{command}: the requirements must go to a file"
                target = command[command.index(">") + 1]
                assert command[2] == "pyproject.toml"
                generated[target] = requirements(*command[3 : command.index(">")])
            if command[:2] == ["pip", "install"]:
                installs.append(command[2:])
    assert "pyproject.toml" in copied and "docker/requirements.py" in copied

    # every pip install names generated files, the torch index, or the project without deps
    installed: list[str] = []
    project_installed = False
    for arguments in installs:
        rest = list(arguments)
        if "--index-url" in rest:
            index = rest.pop(rest.index("--index-url") + 1)
            rest.remove("--index-url")
            assert re.fullmatch(IMAGES[image], index), f"{image}: torch from {index}"
        while "--requirement" in rest:
            path = rest.pop(rest.index("--requirement") + 1)
            rest.remove("--requirement")
            assert path in generated, f"{image}: installs {path}, not generated from pyproject"
            installed += generated[path]
        if rest:
            assert rest == ["--no-deps", "/opt/fragtrack"], f"{image}: pip install {arguments}"
            project_installed = True
    assert project_installed
    assert sorted(set(installed)) == sorted(DEPENDENCIES)  # all of them, nothing else
    run_lines = [a for k, a in steps if k == "RUN"]
    assert "pip check" in run_lines[-1] or any("pip check" in line for line in run_lines[-2:])

    # not root at run time
    users = [arguments for keyword, arguments in steps if keyword == "USER"]
    assert users and users[-1].split(":")[0] not in ("root", "0")

    # the per-Dockerfile .dockerignore lets through every path that is copied
    ignore = (DOCKER / f"{image}.Dockerfile.dockerignore").read_text().splitlines()
    allowed = [line[1:] for line in ignore if line.startswith("!")]
    for source in copied:
        assert any(
            fnmatch.fnmatch(source, pattern) or fnmatch.fnmatch(f"{source}/x", pattern)
            for pattern in allowed
        ), f"{image}: COPY {source} is excluded by its .dockerignore"
        assert (REPO / source).exists()


def test_deployments_use_these_images():
    deploy = (REPO / "deploy.yaml").read_text()
    version = PYPROJECT["project"]["version"]
    for image in IMAGES:
        assert f'"fragtrack/{image}:{version}"' in deploy
        assert f"fragtrack/{image}:{version}" in (DOCKER / f"{image}.Dockerfile").read_text()
