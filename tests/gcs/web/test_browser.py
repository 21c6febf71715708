"""The operator page in a real headless browser (Debian's chromium driven by Playwright) against
a live SITL flight: the map and the camera update, a behaviour switch clicked with the token
changes the mode, a wrong token changes nothing, hand-back and hold return the aircraft to AUTO
and LOITER; `gcs fly --web` saves a screenshot of the
page into its report folder and shows its one-line live status on a terminal."""

from __future__ import annotations

import os
import pty
import select
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from gcs.web.screenshot import CHROMIUM_ARGS, SCREENSHOT_FILE, chromium_path
from tests.gcs.web.conftest import ROOT, TOKEN, LiveStation, write_web_scenario

playwright = pytest.importorskip("playwright.sync_api", reason="needs Playwright for Python")

pytestmark = [
    pytest.mark.external, pytest.mark.integration, pytest.mark.timeout(240),
    pytest.mark.skipif(not Path("/usr/bin/chromium").exists(),
                       reason="needs /usr/bin/chromium (Debian package chromium; make chromium)"),
]


@pytest.fixture
def page(station: LiveStation) -> Iterator[Any]:
    with playwright.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium_path(), args=list(CHROMIUM_ARGS))
        try:
            tab = browser.new_page(viewport={"width": 1500, "height": 980})
            tab.goto(station.base_url)
            tab.wait_for_function("window.gcsView && window.gcsView.updates > 3")
            yield tab
        finally:
            browser.close()


def _camera_png(page: Any) -> np.ndarray:
    data = page.locator("#camera").screenshot()
    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)


def test_map_and_camera_update_during_the_flight(page: Any) -> None:
    canvas = page.locator("#map")
    draws = int(canvas.get_attribute("data-draws"))
    points = int(canvas.get_attribute("data-track-points"))
    page.wait_for_function("document.getElementById('camera').naturalWidth === 320",
                           timeout=20000)
    first = _camera_png(page)
    page.wait_for_timeout(2500)
    assert int(canvas.get_attribute("data-draws")) >= draws + 10  # 10 Hz pushes
    assert int(canvas.get_attribute("data-track-points")) > points  # the aircraft moved
    assert not np.array_equal(first, _camera_png(page))  # new frames, not a still
    assert page.locator("#mode").inner_text() == "AUTO"
    assert page.locator("#behaviour").inner_text() == "none"
    assert "alive" in page.locator("#link").inner_text()
    # The map is drawn, not blank: the track's blue is on the canvas.
    png = cv2.imdecode(np.frombuffer(canvas.screenshot(), np.uint8), cv2.IMREAD_COLOR)
    blue = (png[:, :, 0] > 200) & (png[:, :, 1] > 120) & (png[:, :, 1] < 190)
    assert blue.sum() > 20


def test_clicked_behaviour_switch_with_the_token_changes_the_mode(page: Any) -> None:
    page.select_option("#behaviour-select", "step_response")
    page.fill("#behaviour-args", '{"steps": [{"roll_deg": 12, "hold_s": 600}]}')
    # A wrong token: refused, nothing changes.
    page.fill("#token", "not-the-token-at-all")
    page.click("#switch")
    page.wait_for_function("document.getElementById('reply').textContent.includes('refused')",
                           timeout=10000)
    page.wait_for_timeout(1000)
    assert page.locator("#mode").inner_text() == "AUTO"
    assert page.locator("#behaviour").inner_text() == "none"
    # The right one: the behaviour takes GUIDED.
    page.fill("#token", TOKEN)
    page.click("#switch")
    page.wait_for_function("document.getElementById('mode').textContent === 'GUIDED'",
                           timeout=30000)
    assert "accepted" in page.locator("#reply").inner_text()
    assert page.locator("#behaviour").inner_text() == "step_response"
    page.wait_for_function("document.getElementById('in-command').textContent === 'yes'",
                           timeout=10000)
    events = page.locator("#events").inner_text()
    assert "behaviour_switch" in events and "mode_confirmed" in events
    # Hand back to AUTO: the idle behaviour and the operator hold.
    page.click("#handback")
    page.wait_for_function("document.getElementById('mode').textContent === 'AUTO'",
                           timeout=30000)
    assert page.locator("#behaviour").inner_text() == "none (hold)"
    # Hold: hand back, then LOITER (stop_behaviour's fallback_mode).
    page.click("#hold")
    page.wait_for_function("document.getElementById('mode').textContent === 'LOITER'",
                           timeout=30000)
    page.wait_for_function("document.getElementById('reply').textContent.includes('LOITER')",
                           timeout=10000)
    assert page.locator("#in-command").inner_text() == "no"


def _read_pty(fd: int, proc: subprocess.Popen[bytes], timeout_s: float) -> bytes:
    out = b""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ready, _, _ = select.select([fd], [], [], 0.2)
        if ready:
            try:
                chunk = os.read(fd, 65536)
            except OSError:
                break
            if not chunk:
                break
            out += chunk
        elif proc.poll() is not None:
            break
    return out


def test_gcs_fly_web_saves_a_screenshot_and_shows_a_live_status(tmp_path: Path) -> None:
    scenario = write_web_scenario(tmp_path / "fly.toml", name="web_fly", duration=30.0)
    report = tmp_path / "report"
    env = {k: v for k, v in os.environ.items() if not k.startswith("GCS_")}
    env["GCS_WEB_TOKEN"] = TOKEN
    master, slave = pty.openpty()  # stderr on a terminal: the live status line is printed
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs", "fly", "--scenario", str(scenario), "--speedup", "4",
         "--report-dir", str(report), "--web", "127.0.0.1:0"], cwd=ROOT, env=env,
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=slave)
    os.close(slave)
    try:
        terminal = _read_pty(master, proc, 180.0)
        stdout = proc.communicate(timeout=60)[0].decode()
    finally:
        os.close(master)
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stdout + terminal.decode(errors="replace")[-2000:]
    assert "web view: http://127.0.0.1:" in stdout
    assert f"web view screenshot: {report / SCREENSHOT_FILE}" in stdout
    image = cv2.imread(str(report / SCREENSHOT_FILE))
    assert image is not None and image.shape[1] == 1500 and image.shape[0] >= 900
    # The status line: time, mode, behaviour and the clearance to the true obstacle.
    status = terminal.decode(errors="replace").split("\r")
    lines = [s for s in status if "clearance" in s and " s  AUTO" in s]
    assert lines, status[-5:]
    assert "none" in lines[-1] and " m  setpoints" in lines[-1]
