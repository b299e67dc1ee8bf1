"""The experiment-validation step: open an experiment folder, store what it holds."""

from __future__ import annotations

from fragtrack.errors import ArchiveError
from fragtrack.io.archive import open_experiment
from fragtrack.io.store import ArtifactStore

STAGE = "validate"


def validate_experiment(
    store: ArtifactStore, *, experiment_dir: str, experiment_id: str
) -> dict[str, str]:
    """Open ``experiment_dir`` with every check of docs/archive.md and store its description.

    Parameters
    ----------
    store : ArtifactStore
        Where ``<experiment_id>/experiment.json`` is written.
    experiment_dir : str
        The experiment folder.
    experiment_id : str
        The id the run files the experiment under; must be the ``id`` of its experiment.yaml.

    Returns
    -------
    dict
        ``{key: sha256}`` of the one artifact written.

    Raises
    ------
    ArchiveError, FrameReadError, CalibrationFileError
        From :func:`fragtrack.io.archive.open_experiment`, naming the file and the key.
    """
    experiment = open_experiment(experiment_dir)
    if experiment.experiment_id != experiment_id:
        raise ArchiveError(
            f"has id {experiment.experiment_id!r} but the run files it as {experiment_id!r}",
            path=experiment.yaml_path,
            field="id",
        )
    key = store.experiment(experiment_id).summary
    return {key: store.write_json(key, experiment.describe())}
