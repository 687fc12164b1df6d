"""A headless Chromium driven by Selenium, for the tests of the report's interactive 3-D view.

The browser is the system's (Debian: ``chromium`` and ``chromium-driver``; ``.ci/run``
installs them); Selenium's own driver download is never used (the driver's path is
given).  WebGL runs on SwiftShader, Chromium's software rasteriser.  Every request that
is not a file goes to a proxy that refuses it, so a page that fetches anything from the
network logs an error.
"""

from __future__ import annotations

import os
import shutil

import pytest

BROWSERS = ("chromium", "chromium-browser", "google-chrome")
DRIVERS = ("chromedriver",)

FLAGS = (
    "--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--disable-gpu-sandbox",
    "--enable-unsafe-swiftshader", "--use-angle=swiftshader", "--window-size=1200,900",
    "--proxy-server=127.0.0.1:9", "--proxy-bypass-list=<-loopback>", "--no-first-run",
)


def _which(names):
    extra = "/usr/lib/chromium:/usr/bin"
    for name in names:
        path = shutil.which(name) or shutil.which(name, path=extra)
        if path:
            return path
    return None


def missing() -> str:
    """Why no headless browser can run here ("" when one can)."""
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install -e '.[test]')"
    if _which(BROWSERS) is None:
        return "no chromium on PATH (Debian: apt-get install chromium chromium-driver)"
    if _which(DRIVERS) is None:
        return "no chromedriver on PATH (Debian: apt-get install chromium-driver)"
    return ""


def require_browser() -> None:
    """Skip (fail in CI, where .ci/run installs the browser) when no headless browser can run."""
    why = missing()
    if why:
        if os.environ.get("CI"):
            pytest.fail(f"CI must run the browser test: {why}")
        pytest.skip(why)


def start():
    """A new headless Chromium (selenium WebDriver) that records the page's console."""
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    options = Options()
    options.binary_location = _which(BROWSERS)
    for flag in FLAGS:
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(options=options, service=Service(_which(DRIVERS)))
