"""Headless Chromium for the instrument page's tests and benchmark (Debian's chromium and chromium-driver,
driven by Selenium from the `test` extra), started as this machine's closed network needs it."""

from __future__ import annotations

from pathlib import Path

CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"
# without the background-networking flags Chromium keeps dialling Google's hosts, which a closed network refuses
FLAGS = ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync")  # fmt: skip


def installed() -> bool:
    return Path(CHROMIUM).exists() and Path(CHROMEDRIVER).exists()


def headless_chromium(width: int = 1000, height: int = 760, console: bool = False):
    """A Selenium driver of headless Chromium; console: keep the page's console log (get_log("browser"))."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    for flag in (*FLAGS, f"--window-size={width},{height}"):
        opts.add_argument(flag)
    opts.binary_location = CHROMIUM
    if console:
        opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
