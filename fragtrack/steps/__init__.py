"""The experiment's steps, declared once, and the in-process executor that runs them.

- :mod:`.declared`: :class:`~.declared.Step` (stage, unit, config sections, action) and
  :class:`~.declared.WorkUnit` (one run of a step, with its cache key).
- :mod:`.validate`, :mod:`.segment`, :mod:`.track`, :mod:`.shape`, :mod:`.export`: the stage
  actions.
- :mod:`.execute`: the cache check and manifest record of one unit; the in-process executor.
- :mod:`.experiment`: one experiment's run (which units, which digests), for any executor.
- :mod:`.archive`: an archive's jobs, freshness, reruns and summary.

The Prefect executor of the same units is ``tasks/`` (``flows/`` runs it).
"""
