"""The bad-input matrix (issue 17's cases and more): each bad input gives a clean error that
names the file or field, the documented exit code, no traceback, the good experiment beside it
completed, and nothing already in the store lost (:mod:`tests.reliability.bad_inputs`)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from tests.reliability.bad_inputs import CASES, check, good_experiment, run_case


@pytest.fixture(scope="module")
def completed(tmp_path_factory) -> tuple[Path, Path]:
    """A good experiment and the store that holds its completed run."""
    root = tmp_path_factory.mktemp("bad-inputs")
    store = root / "store"
    return good_experiment(root / "good", store), store


@pytest.mark.parametrize(
    "case",
    [pytest.param(c, id=c.name, marks=[pytest.mark.slow] if c.slow else []) for c in CASES],
)
def test_bad_input_gives_a_clean_error_and_loses_nothing(case, completed, tmp_path):
    good, store = completed
    result = run_case(case, good, store, tmp_path)
    assert not check(case, result), f"{check(case, result)}\n{result.out}\n{result.err}"


def test_the_error_named_is_the_one_that_stopped_this_run(completed, tmp_path):
    """An older failed entry (a stage this run did not reach) is not reported as its error."""
    good, store = completed
    cases = {case.name: dataclasses.replace(case, name=f"again-{case.name}") for case in CASES}
    first = cases["background-frame-wrong-size"]
    assert not check(first, run_case(first, good, store, tmp_path / "first"))
    then = cases["fps-text"]  # the same experiment, now failing at its validation
    result = run_case(then, good, store, tmp_path / "then")
    assert not check(then, result), result.out
