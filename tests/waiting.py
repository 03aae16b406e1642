"""Waiting in tests for something that happens in another thread or process."""

from __future__ import annotations

import time


def wait_for(condition, timeout_s: float, what: str, interval_s: float = 0.2):
    """condition() until it returns something truthy (returned); an AssertionError naming
    `what` after timeout_s."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        result = condition()
        if result:
            return result
        time.sleep(interval_s)
    raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")
