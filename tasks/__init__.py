"""Prefect tasks: thin wrappers that read inputs from the store, call fragtrack, write outputs.

A task never computes: it loads, calls one library function, saves, and returns a small
reference (a dict of keys and digests). Only ``tasks/`` and ``flows/`` import Prefect.
"""
