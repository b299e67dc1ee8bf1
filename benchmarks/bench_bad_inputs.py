"""The bad-input matrix as a count: every case of ``tests/reliability/bad_inputs.py`` run once
(``fragtrack run --in-process`` on a good experiment and a broken copy, the good one already
completed in the store): cases tried, clean errors (the documented exit code, the file or
field named, no traceback, the good experiment completed), and runs that lost or changed a
file already in the store.

Usage::

    python -m benchmarks.bench_bad_inputs [--keep DIR]
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the tests' case list


def main(argv: list[str] | None = None) -> int:
    from tests.reliability.bad_inputs import CASES, check, clean_error, good_experiment, run_case

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--keep", type=Path, help="work in this folder and keep it")
    args = parser.parse_args(argv)
    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    work = args.keep or Path(tempfile.mkdtemp(prefix="bench-bad-inputs-"))
    store = work / "store"
    good = good_experiment(work / "good", store)
    started = time.perf_counter()
    clean = lost = 0
    for case in CASES:
        result = run_case(case, good, store, work / case.name)
        wrong = check(case, result)
        clean += clean_error(case, result)
        lost += bool(result.lost)
        print(f"{case.name:32s} exit {result.code}  {'ok' if not wrong else '; '.join(wrong)}")
    seconds = time.perf_counter() - started
    print()
    print(f"- date: {dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC")
    print(f"- machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores")
    print(f"- load average (1 min): {os.getloadavg()[0]:.2f}")
    print(f"- bad inputs tried: {len(CASES)}; clean errors: {clean}; runs that lost data: {lost}")
    print(f"- time: {seconds:.0f} s for the cases")
    return 0 if clean == len(CASES) and not lost else 1


if __name__ == "__main__":
    sys.exit(main())
