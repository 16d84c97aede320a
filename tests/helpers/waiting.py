"""Waiting on another process in a test: poll a condition until it holds or time runs out."""

import time


def wait_for(condition, timeout: float) -> bool:
    """Whether `condition()` held within `timeout` seconds (asked every 50 ms)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.05)
    return False
