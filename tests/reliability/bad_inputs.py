"""The bad-input matrix: every bad input of issue 17 and more, each a change to a copy of a
good experiment (or to the command), with the clean error it must give.

A case's archive holds the good experiment (a link to one already completed in the store) and
the broken copy. The run must end with the case's exit code, a line for the broken experiment
that matches the case's pattern (the file or field named), the good experiment completed, no
traceback, and every file that was in the store before still there with its bytes.
Used by ``tests/reliability/test_bad_inputs.py`` and ``benchmarks/bench_bad_inputs.py``.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import re
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import yaml

from fragtrack.cli import main

GOOD_ID = "exp-000"
EXIT_FAILED, EXIT_INPUT = 1, 2


@dataclass(frozen=True)
class Case:
    """One bad input: how to break the copy ``bad`` of the good experiment, what to expect.

    ``where`` is ``"experiment"`` (the archive runs; the broken experiment's summary line
    must match ``pattern``) or ``"command"`` (the command refuses before any experiment runs;
    its error line must match). ``warns``: the run completes and the broken experiment's
    manifest problems must match ``pattern`` instead.
    """

    name: str
    change: Callable[[Path, Path], Any]
    pattern: str
    code: int = EXIT_FAILED
    where: str = "experiment"
    warns: bool = False
    args: tuple[str, ...] = ()
    slow: bool = False
    extra: dict[str, Any] = field(default_factory=dict)


def _yaml(folder: Path) -> dict[str, Any]:
    return yaml.safe_load((folder / "experiment.yaml").read_text())


def _edit(**changes: Any) -> Callable[[Path, Path], None]:
    def change(bad: Path, _root: Path) -> None:
        data = _yaml(bad)
        data.update(changes)
        (bad / "experiment.yaml").write_text(yaml.safe_dump(data))

    return change


def _edit_camera(index: int, **changes: Any) -> Callable[[Path, Path], None]:
    def change(bad: Path, _root: Path) -> None:
        data = _yaml(bad)
        data["cameras"][index].update(changes)
        (bad / "experiment.yaml").write_text(yaml.safe_dump(data))

    return change


def _drop(key: str) -> Callable[[Path, Path], None]:
    def change(bad: Path, _root: Path) -> None:
        data = _yaml(bad)
        data.pop(key)
        (bad / "experiment.yaml").write_text(yaml.safe_dump(data))

    return change


def _text(text: str | bytes, name: str = "experiment.yaml") -> Callable[[Path, Path], None]:
    def change(bad: Path, _root: Path) -> None:
        data = text.encode("utf-8") if isinstance(text, str) else text
        (bad / name).write_bytes(data)

    return change


def _frame(bad: Path, camera: str, number: int) -> Path:
    return bad / "cameras" / camera / "frames" / f"frame_{number:06d}.png"


def _truncate_frame(bad: Path, _root: Path) -> None:
    path = _frame(bad, "cam1", 12)
    path.write_bytes(path.read_bytes()[:200])


def _resize_frame(bad: Path, _root: Path) -> None:
    path = _frame(bad, "cam0", 7)
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(path), image[:-8, :-8])


def _bright_frame(bad: Path, _root: Path) -> None:
    path = _frame(bad, "cam0", 15)
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    image[100:104, 100:104] = 65535  # 16 pixels above the declared 12 bits
    cv2.imwrite(str(path), image)


def _no_frames(bad: Path, _root: Path) -> None:
    for path in (bad / "cameras" / "cam1" / "frames").iterdir():
        path.unlink()


def _non_utf8_frame_name(bad: Path, _root: Path) -> None:
    folder = os.fsencode(bad / "cameras" / "cam1" / "frames")
    os.rename(os.fsencode(_frame(bad, "cam1", 5)), folder + b"/frame_\xff000005.png")


def _non_utf8_folder(bad: Path, root: Path) -> None:
    os.rename(os.fsencode(bad), os.fsencode(root) + b"/bad-\xe9\xff")


def _duplicate_id(bad: Path, root: Path) -> None:
    twin = root / "twin"
    shutil.copytree(bad, twin, symlinks=True)


def _corrupt_rig(bad: Path, _root: Path) -> None:
    (bad / "rig.yaml").write_text("cameras: [[[ not yaml")


def _rig_without_cam1(bad: Path, _root: Path) -> None:
    rig = yaml.safe_load((bad / "rig.yaml").read_text())
    rig["cameras"] = [c for c in rig["cameras"] if c.get("id") != "cam1"]
    (bad / "rig.yaml").write_text(yaml.safe_dump(rig))


def _rig_nan_focal(bad: Path, _root: Path) -> None:
    rig = yaml.safe_load((bad / "rig.yaml").read_text())
    rig["cameras"][0]["fx"] = float("nan")
    (bad / "rig.yaml").write_text(yaml.safe_dump(rig))


def _camera_ids(*ids: str) -> Callable[[Path, Path], None]:
    def change(bad: Path, _root: Path) -> None:
        data = _yaml(bad)
        for camera, camera_id in zip(data["cameras"], ids, strict=True):
            camera["id"] = camera_id
        (bad / "experiment.yaml").write_text(yaml.safe_dump(data))

    return change


def _resize_background(bad: Path, _root: Path) -> None:
    path = bad / "cameras" / "cam1" / "background" / "background_000002.png"
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(path), image[:-8])


def _store_is_a_file(_bad: Path, root: Path) -> None:
    (root.parent / "store-file").write_text("not a folder")


def _config(text: str) -> Callable[[Path, Path], None]:
    def change(_bad: Path, root: Path) -> None:
        (root.parent / "settings.yaml").write_text(text)

    return change


def _empty_archive(bad: Path, root: Path) -> None:
    for path in root.iterdir():
        if path.is_symlink() or path.is_file():
            path.unlink()
        else:
            shutil.rmtree(path)


CONFIG = ("--config", "{settings}")

CASES: tuple[Case, ...] = (
    # ids (issue items 3, 4)
    Case(
        "id-300-characters",
        _edit(id="x" * 300),
        r"field 'id'.*'x{300}'.*cannot name a store folder.*at most 100",
    ),
    Case("id-trailing-newline", _edit(id="bad\n"), r"has id 'bad\\n'.*cannot name a store folder"),
    Case("id-not-a-string", _edit(id=123), r"experiment.yaml.*field 'id'"),
    Case(
        "id-path-traversal",
        _edit(id="../escape"),
        r"has id '\.\./escape'.*cannot name a store folder",
    ),
    Case("id-duplicate", _duplicate_id, r"id 'bad' is used by several experiments"),
    # numbers out of physical range (issue item 5)
    Case("fps-1e12", _edit(fps=1e12), r"experiment.yaml: field 'fps'"),
    Case("fps-0.001", _edit(fps=0.001), r"experiment.yaml: field 'fps'"),
    Case("fps-text", _edit(fps="fast"), r"experiment.yaml: field 'fps'"),
    Case("density-1e308", _edit(density_g_cm3=1e308), r"field 'density_g_cm3'"),
    Case("density-negative", _edit(density_g_cm3=-2.7), r"field 'density_g_cm3'"),
    Case("exposure-longer-than-a-frame", _edit(exposure_s=0.01), r"field 'exposure_s'"),
    Case("gravity-in-m-s2", _edit(gravity_rig_mm_s2=[0, 9.81, 0]), r"field 'gravity_rig_mm_s2'"),
    Case("gravity-two-numbers", _edit(gravity_rig_mm_s2=[0, 9810]), r"'gravity_rig_mm_s2'"),
    Case("frame-range-reversed", _edit(frame_range=[20, 5]), r"field 'frame_range'"),
    Case("frame-range-outside", _edit(frame_range=[0, 5000]), r"frame_range"),
    Case("bit-depth-20", _edit_camera(0, bit_depth=20), r"field 'cameras\[0\]\.(bit_depth|frames)"),
    Case("bit-depth-text", _edit_camera(0, bit_depth="12"), r"bit_depth"),
    # YAML that is not an experiment
    Case("yaml-syntax-error", _text("id: [unclosed\nfps: 1"), r"experiment.yaml"),
    Case("yaml-not-a-mapping", _text("- just\n- a list\n"), r"experiment.yaml"),
    Case("yaml-empty-file", _text(""), r"experiment.yaml"),
    Case("yaml-not-utf8", _text(b"id: bad\nnotes: caf\xe9\xff\n"), r"experiment.yaml"),
    Case("unknown-key", _edit(fsp=12500.0), r"experiment.yaml.*'fsp'"),
    Case("cameras-not-a-list", _edit(cameras="cam0"), r"field 'cameras'"),
    Case("camera-without-frames-key", _edit_camera(1, frames=None), r"cameras\[1\]"),
    Case("missing-required-fps", _drop("fps"), r"field 'fps'"),
    # calibration
    Case("calibration-file-missing", lambda b, r: (b / "rig.yaml").unlink(), r"rig.yaml not found"),
    Case("calibration-key-missing", _drop("calibration"), r"calibration"),
    Case("calibration-not-yaml", _corrupt_rig, r"rig.yaml"),
    Case("calibration-lacks-a-camera", _rig_without_cam1, r"cam1"),
    # frames
    Case("calibration-nan-focal", _rig_nan_focal, r"rig.yaml.*fx"),
    Case("camera-ids-duplicate", _camera_ids("cam0", "cam0"), r"cam0"),
    Case("camera-id-with-slash", _camera_ids("cam/0", "cam1"), r"cam/0"),
    Case("bit-depth-too-small", _edit_camera(1, bit_depth=8), r"cameras\[1\].*more than 8 bits"),
    Case("background-frame-wrong-size", _resize_background, r"background_000002.png"),
    Case("frames-folder-missing", _edit_camera(1, frames="nowhere"), r"cameras\[1\]\.frames"),
    Case("frames-folder-empty", _no_frames, r"cameras\[1\]\.frames"),
    Case("frame-truncated", _truncate_frame, r"frame 12 skipped", code=0, warns=True, slow=True),
    Case("frame-wrong-size", _resize_frame, r"frame 7 skipped", code=0, warns=True, slow=True),
    Case(
        "frame-above-bit-depth",
        _bright_frame,
        r"1 frame was skipped \(15\): 16 pixels in all hold more than 12 bits",
        code=0,
        warns=True,
        slow=True,
    ),
    Case(
        "frame-name-not-utf8",
        _non_utf8_frame_name,
        r"^bad: completed",  # read by its bytes (OpenCV crashed on the name)
        code=0,
        warns=True,
        slow=True,
    ),
    Case(
        "folder-name-not-utf8", _non_utf8_folder, r"^bad: completed", code=0, warns=True, slow=True
    ),
    # the store
    Case(
        "manifest-entry-corrupt",
        lambda b, r: None,
        r"^bad: completed",  # the broken entry is rewritten; the archive run goes on
        code=0,
        warns=True,
        slow=True,
        extra={"corrupt_manifest": True},
    ),
    # the command, before anything runs
    Case("empty-archive", _empty_archive, r"holds no experiment", code=EXIT_INPUT, where="command"),
    Case(
        "archive-missing",
        lambda b, r: shutil.rmtree(r),
        r"archive folder not found",
        code=EXIT_INPUT,
        where="command",
    ),
    Case(
        "store-is-a-file",
        _store_is_a_file,
        r"cannot create store folder .*store-file",
        code=EXIT_FAILED,
        where="command",
        args=("--store", "{root}/store-file"),
    ),
    Case(
        "max-concurrent-0",
        lambda b, r: None,
        r"argument --max-concurrent",
        code=EXIT_INPUT,
        where="command",
        args=("--max-concurrent", "0"),
    ),
    Case(
        "config-unknown-key",
        _config("tracking:\n  gate_chi3: 2\n"),
        r"settings.yaml.*gate_chi3",
        code=EXIT_INPUT,
        where="command",
        args=CONFIG,
    ),
    Case(
        "config-wrong-type",
        _config("segmentation:\n  k_sigma: lots\n"),
        r"settings.yaml.*k_sigma",
        code=EXIT_INPUT,
        where="command",
        args=CONFIG,
    ),
    Case(
        "config-not-yaml",
        _config("tracking: [\n"),
        r"settings.yaml",
        code=EXIT_INPUT,
        where="command",
        args=CONFIG,
    ),
    Case(
        "maskrcnn-weights-missing",
        lambda b, r: None,
        r"nothing\.pt.*does not exist",
        code=EXIT_INPUT,
        where="command",
        args=("--maskrcnn", "{root}/nothing.pt"),
    ),
)


@dataclass
class Result:
    """What one case's run did."""

    code: int
    out: str
    err: str
    lost: list[str]
    problems: list[str]


