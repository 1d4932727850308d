"""The HTML report opened from disk in headless Chromium: the summary shows, every image loads."""
from __future__ import annotations

import shutil

import pytest

from report_fixture import small_plan, small_report

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")
pytestmark = [pytest.mark.browser, pytest.mark.skipif(
    not (CHROMIUM and DRIVER),
    reason="headless Chromium is not installed (apt-get install -y chromium chromium-driver; scripts/setup.sh does it)")]


@pytest.fixture(scope="module")
def browser():
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed (pip install selenium)")
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1200,900",
                "--allow-file-access-from-files"):
        opts.add_argument(arg)
    driver = webdriver.Chrome(service=Service(DRIVER), options=opts)
    yield driver
    driver.quit()


def test_the_page_shows_the_summary_and_every_image_loads(browser, tmp_path):
    from selenium.webdriver.common.by import By

    out = small_report()
    browser.get((out / "index.html").as_uri())
    summary = browser.find_element(By.ID, "summary")
    assert summary.is_displayed()
    assert f"of {len(small_plan())} cases pass" in summary.text
    images = browser.find_elements(By.TAG_NAME, "img")
    assert len(images) >= len(small_plan())
    browser.execute_script("window.scrollTo(0, document.body.scrollHeight)")
    broken = browser.execute_script(
        "return Array.from(document.images).filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.src)")
    assert broken == []
    for p in small_plan():
        assert browser.find_element(By.ID, p.title).is_displayed()
    browser.save_screenshot(str(tmp_path / "report.png"))
