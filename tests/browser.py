"""A real headless browser for the tests that drive hclt's pages: Debian's Chromium
with its driver (``apt-get install chromium chromium-driver``; ``.ci/run`` installs
them), through Selenium. The flags keep Chromium off the network it would otherwise
try to reach at start-up (component updates, sync, field trials), which this closed
network refuses."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run", "--window-size=1200,900")


def chromium(profile: Path):
    """A Chromium WebDriver with a fresh user-data folder ``profile``; fails the test
    (never skips it) when Chromium or its driver is missing."""
    from selenium import webdriver

    binary = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    if binary is None or driver is None:
        pytest.fail("Chromium and its driver are needed: apt-get install -y chromium chromium-driver",
                    pytrace=False)
    options = webdriver.ChromeOptions()
    options.binary_location = binary
    for flag in (*CHROMIUM_FLAGS, f"--user-data-dir={profile}"):
        options.add_argument(flag)
    return webdriver.Chrome(options=options, service=webdriver.ChromeService(executable_path=driver))
