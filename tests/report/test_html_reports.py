"""The HTML reports looked at as a person would, in headless Chromium, offline: every fragment
is in the table and in the plots, every axis says its unit, the 3D views draw, nothing is
fetched from the network and no script fails."""

from __future__ import annotations

import io
import re

import numpy as np
import pytest
from PIL import Image

from fragtrack.io.store import ArtifactStore
from fragtrack.report.store_reports import archive_report_key
from fragtrack.schema import FRAGMENTS
from tests.report.conftest import keep_screenshot

PLOTS = """() => Array.from(document.querySelectorAll('.js-plotly-plot')).map(gd => ({
  id: gd.id,
  names: gd.data.map(t => t.name || ''),
  axes: Object.entries(gd._fullLayout)
    .filter(([k]) => /^[xy]axis\\d*$/.test(k))
    .map(([k, a]) => ({name: k, title: (a.title && a.title.text) || '', type: a.type,
                       labels: a.showticklabels !== false})),
  scenes: Object.entries(gd._fullLayout)
    .filter(([k]) => /^scene\\d*$/.test(k))
    .map(([k, s]) => ['xaxis', 'yaxis', 'zaxis'].map(n => (s[n].title && s[n].title.text) || '')),
}))"""
FRAGMENT_TRACE = re.compile(r"fragment \d+(?=$| )")
WITH_UNIT = re.compile(r"\(\S[^()]*\)$")
PER_FRAGMENT = (
    "trajectories-3d",
    "positions-t",
    "speeds-t",
    "camera-cam0",
    "camera-cam1",
    "meshes-3d",
    "cumulative-mass",
    "speed-mass",
    "launch-directions",
    "energy-budget",
)


def _coloured_share(png: bytes) -> float:
    """Share of an image's pixels that are strongly coloured (the fragments' colours, not the
    white, grey and pale-blue of an empty plot)."""
    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), np.float64) / 255.0
    high, low = rgb.max(axis=2), rgb.min(axis=2)
    saturation = np.where(high > 0, (high - low) / np.maximum(high, 1e-9), 0.0)
    return float(np.mean((saturation > 0.45) & (high > 0.25)))


def _drawn(visit_page, count: int) -> list[dict]:
    visit_page.page.wait_for_function(
        f"document.querySelectorAll('.js-plotly-plot').length >= {count} && "
        "Array.from(document.querySelectorAll('.js-plotly-plot')).every(g => g._fullLayout)",
        timeout=30_000,
    )
    visit_page.page.wait_for_timeout(500)  # WebGL scenes draw on the next frames
    return visit_page.page.evaluate(PLOTS)


def _check_axes(plot: dict) -> None:
    for axis in plot["axes"]:
        if axis["type"] == "category" or not axis["labels"]:
            continue
        assert WITH_UNIT.search(axis["title"]), (plot["id"], axis)
    for scene in plot["scenes"]:
        assert all(WITH_UNIT.search(title) for title in scene), (plot["id"], scene)
    assert plot["axes"] or plot["scenes"], plot["id"]


def test_experiment_report_shows_every_fragment_offline(report_run, visit, tmp_path):
    store = ArtifactStore(str(report_run.store))
    fragments = store.read_table("exp-000/fragments.parquet", FRAGMENTS)
    names = {f"fragment {t}" for t in fragments["track_id"]}
    assert len(names) == 5 and set(fragments["status"]) == {"ok"}

    seen = visit((report_run.store / "exp-000" / "report.html").as_uri())
    plots = {plot["id"]: plot for plot in _drawn(seen, len(PER_FRAGMENT) + 1)}

    # the results table: one row per fragment, with its status and uncertainties
    cells = seen.page.eval_on_selector_all(
        "#results tbody tr", "rows => rows.map(r => Array.from(r.cells).map(c => c.innerText))"
    )
    assert {row[0] for row in cells} == names and len(cells) == len(fragments)
    headers = seen.page.eval_on_selector_all("#results th", "hs => hs.map(h => h.innerText)")
    mass_column = [h.replace("\n", " ") for h in headers].index("mass (g)")
    for row, fragment in zip(cells, fragments.itertuples(), strict=True):
        assert row[1] == fragment.status
        value, sigma = (float(part) for part in row[mass_column].split("±"))
        assert value == pytest.approx(fragment.mass_g, abs=sigma / 10)
        assert sigma == pytest.approx(fragment.mass_sigma_g, rel=0.05)
    totals = seen.page.inner_text("#totals")
    assert "total mass (g)" in totals and "Weibull" in totals and "Grady" in totals

    # every fragment is in every per-fragment plot; every axis says its unit
    assert set(PER_FRAGMENT) <= set(plots), sorted(plots)
    for plot_id in PER_FRAGMENT:
        shown = {m.group(0) for n in plots[plot_id]["names"] if (m := FRAGMENT_TRACE.match(n))}
        assert shown == names, (plot_id, plots[plot_id]["names"])
    for plot in plots.values():
        _check_axes(plot)
    assert any("Weibull" in name for name in plots["cumulative-mass"]["names"])
    assert any("free flight" in name for name in plots["speeds-t"]["names"])
    # the frames are drawn under the overlays, from the page itself
    for camera in ("cam0", "cam1"):
        source = seen.page.get_attribute(f"#camera-{camera} .imagelayer image", "href")
        assert source is not None and source.startswith("data:image/png;base64,")

    # the 3D views render: WebGL scenes with the fragments' colours in them
    for plot_id in ("trajectories-3d", "meshes-3d"):
        assert seen.page.locator(f"#{plot_id} .gl-container canvas").count() >= 1
        shot = seen.page.locator(f"#{plot_id}").screenshot(path=str(tmp_path / f"{plot_id}.png"))
        assert _coloured_share(shot) > 0.005, plot_id
        keep_screenshot(tmp_path / f"{plot_id}.png")

    page_shot = tmp_path / "experiment-report.png"
    seen.page.screenshot(path=str(page_shot), full_page=True)
    keep_screenshot(page_shot)
    assert seen.errors == [] and seen.console_errors == []
    assert seen.refused == []
    plotly_files = [key for key in store.list("_assets") if key.endswith(".js")]
    assert len(plotly_files) == 1


def test_archive_report_has_a_row_per_experiment_linking_its_report(report_run, visit, tmp_path):
    key = archive_report_key(str(report_run.archive))
    seen = visit((report_run.store / key).as_uri())
    plots = _drawn(seen, 3)
    rows = seen.page.eval_on_selector_all(
        "#experiments tbody tr", "rows => rows.map(r => Array.from(r.cells).map(c => c.innerText))"
    )
    assert [row[:3] for row in rows] == [["exp-000", "completed", "5 (5)"]]
    assert "±" in rows[0][3] and "±" in rows[0][4]
    for plot in plots:
        assert "exp-000" in plot["names"], plot
        _check_axes(plot)
    shot = tmp_path / "archive-report.png"
    seen.page.screenshot(path=str(shot), full_page=True)
    keep_screenshot(shot)
    seen.page.click("#experiments a")
    seen.page.wait_for_url("**/exp-000/report.html")
    seen.page.wait_for_selector("#results")
    assert seen.errors == [] and seen.refused == []