def store_files(store: Path) -> dict[str, str]:
    """Every file of the store (temporaries and locks left out) by path, with its SHA-256."""
    files = {}
    for path in store.rglob("*"):
        if path.is_file() and not any(p.startswith(".") for p in path.relative_to(store).parts):
            files[str(path.relative_to(store))] = hashlib.sha256(path.read_bytes()).hexdigest()
    return files


def prepare(case: Case, good: Path, workdir: Path) -> tuple[Path, list[str]]:
    """The case's archive in ``workdir`` (a link to the good experiment, the broken copy) and
    the command's extra arguments."""
    root = workdir / f"archive-{case.name}"  # an archive report of its own
    root.mkdir(parents=True)
    (root / GOOD_ID).symlink_to(good, target_is_directory=True)
    bad = root / "bad"
    shutil.copytree(good, bad, ignore=shutil.ignore_patterns("ground_truth"))
    data = _yaml(bad)
    data["id"] = "bad"
    (bad / "experiment.yaml").write_text(yaml.safe_dump(data))
    case.change(bad, root)
    fill = {"settings": str(workdir / "settings.yaml"), "root": str(workdir)}
    return root, [arg.format(**fill) for arg in case.args]


def run_case(case: Case, good: Path, store: Path, workdir: Path) -> Result:
    """Run ``fragtrack run`` on the case's archive in this process (in-process executor)."""
    root, args = prepare(case, good, workdir)
    if case.extra.get("corrupt_manifest"):
        entry = store / "bad" / "manifest" / "run.json"
        entry.parent.mkdir(parents=True, exist_ok=True)
        entry.write_text("{ not json")
    before = store_files(store)
    out, err = io.StringIO(), io.StringIO()
    argv = ["run", str(root), "--store", str(store), "--in-process", "--quiet", *args]
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse's usage errors
            code = int(exc.code or 0)
    after = store_files(store)
    lost = [key for key, digest in before.items() if after.get(key) != digest]
    lost = [key for key in lost if not key.startswith("bad/")]  # its own entries are rewritten
    problems = _problems(store, "bad")
    return Result(code, out.getvalue(), err.getvalue(), lost, problems)


