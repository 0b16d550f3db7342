"""The report in a real browser: Debian's chromium, driven headless by Playwright.

Skips with the reason when Playwright or chromium is missing (CI installs chromium where it
can; see the README, "The game report", to enable it). Playwright never downloads a browser
here: it is pointed at the system's chromium.
"""

from __future__ import annotations

import shutil

import pytest
from test_report import make_report

pytest.importorskip("jinja2", reason="the report needs the 'report' extra (Jinja2)")
sync_api = pytest.importorskip(
    "playwright.sync_api", reason="Playwright is not installed (pip install 'rink_sim[browser]')")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="no chromium on PATH (Debian: "
                                "apt-get install -y chromium)")


def test_report_loads_plays_and_sorts_in_chromium(tmp_path):
    out = make_report(tmp_path)
    errors: list[str] = []
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto((out / "index.html").as_uri())
            n_videos = page.locator("video").count()
            assert n_videos == 2
            # every video decodes: readyState >= 2 (HAVE_CURRENT_DATA), no media error
            page.wait_for_function(
                "Array.from(document.querySelectorAll('video')).every(v => v.readyState >= 2"
                " || v.error)", timeout=20_000)
            states = page.evaluate("Array.from(document.querySelectorAll('video'))"
                                   ".map(v => [v.readyState, v.error && v.error.code])")
            assert all(s >= 2 and e is None for s, e in states), states
            # sorting: click "Matched distance", ascending, the undefined cell last; again: reversed
            header = page.locator("th", has_text="Matched distance")
            col = page.evaluate("Array.from(document.querySelectorAll('#overview th'))"
                                ".findIndex(th => th.textContent.startsWith('Matched'))")

            def column() -> list[str]:
                return page.evaluate(f"Array.from(document.querySelectorAll('#overview tbody tr'))"
                                     f".map(r => r.cells[{col}].getAttribute('data-sort'))")

            header.click()
            asc = column()
            assert asc[-1] == "" and asc[0] != ""
            assert header.get_attribute("aria-sort") == "ascending"
            page.locator("th", has_text="Power play").click()
            names = page.evaluate("Array.from(document.querySelectorAll('#overview tbody tr'))"
                                  ".map(r => r.cells[0].textContent.trim())")
            assert names == sorted(names)
            page.locator("th", has_text="Power play").click()
            names_desc = page.evaluate("Array.from(document.querySelectorAll('#overview tbody tr'))"
                                       ".map(r => r.cells[0].textContent.trim())")
            assert names_desc == sorted(names, reverse=True)
            page.screenshot(path=str(tmp_path / "report.png"))
        finally:
            browser.close()
    assert not errors, errors
