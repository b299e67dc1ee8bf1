"""The Prefect executor of the declared steps (:mod:`fragtrack.steps`): one task per work
unit, mapped over chunks and fragments, retried on transient I/O, with progress and result
artifacts. A task never computes: it runs :func:`fragtrack.steps.execute.execute_unit`. Only
``tasks/`` and ``flows/`` import Prefect.
"""