def _problems(store: Path, experiment_id: str) -> list[str]:
    import json

    path = store / experiment_id / "manifest.json"
    if not path.is_file():
        return []
    return list(json.loads(path.read_text()).get("problems", []))


def check(case: Case, result: Result) -> list[str]:
    """What is wrong with ``result`` for ``case`` (empty: a clean error, nothing lost)."""
    wrong = []
    text = result.out + result.err
    if result.code != case.code:
        wrong.append(f"exit code {result.code}, expected {case.code}")
    if "Traceback" in text:
        wrong.append("a traceback on the terminal")
    if result.lost:
        wrong.append(f"store files lost or changed: {result.lost[:5]}")
    if case.where == "command":
        line = next((x for x in result.err.splitlines() if "error" in x), "")
        if not re.search(case.pattern, line):
            wrong.append(f"error line {line!r} does not match {case.pattern!r}")
        return wrong
    lines = result.out.splitlines()
    good = [x for x in lines if x.startswith(f"{GOOD_ID}:")]
    if good != [f"{GOOD_ID}: completed (cached)"]:
        wrong.append(f"the good experiment: {good}")
    if case.warns:
        found = [*result.problems, *result.out.splitlines()]
        if not any(re.search(case.pattern, line) for line in found):
            wrong.append(f"no problem matches {case.pattern!r}: {result.problems}")
        return wrong
    bad = [x for x in lines if not x.startswith(f"{GOOD_ID}:") and ": failed" in x]
    if not bad or not all(re.search(case.pattern, x) for x in bad):
        wrong.append(f"failed lines {bad} do not match {case.pattern!r}")
    if len(result.err.splitlines()) > 2:
        wrong.append(f"{len(result.err.splitlines())} lines on stderr")
    return wrong


def clean_error(case: Case, result: Result) -> bool:
    """Whether the case ended with its clean error (or warning), whatever else."""
    return not [w for w in check(case, result) if "store files" not in w]


def good_experiment(folder: Path, store: Path) -> Path:
    """A quick synthetic experiment in ``folder``, completed into ``store``; its folder."""
    from tests.reliability.processes import small_archive

    archive = small_archive(folder, experiments=1, seed=5)
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        code = main(["run", str(archive), "--store", str(store), "--in-process", "--quiet"])
    if code != 0:
        raise AssertionError(f"the good experiment did not complete: {out.getvalue()}")
    return archive / GOOD_ID


__all__ = ["CASES", "Case", "Result", "check", "clean_error", "good_experiment", "run_case"]
