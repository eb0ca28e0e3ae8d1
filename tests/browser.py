"""Helpers for driving the dashboard in real headless Chromium (Debian's, via Playwright)."""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path

import pytest

CHROMIUM = "/usr/bin/chromium"  # Debian's; STVIZ_CHROMIUM=/path/to/chrome points the tests elsewhere
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",
]
SCREENSHOTS = Path(__file__).resolve().parent.parent / "web_assets" / "screenshots"


def chromium_path() -> str:
    """The browser to drive: ``$STVIZ_CHROMIUM`` if set, else Debian's ``/usr/bin/chromium``.

    A missing one fails the test with one line saying what to install: a browser test that
    cannot run is a failure, never a skip.
    """
    __tracebackhide__ = True  # the report shows the test's line and this message, not this helper
    path = os.environ.get("STVIZ_CHROMIUM") or CHROMIUM
    if os.path.isfile(path) and os.access(path, os.X_OK):
        return path
    if path == CHROMIUM:
        hint = "install Debian's chromium (apt-get install chromium) or set STVIZ_CHROMIUM=/path/to/chrome"
    else:
        hint = (
            "point STVIZ_CHROMIUM at a Chromium or Chrome executable, "
            "or unset it and install Debian's chromium (apt-get install chromium)"
        )
    pytest.fail(f"no Chromium at {path}: {hint}")


def launch(playwright):  # type: ignore[no-untyped-def]
    """Chromium (see ``chromium_path``), headless, with the flags this machine needs (software WebGL)."""
    __tracebackhide__ = True
    return playwright.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_ARGS, headless=True)


def open_page(browser, url: str, width: int = 1500, height: int = 950, timeout_ms: int = 90_000):  # type: ignore[no-untyped-def]
    """A new page at ``url``; generous default timeouts (software WebGL on 2 cores), conditions not sleeps."""
    page = browser.new_page(viewport={"width": width, "height": height})
    page.set_default_timeout(timeout_ms)
    page.goto(url)
    return page


@contextmanager
def opened_page(browser, url: str, width: int = 1500, height: int = 950, timeout_ms: int = 90_000):  # type: ignore[no-untyped-def]
    """``open_page`` on a browser a module shares (conftest's ``browser``), closed when the block ends
    (a page left open goes on rendering in software, taking a core from the next test)."""
    page = open_page(browser, url, width, height, timeout_ms)
    try:
        yield page
    finally:
        page.close()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for(cond: Callable[[], object], timeout: float = 30.0, what: str = "condition") -> object:
    """Poll ``cond`` until truthy (software WebGL is slow: wait on conditions, not sleeps)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = cond()
        if v:
            return v
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


def select(page, label: str, option: str, attempts: int = 4) -> None:  # type: ignore[no-untyped-def]
    """Pick ``option`` in the dropdown labelled ``label``.

    A click that lands while the page is still busy (software WebGL) can leave the list closed:
    then it is clicked again, up to ``attempts`` times, and the last try fails as one would.
    """
    box = page.get_by_label(label, exact=True)
    choice = page.get_by_role("option", name=option, exact=True)
    for _ in range(attempts - 1):
        box.click()
        try:
            choice.wait_for(timeout=20_000)
        except Exception:  # the list did not open: close whatever is open and click again
            page.keyboard.press("Escape")
            continue
        choice.click()
        return
    box.click()
    choice.click()


def number_input_of(page, label: str):  # type: ignore[no-untyped-def]
    """The numeric box beside a viser slider (the label points at the slider's root)."""
    target = page.locator("label", has_text=label).first.get_attribute("for")
    return page.locator(f'[id="{target}"]').locator("xpath=..").locator("input.mantine-NumberInput-input")


def set_slider(page, label: str, value: float) -> None:  # type: ignore[no-untyped-def]
    box = number_input_of(page, label)
    box.fill(f"{value:g}")
    box.press("Enter")


def dismiss_webgl_notice(page) -> None:  # type: ignore[no-untyped-def]
    """Close viser's "software WebGL" pop-up (only test browsers render in software) before a screenshot."""
    notice = page.locator(".mantine-Notification-root", has_text="Software WebGL")
    for i in range(notice.count()):
        notice.nth(i).locator("button").first.click()
    if notice.count():
        notice.first.wait_for(state="detached", timeout=10_000)
