"""The validation step: open an experiment folder with every check, store what it holds."""

from __future__ import annotations

from fragtrack.errors import ArchiveError, StoreError
from fragtrack.io.archive import open_experiment
from fragtrack.io.experiment_store import Outputs
from fragtrack.io.store import check_experiment_id
from fragtrack.steps.declared import Step, StepContext


def validate_action(context: StepContext) -> Outputs:
    """Open the experiment with every check of docs/archive.md and store its description.

    Raises
    ------
    ArchiveError, FrameReadError, CalibrationFileError
        From :func:`fragtrack.io.archive.open_experiment`, naming the file and the key; an
        ``id`` in experiment.yaml other than the one the run files it under.
    """
    experiment = open_experiment(context.experiment_dir)
    if experiment.experiment_id != context.outputs.experiment_id:
        try:  # why the id could not name the experiment's store folder, if that is why
            check_experiment_id(experiment.experiment_id)
            reason = ""
        except StoreError as exc:
            reason = f" ({exc})"
        raise ArchiveError(
            f"has id {experiment.experiment_id!r} but the run files it as "
            f"{context.outputs.experiment_id!r}{reason}",
            path=experiment.yaml_path,
            field="id",
        )
    return context.outputs.write_summary(experiment.describe())


VALIDATE = Step("validate", "experiment", (), validate_action)
