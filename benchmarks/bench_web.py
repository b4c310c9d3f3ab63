"""The dashboard's live session screen in headless Chromium (1280×800) against the demo stack.

A ``DemoStack`` (server, simulated orthosis in real time, bridge) with a running session; Chromium (free to
use every core, see ``_children_on_all_cores``) signs in and opens the session screen, once with
its 3D view open (the default) and once closed; once the charts hold ``FILL_S`` of device time,
``MEASURE_S`` is measured in the page:

* display rate: ``requestAnimationFrame`` callbacks per second (aim >= 60; headless Chromium without a GPU
  may cap or slow it, a real screen's refresh rate caps it too);
* chart redraw time: the session page's ``window.__cowalkSessionPerf.drawMs`` of the redraws in the
  window, p50/p99 (aim p99 <= 8 ms, half a 60 Hz frame);
* long tasks (``PerformanceObserver`` 'longtask', main thread busy > 50 ms) per second (aim at most one in
  the window, 0.2 /s).
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import numpy as np
from playwright.sync_api import Browser, Page, sync_playwright

from benchmarks.common import report
from cowalk_cli.demo import DemoStack
from tests.e2e import chromium_process

API = "/api/v1"
FILL_S = 10.0
"""Device time the charts hold before measuring (their window is 10 s)."""
MEASURE_S = 5.0
LIVENESS_MS = 60_000
LONG_TASKS_AIM_PER_S = 0.2
CLOSE_TIMEOUT_S = 5.0
VIEWER3D_OPEN_KEY = "cowalk.session.viewer3d.open"
"""The session page remembers in localStorage whether its 3D view (an iframe with WebGL) is open."""

LONG_TASKS_SCRIPT = """
window.__benchLongTasks = [];
try {
  new PerformanceObserver((list) => {
    for (const entry of list.getEntries()) window.__benchLongTasks.push(entry.duration);
  }).observe({ type: "longtask", buffered: true });
} catch (error) {
  window.__benchLongTasks = null;  // not supported: reported as such
}
"""

MEASURE_SCRIPT = """
async (windowMs) => {
  const perf = window.__cowalkSessionPerf;
  const draws0 = perf.draws;
  const longTasks0 = window.__benchLongTasks ? window.__benchLongTasks.length : 0;
  let frames = 0;
  const t0 = performance.now();
  let last = t0;
  await new Promise((resolve) => {
    const tick = (now) => {
      frames += 1;
      last = now;
      if (now - t0 < windowMs) requestAnimationFrame(tick); else resolve();
    };
    requestAnimationFrame(tick);
  });
  const draws = perf.draws - draws0;
  const longTasks = window.__benchLongTasks ? window.__benchLongTasks.slice(longTasks0) : null;
  return {
    frames,
    elapsedMs: last - t0,
    draws,
    drawMs: perf.drawMs.slice(-Math.min(draws, perf.drawMs.length)),
    longTasks,
  };
}
"""


def _running_session(stack: DemoStack) -> int:
    """A started session of the demo patient on the simulated device, once the device applies it."""
    with httpx.Client(base_url=f"{stack.base_url}{API}", timeout=10.0) as http:
        login = http.post("/auth/login", json={"username": stack.username, "password": stack.password})
        login.raise_for_status()
        http.cookies.clear()
        http.headers["Authorization"] = f"Bearer {login.json()['access_token']}"
        deadline = time.monotonic() + 30.0
        while http.get("/devices/1/link").json()["state"] != "connected":
            if time.monotonic() > deadline:
                raise RuntimeError("the simulated device did not link")
            time.sleep(0.2)
        patient = http.get("/patients", params={"limit": 1}).json()["data"][0]["id"]
        created = http.post("/sessions", json={"patient_id": patient, "device_id": 1})
        created.raise_for_status()
        session = int(created.json()["id"])
        http.post(f"/sessions/{session}/start").raise_for_status()
        while http.get(f"/sessions/{session}").json()["applied"] is None:
            if time.monotonic() > deadline:
                raise RuntimeError("the device did not apply the session's settings")
            time.sleep(0.2)
        return session


def _wait_for_filled_charts(page: Page) -> None:
    page.wait_for_function(
        "() => Number.isFinite(parseFloat(document.querySelector('[data-testid=charts]')?.dataset.lastT))",
        timeout=LIVENESS_MS,
    )
    first_t = float(page.get_by_test_id("charts").get_attribute("data-last-t") or "nan")
    page.wait_for_function(
        "(t) => parseFloat(document.querySelector('[data-testid=charts]').dataset.lastT) >= t",
        arg=first_t + FILL_S,
        timeout=LIVENESS_MS + FILL_S * 1000,
        polling=200,
    )


@contextmanager
def _children_on_all_cores() -> Iterator[None]:
    """Processes started inside (Playwright's driver, then Chromium's browser, GPU and renderer processes)
    may use every core: ``python -m benchmarks`` pins this thread to one, and a browser squeezed onto the
    server's core measures the squeeze (a clinician's browser runs on another machine)."""
    mine = os.sched_getaffinity(0)
    os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))
    try:
        yield
    finally:
        os.sched_setaffinity(0, mine)


def _screen(browser: Browser, stack: DemoStack, session: int, viewer3d_open: bool) -> dict[str, Any]:
    """One measurement of the session screen in a new context, the 3D view open or closed."""
    context = browser.new_context(viewport=chromium_process.VIEWPORT)
    try:
        context.add_init_script(LONG_TASKS_SCRIPT)
        context.add_init_script(
            f"localStorage.setItem({VIEWER3D_OPEN_KEY!r}, {str(viewer3d_open).lower()!r})"
        )
        page = context.new_page()
        answer = page.request.post(
            f"{stack.base_url}{API}/auth/login", data={"username": stack.username, "password": stack.password}
        )
        if not answer.ok:
            raise RuntimeError(f"sign-in refused: {answer.status} {answer.text()}")
        page.goto(f"{stack.base_url}/#/sessions/{session}")
        _wait_for_filled_charts(page)
        result: dict[str, Any] = page.evaluate(MEASURE_SCRIPT, MEASURE_S * 1000)
        return result
    finally:
        context.close()


def _measure(stack: DemoStack, session: int) -> dict[bool, dict[str, Any]]:
    """Measurements with the 3D view open (the screen's default) and closed."""
    with _children_on_all_cores():
        playwright = sync_playwright().start()  # its driver starts Chromium, which inherits the cores
    try:
        browser, processes = chromium_process.launch(playwright)
        try:
            return {open_: _screen(browser, stack, session, open_) for open_ in (True, False)}
        finally:
            browser.close()
            deadline = time.monotonic() + CLOSE_TIMEOUT_S
            while chromium_process.alive(processes) and time.monotonic() < deadline:
                time.sleep(0.1)
            chromium_process.kill_leftovers(processes)
    finally:
        playwright.stop()


def _report(label: str, result: dict[str, Any]) -> None:
    seconds = result["elapsedMs"] / 1000.0
    fps = result["frames"] / seconds if seconds > 0 else float("nan")
    report(f"session screen display rate, {label}", f"{fps:.1f} fps", ">= 60 fps", fps / 60.0)
    draw_ms = np.asarray(result["drawMs"], dtype=float)
    p50, p99 = (float(np.percentile(draw_ms, q)) for q in (50, 99)) if draw_ms.size else (float("nan"),) * 2
    report(f"chart redraw p99, {label}", f"{p99:.2f} ms (p50 {p50:.2f})", "<= 8 ms", 8.0 / p99)
    print(f"    {result['draws']} redraws ({result['draws'] / seconds:.1f}/s) in {seconds:.1f} s")
    if result["longTasks"] is None:
        print("    long tasks: PerformanceObserver 'longtask' not supported by this browser")
        return
    per_s = len(result["longTasks"]) / seconds
    worst = max(result["longTasks"], default=0.0)
    ratio = LONG_TASKS_AIM_PER_S / per_s if per_s > 0 else float("inf")
    report(f"long tasks, {label}", f"{per_s:.2f}/s (max {worst:.0f} ms)", "<= 0.2 /s", ratio)


def run() -> None:
    """Print the session screen's display rate, chart redraw time and long tasks (headless Chromium)."""
    with tempfile.TemporaryDirectory() as tmp, DemoStack("127.0.0.1", 0, Path(tmp)) as stack:
        session = _running_session(stack)
        results = _measure(stack, session)
    _report("3D view open", results[True])
    _report("3D view closed", results[False])
    load = os.getloadavg()[0]
    print(f"    host load average {load:.1f} on {os.cpu_count()} cores while measuring (other work slows it)")


if __name__ == "__main__":
    run()
