"""A capture server and its clients as threads of the test process (where a test needs to
reach into them: wrap a function, read the server's state)."""

from __future__ import annotations

import threading
from contextlib import contextmanager

from tests.waiting import wait_for


@contextmanager
def running(server, *clients):
    """Runs server.run and every client.run until the block ends, then stops and joins them."""
    stop = threading.Event()
    threads = [threading.Thread(target=part.run, args=(stop,), daemon=True)
               for part in (server, *clients)]
    for thread in threads:
        thread.start()
    try:
        yield
    finally:
        stop.set()
        for thread in threads:
            thread.join(timeout=10)


def wait_synchronised(server, sensor_id: str = "K1", timeout_s: float = 30.0) -> dict:
    """Until the sensor has reported a clock estimate; that report."""
    return wait_for(lambda: server.status()["clients"].get(sensor_id, {}).get("clock") or None,
                    timeout_s, f"{sensor_id} synchronised")
