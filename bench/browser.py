"""Headless Chromium driven by Selenium, for fsurf view's page (bench/view.py and tests/ui/test_view_browser.py).

Debian's `chromium` and `chromium-driver` (`.ci/run` installs them). The
flags keep Chromium off the network it would otherwise reach for (updates,
sync, QUIC): the machines have none, and refused connections slow it down.
"""

from __future__ import annotations

import base64
import contextlib
import os
import shutil
import tempfile
import time

FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-extensions",
    "--force-color-profile=srgb",  # screenshots in the PNG's own colours
    "--force-device-scale-factor=1",  # one CSS pixel, one screenshot pixel
    "--window-size=1400,1000",
)


def find() -> tuple[str, str] | str:
    """(chromium, chromedriver), or why they cannot be used; $FSURF_CHROMIUM and $FSURF_CHROMEDRIVER name others."""
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (it is in the test extra: pip install -e '.[test]')"
    chromium = os.environ.get("FSURF_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
    driver = os.environ.get("FSURF_CHROMEDRIVER") or shutil.which("chromedriver")
    if not (chromium and os.access(chromium, os.X_OK) and driver and os.access(driver, os.X_OK)):
        return "chromium and chromedriver are not installed (apt-get install chromium chromium-driver)"
    return chromium, driver


@contextlib.contextmanager
def chromium(downloads: str | None = None):
    """A headless Chromium WebDriver; `downloads` is where the page's saves land."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    found = find()
    if isinstance(found, str):
        raise RuntimeError(found)
    binary, driver_path = found
    with tempfile.TemporaryDirectory(prefix="fsurf-chromium-") as profile:
        options = webdriver.ChromeOptions()
        options.binary_location = binary
        for flag in FLAGS:
            options.add_argument(flag)
        options.add_argument(f"--user-data-dir={profile}")
        options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
        if downloads:
            options.add_experimental_option(
                "prefs", {"download.default_directory": downloads, "download.prompt_for_download": False}
            )
        driver = webdriver.Chrome(options=options, service=Service(driver_path))
        try:
            if downloads:
                driver.execute_cdp_cmd("Browser.setDownloadBehavior", {"behavior": "allow", "downloadPath": downloads})
            yield driver
        finally:
            driver.quit()


def wait(driver, script: str, timeout: float = 300, *args):
    """Poll a JS expression (a `return ...` body) until it is truthy; its value."""
    end = time.monotonic() + timeout
    while True:
        value = driver.execute_script(script, *args)
        if value:
            return value
        if time.monotonic() > end:
            raise TimeoutError(f"the page never satisfied: {script}")
        time.sleep(0.05)


def settle(driver, timeout: float = 300) -> dict:
    """Wait until the page shows the full image of its newest request (or its error); the page's state."""
    wait(driver, "return window.fsurfView && window.fsurfView.settled()", timeout)
    return driver.execute_script("return window.fsurfView.state")


def shown_png(driver) -> bytes:
    """The PNG bytes the image element shows, as the server sent them."""
    return base64.b64decode(driver.execute_script("return window.fsurfView.png()"))


def cpu_seconds(driver) -> float:
    """CPU seconds (user + system) spent so far by chromedriver and every process under it (Chromium's); Linux only."""
    return process_cpu_seconds(driver.service.process.pid)


def process_cpu_seconds(root: int) -> float:
    """CPU seconds (user + system) spent so far by process `root` and its descendants, from /proc; Linux only."""
    children: dict[int, list[int]] = {}
    times: dict[int, float] = {}
    tick = os.sysconf("SC_CLK_TCK")
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
        except OSError:
            continue  # gone meanwhile
        pid, parent = int(entry), int(fields[1])
        children.setdefault(parent, []).append(pid)
        times[pid] = (int(fields[11]) + int(fields[12])) / tick  # utime, stime
    total, todo = 0.0, [root]
    while todo:
        pid = todo.pop()
        total += times.get(pid, 0.0)
        todo += children.get(pid, [])
    return total
