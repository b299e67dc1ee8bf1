"""Print the ``[project].dependencies`` of a pyproject.toml, one per line.

The worker images install exactly these (``docker/*.Dockerfile``), so an image can never drift
from ``pyproject.toml``: there is no second list to keep in sync. Standard library only, so it
runs in a bare ``python`` image before anything is installed.

Usage::

    python docker/requirements.py pyproject.toml                 > requirements.txt
    python docker/requirements.py pyproject.toml --only torch,torchvision
"""

from __future__ import annotations

import argparse
import re
import sys
import tomllib
from pathlib import Path

_NAME = re.compile(r"^\s*([A-Za-z0-9][A-Za-z0-9._-]*)")


def canonical_name(requirement: str) -> str:
    """The PEP 503 normalised project name of a requirement string (``Foo_Bar[x]>=1`` →
    ``foo-bar``)."""
    match = _NAME.match(requirement)
    if match is None:
        raise ValueError(f"not a requirement: {requirement!r}")
    return re.sub(r"[-_.]+", "-", match.group(1)).lower()


def project_dependencies(pyproject: str | Path) -> list[str]:
    """``[project].dependencies`` of ``pyproject``, in file order."""
    data = tomllib.loads(Path(pyproject).read_text(encoding="utf-8"))
    dependencies = data.get("project", {}).get("dependencies")
    if not isinstance(dependencies, list) or not all(isinstance(d, str) for d in dependencies):
        raise ValueError(f"{pyproject}: [project].dependencies is not a list of strings")
    return list(dependencies)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("pyproject", type=Path)
    parser.add_argument("--only", default="", help="comma-separated project names to keep")
    args = parser.parse_args(argv)
    dependencies = project_dependencies(args.pyproject)
    if args.only:
        wanted = {canonical_name(name) for name in args.only.split(",") if name.strip()}
        dependencies = [d for d in dependencies if canonical_name(d) in wanted]
        missing = wanted - {canonical_name(d) for d in dependencies}
        if missing:
            print(f"not in {args.pyproject}: {sorted(missing)}", file=sys.stderr)
            return 1
    sys.stdout.write("".join(f"{d}\n" for d in dependencies))
    return 0


if __name__ == "__main__":
    sys.exit(main())
