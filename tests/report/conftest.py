"""A small synthetic archive run through the command line (in process) once for the report
tests, and a headless Chromium that may load ``file://`` URLs only."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from fragtrack import cli
from fragtrack.synth.archive import synthesize_archive
from tests.synth_small import small_synth

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
SCREENS = Path("/tmp/report-screens")
FRAGMENTS = 5


@dataclass(frozen=True)
class RunStore:
    archive: Path
    store: Path


@pytest.fixture(scope="session")
def report_run(tmp_path_factory: pytest.TempPathFactory) -> RunStore:
    """A five-fragment experiment (30 frames, 320 px) run by ``fragtrack run --in-process``."""
    root = tmp_path_factory.mktemp("report")
    archive = root / "archive"
    synthesize_archive(archive, small_synth(fragments=FRAGMENTS, frames=30, size_px=320, seed=5))
    store = root / "store"
    code = cli.main(["run", str(archive), "--store", str(store), "--in-process", "--quiet"])
    assert code == 0
    return RunStore(archive, store)


@dataclass
class Visit:
    """What a page did: uncaught JS errors, console errors, the requests refused."""

    page: Any
    errors: list[str] = field(default_factory=list)
    console_errors: list[str] = field(default_factory=list)
    refused: list[str] = field(default_factory=list)


@pytest.fixture(scope="session")
def browser() -> Iterator[Any]:
    playwright_api = pytest.importorskip("playwright.sync_api")
    if not CHROMIUM.exists():
        pytest.skip(f"no Chromium at {CHROMIUM} (make test installs Debian's chromium)")
    with playwright_api.sync_playwright() as playwright:
        launched = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield launched
        launched.close()


@pytest.fixture
def visit(browser: Any) -> Iterator[Any]:
    """``visit(url)``: a new page with every non-``file://`` request aborted and recorded."""
    pages = []

    def open_page(url: str) -> Visit:
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        seen = Visit(page)
        page.on("pageerror", lambda error: seen.errors.append(str(error)))
        page.on(
            "console",
            lambda message: (
                seen.console_errors.append(message.text) if message.type == "error" else None
            ),
        )

        def route(request_route: Any) -> None:
            url = request_route.request.url
            if url.startswith("file://"):
                request_route.continue_()
            else:
                seen.refused.append(url)
                request_route.abort()

        page.route("**/*", route)
        page.goto(url)
        pages.append(page)
        return seen

    yield open_page
    for page in pages:
        page.close()


def keep_screenshot(path: Path) -> None:
    """Copy a screenshot to :data:`SCREENS` for a person to look at."""
    SCREENS.mkdir(parents=True, exist_ok=True)
    shutil.copy(path, SCREENS / path.name)
