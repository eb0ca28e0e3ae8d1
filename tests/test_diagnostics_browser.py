"""The sliding-mode diagnostics panel in headless Chromium: a flying super-twisting vehicle (issue 11)."""

from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image
from playwright.sync_api import Error as PlaywrightError
from playwright.sync_api import sync_playwright

from stviz.app import scene as sc
from stviz.app.dashboard import Dashboard
from stviz.presets import load_preset
from tests.browser import SCREENSHOTS, free_port, launch, wait_for


def _pixels_of(png: bytes, rgb: tuple[int, int, int], tol: int = 40) -> int:
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)
    return int(np.count_nonzero(np.abs(img - np.array(rgb)).sum(axis=2) < tol))


def _shot(chart) -> bytes | None:  # type: ignore[no-untyped-def]
    """The chart's canvas as PNG, or None when the chart replaced its canvas between lookup and shot
    (it redraws at 1 Hz): the caller looks again."""
    try:
        return chart.locator("canvas").screenshot(timeout=20_000)  # type: ignore[no-any-return]
    except PlaywrightError:
        return None


def _colour_count(chart, *colours: tuple[tuple[int, int, int], int]) -> int:  # type: ignore[no-untyped-def]
    png = _shot(chart)
    return -1 if png is None else sum(_pixels_of(png, rgb, tol) for rgb, tol in colours)


def _chart(page, title: str):  # type: ignore[no-untyped-def]
    return page.locator(".uplot", has=page.locator(".u-title", has_text=title)).first


@pytest.mark.slow
def test_phase_portrait_and_estimator_show_for_flying_super_twisting() -> None:
    dash = Dashboard(load_preset("paper-sim"), "127.0.0.1", free_port(), "super-twisting")
    dash.start()
    try:
        with sync_playwright() as p:
            browser = launch(p)
            page = browser.new_page(viewport={"width": 1500, "height": 1400})
            page.set_default_timeout(90_000)
            page.goto(dash.url)
            page.get_by_text("Sliding-mode diagnostics", exact=True).wait_for()
            assert page.locator(".u-title", has_text="phase portrait").count() == 0  # off: nothing drawn
            page.get_by_label("Show diagnostics", exact=True).check()
            wait_for(
                lambda: dash.loop.flights[0].sim.t > 4.0, 120, "the vehicle to fly past its reaching phase"
            )
            blue = sc.COLORS["super-twisting"]
            wait_for(lambda: len(dash.diagnostics_panel.plots) == 4, 60, "the server to build the charts")
            for axis in ("x", "y"):
                phase = _chart(page, f"phase portrait (s_{axis}")
                phase.wait_for()
                # the dots are drawn: many pixels of super-twisting's colour on the chart's canvas
                wait_for(lambda ph=phase: _colour_count(ph, (blue, 40)) > 200, 120,
                         f"the phase portrait of {axis} to draw")  # fmt: skip
                est = _chart(page, f"integral w_{axis} vs matched perturbation")
                # w and −κ τ_d overlap where the integral estimates well: count the two colours together
                wait_for(lambda e=est: _colour_count(e, (blue, 90), ((34, 34, 34), 90)) > 150, 120,
                         f"the estimator of {axis} to draw")  # fmt: skip
                legend = est.locator(".u-legend").inner_text()
                assert f"w_{axis}" in legend and "κ τ_d" in legend
            # what the page shows is what the server drew: the chart's data is the flight's s and s'
            data = dash.diagnostics_panel.plots["phase_x"].data
            assert np.all(np.diff(data[0]) >= 0) and np.max(np.abs(data[0])) < 1.0  # sliding: |s| small
            table = page.get_by_text("| super-twisting | x |", exact=False)
            assert table.count() == 0  # rendered as a table, not as raw markdown
            cell = page.locator("td", has_text="super-twisting").first
            cell.wait_for()
            page.locator(".uplot", has_text="phase portrait").first.scroll_into_view_if_needed()
            page.screenshot(path=str(SCREENSHOTS / "diagnostics.png"), full_page=False)
            browser.close()
    finally:
        dash.stop()
