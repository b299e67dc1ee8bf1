"""The Mask R-CNN weights file: the trained parameters with what they were trained on.

One ``torch.save`` dictionary (read back with ``weights_only=True``: tensors and plain values
only, so a file from elsewhere cannot run code on load): ``format`` ``"fragtrack-maskrcnn"``,
``version``, ``architecture`` (:data:`fragtrack.segmentation.maskrcnn.ARCHITECTURE`),
``fpn_channels``, ``state_dict`` and ``training`` (a flat mapping of what the training saw:
experiments, crops, iterations, final loss). Written atomically; floating-point parameters may
be stored in half precision (:func:`write_weights` ``half``: half the size, as the shipped
weights are) and are read back as float32.

The weights shipped with fragtrack (``fragtrack/data/maskrcnn_default.pt``, its model card in
``docs/maskrcnn.md``) are what a weights setting of ``default``, or none, means.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from fragtrack.errors import InputError
from fragtrack.io.atomic import atomic_path

if TYPE_CHECKING:
    import torch

FORMAT = "fragtrack-maskrcnn"
VERSION = 1
DEFAULT = "default"
"""The weights setting that names the shipped weights."""
_DEFAULT_FILE = "maskrcnn_default.pt"


def default_weights_path() -> Path:
    """Where the shipped weights lie in the installed package."""
    return Path(__file__).resolve().parent.parent / "data" / _DEFAULT_FILE


def resolve_weights(weights: str | os.PathLike[str] | None) -> Path:
    """The weights file a setting names: the shipped file for none or ``default``.

    Raises
    ------
    InputError
        The shipped weights are asked for but not installed.
    """
    if weights is None or str(weights) == DEFAULT:
        path = default_weights_path()
        if not path.is_file():
            raise InputError(
                "is not installed (a broken installation?)",
                path=path,
                field="segmentation.maskrcnn.weights",
                expected="the weights shipped with fragtrack; reinstall, or name a weights file",
            )
        return path
    return Path(weights).expanduser().resolve()


@dataclass(frozen=True, eq=False)
class MaskRCNNWeights:
    """A weights file's content.

    Attributes
    ----------
    architecture : str
    fpn_channels : int
    state_dict : dict of str to torch.Tensor
    training : dict of str to (str, int, float)
    digest : str
        SHA-256 of the file (the cache key of segmentation that used it).
    """

    architecture: str
    fpn_channels: int
    state_dict: dict[str, torch.Tensor]
    training: dict[str, object]
    digest: str = ""


def write_weights(
    path: str | os.PathLike[str], weights: MaskRCNNWeights, *, half: bool = False
) -> None:
    """Write ``weights`` to ``path`` atomically; ``half``: floating-point parameters in half
    precision."""

    def stored(tensor: torch.Tensor) -> torch.Tensor:
        tensor = tensor.detach().cpu()
        return tensor.half() if half and tensor.is_floating_point() else tensor

    payload = {
        "format": FORMAT,
        "version": VERSION,
        "architecture": weights.architecture,
        "fpn_channels": int(weights.fpn_channels),
        "state_dict": {k: stored(v) for k, v in weights.state_dict.items()},
        "training": dict(weights.training),
    }
    import torch  # late: reading an archive should not cost torch's import

    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def file_digest(path: str | os.PathLike[str]) -> str:
    """SHA-256 (hex) of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def read_weights(path: str | os.PathLike[str]) -> MaskRCNNWeights:
    """Read a weights file, checking its format.

    Raises
    ------
    InputError
        The file is missing, not a torch file, or not a fragtrack Mask R-CNN weights file of
        a version this code reads.
    """
    target = Path(path)
    if not target.is_file():
        raise InputError(
            "does not exist",
            path=target,
            expected="a weights file written by `fragtrack train-maskrcnn`",
        )
    import torch

    try:
        payload = torch.load(target, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise InputError(
            f"cannot be read as a torch file ({type(exc).__name__}: {exc})",
            path=target,
            expected="a weights file written by `fragtrack train-maskrcnn`",
        ) from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise InputError(f"is {found!r}", path=target, field="format", expected=repr(FORMAT))
    if payload.get("version") != VERSION:
        raise InputError(
            f"is {payload.get('version')!r}", path=target, field="version", expected=str(VERSION)
        )
    for key, kind in (("architecture", str), ("fpn_channels", int), ("state_dict", dict)):
        if not isinstance(payload.get(key), kind):
            raise InputError(
                f"is {type(payload.get(key)).__name__}",
                path=target,
                field=key,
                expected=kind.__name__,
            )
    for key, value in payload["state_dict"].items():
        if not isinstance(value, torch.Tensor):
            raise InputError(
                f"is {type(value).__name__}",
                path=target,
                field=f"state_dict[{key!r}]",
                expected="a tensor",
            )
    return MaskRCNNWeights(
        architecture=payload["architecture"],
        fpn_channels=payload["fpn_channels"],
        state_dict={
            k: v.float() if v.is_floating_point() else v for k, v in payload["state_dict"].items()
        },
        training=dict(payload.get("training", {})),
        digest=file_digest(target),
    )
