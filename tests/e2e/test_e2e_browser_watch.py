"""The browser tests' watch catches what it is there to catch, and the browser leaves no process behind."""

from __future__ import annotations

import pytest
from playwright.sync_api import Browser, Playwright

from cowalk_cli.demo import DemoStack
from tests.e2e import chromium_process
from tests.e2e.browser_watch import PageWatch
from tests.e2e.conftest import API, until

pytestmark = pytest.mark.e2e


def test_the_watch_reports_console_errors_page_errors_and_unexpected_answers(
    browser: Browser, stack: DemoStack
) -> None:
    context = browser.new_context(viewport=chromium_process.VIEWPORT)
    try:
        page = context.new_page()
        watch = PageWatch(stack.base_url)
        watch.attach(page)
        page.goto(f"{stack.base_url}/#/login")
        page.get_by_role("form", name="Sign in").wait_for()
        assert watch.problems() == []

        watch.allow(404, f"{API}/patients/999999")
        page.evaluate(
            """async () => {
                await fetch('/api/v1/patients/999999');  // 401 (not signed in): not allowed
                console.error('something broke');
                setTimeout(() => { throw new Error('uncaught'); }, 0);
            }"""
        )
        page.wait_for_timeout(500)
        problems = watch.problems()
        assert any(
            p.startswith("HTTP 401 for GET") and p.endswith("/api/v1/patients/999999") for p in problems
        )
        assert any("console error: something broke" in p for p in problems)
        assert any("uncaught page error" in p and "uncaught" in p for p in problems)
        assert not any("Failed to load resource" in p for p in problems)  # reported once, as HTTP 401
    finally:
        context.close()


def test_a_chromium_left_running_is_killed_by_pid(playwright: Playwright) -> None:
    _abandoned, processes = chromium_process.launch(playwright)
    assert processes, "launching found no Chromium process"
    assert sorted(chromium_process.kill_leftovers(processes)) == sorted(pid for pid, _ in processes)
    until(lambda: not chromium_process.alive(processes), 10.0)
