"""Headless Chromium for the viewer tests: Debian's browser driven through playwright.

The browser is the system's ``/usr/bin/chromium`` (``make test`` installs the Debian
package); playwright never downloads one. The flags keep Chromium off the network: this
machine's network is closed, and without them Chromium retries its background services.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from typing import Any

import pytest

CHROMIUM = "/usr/bin/chromium"
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]

NODE_STATES = """
() => Array.from(document.querySelectorAll('.html-element')).map((el) => {
  const tip = el.querySelector('.html-tooltip').innerHTML;
  return {
    id: el.querySelector('.html-tooltip .id').textContent.replace('#', ''),
    name: el.querySelector('.html-name').textContent,
    detail: el.querySelector('.html-detail').textContent,
    status: (tip.match(/Status: <\\/b>(\\w+)/) || [])[1],
    visible: el.style.visibility !== 'hidden',
  };
})
"""
"""What py_trees_js draws: every behaviour's name, details line and the status in its
tooltip."""

LABEL_BOXES = """
() => {
  const canvas = document.getElementById('bt-canvas-box').getBoundingClientRect();
  return Array.from(document.querySelectorAll('.html-element')).map((el) => {
    const name = el.querySelector('.html-name');
    const range = document.createRange();
    range.selectNodeContents(name);
    const text = range.getBoundingClientRect(), span = name.getBoundingClientRect();
    const left = Math.max(text.left, span.left), right = Math.min(text.right, span.right);
    return {
      id: el.querySelector('.html-tooltip .id').textContent.replace('#', ''),
      name: name.textContent,
      left: left, right: right, top: text.top, bottom: text.bottom,
      font_px: parseFloat(getComputedStyle(name).fontSize),
      in_view: left >= canvas.left && right <= canvas.right &&
        text.top >= canvas.top && text.bottom <= canvas.bottom,
    };
  });
}
"""
"""Where each behaviour's name is drawn on the screen: the box of its text (the font's
ascent to descent, clipped to the label), its font size, and whether it is wholly inside
the canvas."""


@pytest.fixture(scope="session")
def browser_context() -> Iterator[Any]:
    """One headless Chromium for the session (fails, never skips, without the browser)."""
    from playwright.sync_api import sync_playwright

    assert shutil.which(CHROMIUM), f"{CHROMIUM} missing: install the Debian package chromium"
    profile = tempfile.TemporaryDirectory(prefix="bt-insert-chromium-")
    with sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            profile.name,
            executable_path=CHROMIUM,
            args=FLAGS,
            headless=True,
            viewport={"width": 1600, "height": 900},
        )
        try:
            yield context
        finally:
            context.close()
    profile.cleanup()


@pytest.fixture
def page(browser_context: Any) -> Iterator[Any]:
    """A fresh tab; JavaScript errors on the page fail the test."""
    tab = browser_context.new_page()
    errors: list[str] = []
    tab.on("pageerror", lambda error: errors.append(str(error)))
    yield tab
    tab.close()
    assert not errors, errors
