"""Reports rendered in headless Chromium (Debian's package), as a reader opens them: the page loads
with no console error and asks for nothing outside itself, every image decodes, every in-page link
lands, and the screenshots are not blank. Marked ``browser``: `make test-browser` (CI) runs them;
without Chromium they fail."""

from pathlib import Path

import pytest

from bridgelang.analysis.report import write_report
from tests.chromium import Chromium, blank_share, find_chromium
from tests.factories import gated_runs, write_run

pytestmark = pytest.mark.browser
ROOT = Path(__file__).resolve().parents[1]
MOSTLY_ONE_COLOUR = 0.97  # a blank page is one colour; a report's top is at least 3% text and rules


@pytest.fixture(scope="module")
def browser():
    if not find_chromium():
        pytest.fail("no Chromium: install Debian's package (apt-get install -y --no-install-recommends chromium); "
                    ".ci/run does")
    with Chromium() as chromium:
        yield chromium


def _landing_links(browser) -> list[str]:
    """In-page links whose target is not on the page."""
    return browser.evaluate("[...document.querySelectorAll(\"a[href^='#']\")].map(a => a.getAttribute('href'))"
                            ".filter(h => !document.getElementById(decodeURIComponent(h.slice(1))))")


def test_a_report_renders_with_no_error_and_its_images_decode(browser, tmp_path):
    runs = gated_runs(tmp_path) + [write_run(tmp_path, "six", lambda t, i, m: t != 3 or m == "cleaned",
                                             config={"suites": ["libero_goal"], "modes": ["none", "cleaned", "raw", "full",
                                                     "random", "common_action"], "init_states": list(range(10, 15)),
                                                     "seeds": [7], "policy": "scripted", "planner": "scene",
                                                     "protocol": "openvla", "planner_options": {}, "policy_options": {}},
                                             inits=range(10, 15))]
    _, html = write_report(runs, out_dir=tmp_path / "report", baselines_dir=ROOT / "baselines")
    load = browser.open(html.resolve().as_uri())
    assert load.errors == []
    assert [u for u in load.requests if not u.startswith(("file:", "data:"))] == []  # self-contained
    images = browser.decode_images()
    assert len(images) == 3 and all(i["ok"] and i["width"] > 100 and i["height"] > 100 for i in images), images
    assert _landing_links(browser) == []
    assert browser.evaluate("document.querySelectorAll('nav#contents li').length") == browser.evaluate(
        "document.querySelectorAll('section').length")
    top = browser.screenshot(tmp_path / "top.png", 0, 1200)
    plots = browser.screenshot(tmp_path / "plots.png", browser.top_of("#plots"), 900)
    assert blank_share(top) < MOSTLY_ONE_COLOUR and blank_share(plots) < MOSTLY_ONE_COLOUR
    # following a record link shows the record: on screen, opened
    browser.evaluate("document.querySelector(\"a[href^='#record-']\").click(); new Promise(r => setTimeout(r, 200))")
    target = "document.querySelector(':target')"
    assert browser.evaluate(f"(r => r.bottom > 0 && r.top < innerHeight)({target}.getBoundingClientRect())")
    assert browser.evaluate(f"{target}.open && {target}.querySelector('pre').textContent.includes('trajectory_hash')")


def test_a_blank_page_is_told_from_a_report(browser, tmp_path):
    blank = tmp_path / "blank.html"
    blank.write_text("<!DOCTYPE html><html><body></body></html>")
    assert browser.open(blank.as_uri()).errors == []
    assert blank_share(browser.screenshot(tmp_path / "blank.png", 0, 600)) == 1.0
    broken = tmp_path / "broken.html"
    broken.write_text("<!DOCTYPE html><html><body><img src='data:image/png;base64,AAAA'>"
                      "<script>console.error('planted')</script></body></html>")
    load = browser.open(broken.as_uri())
    assert any("planted" in e for e in load.errors)
    assert [i["ok"] for i in browser.decode_images()] == [False]


@pytest.mark.parametrize("name", sorted(p.name for p in (ROOT / "baselines" / "reports").glob("*.html")))
def test_a_committed_report_loads_cleanly(browser, name):
    load = browser.open((ROOT / "baselines" / "reports" / name).as_uri())
    assert load.errors == [] and [u for u in load.requests if not u.startswith(("file:", "data:"))] == []
    assert all(i["ok"] and i["width"] > 0 for i in browser.decode_images())
    assert _landing_links(browser) == []
