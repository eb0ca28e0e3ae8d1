"""Helpers for driving the dashboard in real headless Chromium (Debian's, via Playwright)."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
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


def launch(playwright):  # type: ignore[no-untyped-def]
    """Debian's Chromium, headless, with the flags this machine needs (software WebGL)."""
    return playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)


def open_page(browser, url: str, width: int = 1500, height: int = 950, timeout_ms: int = 90_000):  # type: ignore[no-untyped-def]
    """A new page at ``url``; generous default timeouts (software WebGL on 2 cores), conditions not sleeps."""
    page = browser.new_page(viewport={"width": width, "height": height})
    page.set_default_timeout(timeout_ms)
    page.goto(url)
    return page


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


def select(page, label: str, option: str) -> None:  # type: ignore[no-untyped-def]
    page.get_by_label(label, exact=True).click()
    page.get_by_role("option", name=option, exact=True).click()


def number_input_of(page, label: str):  # type: ignore[no-untyped-def]
    """The numeric box beside a viser slider (the label points at the slider's root)."""
    target = page.locator("label", has_text=label).first.get_attribute("for")
    return page.locator(f'[id="{target}"]').locator("xpath=..").locator("input.mantine-NumberInput-input")


def set_slider(page, label: str, value: float) -> None:  # type: ignore[no-untyped-def]
    box = number_input_of(page, label)
    box.fill(f"{value:g}")
    box.press("Enter")
