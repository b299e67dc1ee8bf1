"""Prefect flows: archive → experiment (→ fragments), and the rerun of what failed.

``flows.archive.archive_flow`` fans out one experiment run per experiment folder of an
archive; ``flows.experiment.experiment_flow`` runs one experiment's steps; and
``flows.rerun.rerun_flow`` reads the manifests of a store and reruns the experiments with
failed entries (completed steps come from the cache). ``deploy.yaml`` deploys them.
"""
