"""A picture of the web view as an operator sees it: Debian's headless Chromium, driven by
Playwright (both optional: `gcs fly --web` saves a screenshot when they are there, and says
why not when they are not).

Playwright's own browser download is never used: the browser is the system's
(`CHROMIUM_PATH`, Debian package chromium), started with the flags that keep it off the
network (no background services, updates or sync).
"""

from __future__ import annotations

import asyncio
import contextlib
import shutil
from collections.abc import Callable
from pathlib import Path

CHROMIUM_PATH = "/usr/bin/chromium"
CHROMIUM_ARGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync")
VIEWPORT_PX = (1500, 980)


class ScreenshotUnavailable(RuntimeError):
    """No browser to take the picture with (the message says what is missing)."""


def chromium_path() -> str:
    """The system Chromium's path; ScreenshotUnavailable when it is not installed."""
    path = CHROMIUM_PATH if Path(CHROMIUM_PATH).exists() else shutil.which("chromium")
    if path is None:
        raise ScreenshotUnavailable("no Chromium (Debian package chromium; `make chromium`)")
    return path


async def save_screenshot(url: str, path: Path, settle_s: float = 2.0,
                          timeout_s: float = 20.0,
                          ready: Callable[[], bool] | None = None) -> Path:
    """Open `url` in headless Chromium, wait until the page has had state from the server,
    then until `ready()` (polled; None: at once), then until the camera image (if any) has
    loaded and `settle_s` more for the traces, and save a full-page PNG at `path`.
    ScreenshotUnavailable without Playwright or Chromium."""
    try:
        from playwright.async_api import TimeoutError as PlaywrightTimeout
        from playwright.async_api import async_playwright
    except ImportError:
        raise ScreenshotUnavailable("Playwright for Python is not installed "
                                    "(pip install playwright)") from None
    executable = chromium_path()
    async with async_playwright() as pw:
        browser = await pw.chromium.launch(executable_path=executable, args=list(CHROMIUM_ARGS))
        try:
            page = await browser.new_page(
                viewport={"width": VIEWPORT_PX[0], "height": VIEWPORT_PX[1]})
            await page.goto(url, timeout=timeout_s * 1000.0)
            await page.wait_for_function("window.gcsView && window.gcsView.updates > 3",
                                         timeout=timeout_s * 1000.0)
            while ready is not None and not ready():
                await asyncio.sleep(0.1)
            with contextlib.suppress(PlaywrightTimeout):  # a vehicle without a camera
                await page.wait_for_function(
                    "(() => { const v = window.gcsView.vehicles[0];"
                    " return !v || !v.cameras.length"
                    " || document.getElementById('camera').naturalWidth > 0; })()",
                    timeout=timeout_s * 1000.0)
            await page.wait_for_timeout(settle_s * 1000.0)
            path.parent.mkdir(parents=True, exist_ok=True)
            await page.screenshot(path=str(path), full_page=True)
        finally:
            await browser.close()
    return path


SCREENSHOT_FILE = "web-view.png"


async def report_screenshot(url: str, report_dir: Path,
                            ready: Callable[[], bool] | None = None
                            ) -> tuple[Path | None, str]:
    """`save_screenshot` of `url` into `report_dir` / SCREENSHOT_FILE once `ready()`: (the
    path, "") or (None, why not) -- a flight's report never fails for want of a picture."""
    try:
        return await save_screenshot(url, report_dir / SCREENSHOT_FILE, ready=ready), ""
    except ScreenshotUnavailable as exc:
        return None, str(exc)
    except Exception as exc:  # the browser's own failures (timeouts, crashes)
        return None, f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
