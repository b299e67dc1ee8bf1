"""Synthetic experiments with ground truth: rig, shapes, motion, renderer, archive writer.

Everything here is pure computation except :mod:`fragtrack.synth.writer` (and
:mod:`fragtrack.synth.archive` above it), which write through :mod:`fragtrack.io`.
"""
