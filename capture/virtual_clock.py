"""A computer's clock as the capture client reads it: the machine's wall clock, optionally
moved by an offset and a drift so that one machine can play several computers whose clocks
disagree (the tests and benchmarks inject up to +-1 s and +-100 ppm).

    client_time = t + offset_s + drift_ppm * 1e-6 * (t - anchor_s),   t = time.time()

so the true offset of this clock against the machine's (the server's, on one machine) at wall
time t is offset_s + drift_ppm * 1e-6 * (t - anchor_s).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field


@dataclass(frozen=True)
class VirtualClock:
    offset_s: float = 0.0
    drift_ppm: float = 0.0
    anchor_s: float = field(default_factory=time.time)

    def now_s(self) -> float:
        return self.at_wall_s(time.time())

    def at_wall_s(self, wall_s: float) -> float:
        return wall_s + self.true_offset_s(wall_s)

    def true_offset_s(self, wall_s: float) -> float:
        return self.offset_s + self.drift_ppm * 1e-6 * (wall_s - self.anchor_s)
