"""Run every benchmark in this folder (``make bench``); each prints the figures it measured.

Record the figures in ``benchmarks/RESULTS.md`` with date, machine and command.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
import time
from pathlib import Path


def main() -> int:
    here = Path(__file__).parent
    names = sorted(
        info.name for info in pkgutil.iter_modules([str(here)]) if info.name.startswith("bench_")
    )
    failed = []
    for name in names:
        print(f"== benchmarks.{name}", flush=True)
        start = time.perf_counter()
        module = importlib.import_module(f"benchmarks.{name}")
        try:
            status = module.main([]) if hasattr(module, "main") else 0
        except Exception as exc:  # one failing benchmark must not hide the others' figures
            print(f"   FAILED: {exc!r}", flush=True)
            failed.append(name)
            continue
        if status:
            failed.append(name)
        print(f"   ({time.perf_counter() - start:.1f} s)", flush=True)
    if failed:
        print(f"failed: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
