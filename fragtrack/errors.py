"""The exception hierarchy of fragtrack.

Every message says what was wrong and, where it can, where (file, field) and what was expected,
so that a user can fix the input without reading the code. Library code raises these; only the
command line turns them into exit codes.
"""

from __future__ import annotations

from os import PathLike


class FragtrackError(Exception):
    """Base class of every error that fragtrack raises on purpose."""


class InputError(FragtrackError, ValueError):
    """Input data (a file, a table, an argument) is not what a stage expects.

    Parameters
    ----------
    message : str
        What is wrong.
    path : str or PathLike, optional
        The file or folder that holds the bad input.
    field : str, optional
        The key, column or argument that is wrong.
    expected : str, optional
        What would have been accepted.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | PathLike[str] | None = None,
        field: str | None = None,
        expected: str | None = None,
    ) -> None:
        self.message = message
        self.path = None if path is None else str(path)
        self.field = field
        self.expected = expected
        parts = []
        if self.path is not None:
            parts.append(self.path)
        if field is not None:
            parts.append(f"field '{field}'")
        prefix = ": ".join(parts)
        text = f"{prefix}: {message}" if prefix else message
        if expected is not None:
            text += f" (expected {expected})"
        super().__init__(text)


class ConfigError(InputError):
    """A configuration file or value is invalid."""


class ArchiveError(InputError):
    """An experiment archive or one of its files is missing, malformed or inconsistent."""


class FrameReadError(ArchiveError):
    """A frame could not be read or decoded."""


class CalibrationFileError(InputError):
    """A rig or calibration file is missing or malformed."""


class SchemaError(InputError):
    """A table does not have the columns or types that its schema requires."""


class CalibrationError(FragtrackError):
    """Calibration could not be computed (too few usable views, degenerate targets, ...)."""


class GeometryError(FragtrackError):
    """A geometric computation is degenerate (parallel rays, points behind a camera, ...)."""


class StoreError(FragtrackError):
    """The artifact store could not be read or written."""


class StageError(FragtrackError):
    """A pipeline stage failed for a reason other than bad input."""
