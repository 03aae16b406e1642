"""Clock synchronisation of a capture client with the server: NTP-style exchanges, filtered by
their round trip, fitted for offset and drift. Pure computation: the client and server code
does the exchanges and feeds the four stamps of each here.

One exchange (`SyncSample`): the client sends at t1 (client clock), the server receives at t2
and replies at t3 (server clock), the client receives at t4 (client clock). With one-way
delays d_out (client -> server) and d_back (server -> client):

    offset_s     = ((t1 - t2) + (t4 - t3)) / 2 = true offset + (d_back - d_out) / 2
    round_trip_s = (t4 - t1) - (t3 - t2)       = d_out + d_back

Sign convention, everywhere in this module: offset = client clock minus server clock, so

    server_time = client_time - offset        client_time = server_time + offset

A client whose clock is 1 s ahead of the server's has offset +1 s.

A sample's error (d_back - d_out) / 2 is at most half its round trip, and it is small only when
neither direction was queued. `ClockEstimator` therefore trusts exchanges by their round trip
(minimum-delay filtering): within each bin of time it keeps the few exchanges with the lowest
round trips, drops those that still took much longer than the window's fastest, and fits a
straight line, offset against client time, weighted towards the fastest exchanges. The slope
is the drift (dimensionless: 50e-6 is 50 ppm, the client gaining 50 us per second).

Every default is a module constant below, with its reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# A drift of 100 ppm (the most kviz must handle) moves the offset by 0.1 ms every second, the
# whole tracking budget: the fit must carry a slope, and the slope must be known to a few ppm.
# The slope's noise goes as scatter / span (simulated, 50-300 us delays and 20-ms queueing:
# within 2 ppm after 30 s, 8 ppm after 10 s). (assumed) A PC's quartz rate wanders by well
# under 1 ppm per minute in a temperature-stable room, so over 30 s the offset is still a
# straight line.
WINDOW_S = 30.0
# The three fastest exchanges of each second are kept. The classic NTP clock filter keeps the
# least-delayed of its last 8 exchanges; at the 50-200 ms exchange periods of kviz a 1-s bin
# holds 5-20, and when queueing hits a minority of exchanges its fastest three are mostly
# clean. Three points a second rather than one cut the fit's noise by about a quarter on a
# 10-s window (simulated: worst end-of-window offset error of 300 runs 58 -> 42 us).
BIN_S = 1.0
KEPT_PER_BIN = 3
# An exchange whose round trip exceeds the window's fastest by more than this was queued: its
# offset could be off by up to half of the excess, so it is dropped (a bin congested
# throughout loses all its exchanges). 0.5 ms is above the base-delay jitter of an idle
# switched LAN with OS scheduling (a few hundred us), so ordinary exchanges pass, and what it
# admits is off by at most 0.25 ms before weighting.
ROUND_TRIP_MARGIN_S = 0.5e-3
# Fit weight 1 / (round-trip excess + this), per unit of residual (squared in the normal
# equations): an exchange 0.5 ms slower counts about 1/100 as much as the fastest. The
# floor is the scale of base-delay jitter; without it the single fastest exchange would take
# all the weight and its own asymmetry (tens of us) would go straight into the estimate.
ROUND_TRIP_EXCESS_FLOOR_S = 50e-6
# Minimum-delay filtering compares exchanges: fewer than this, and all of them could have been
# queued without anything showing it. 5 exchanges take at most 1 s at a 200-ms period.
MIN_SAMPLES = 5
# The drift is fitted once the kept exchanges span this much (and number at least three, so
# that a line has residuals to judge it by). Over 2 s, six exchanges with ~50 us scatter give
# the slope a noise of ~35 ppm, a third of the +-100 ppm it must resolve; over less, a fitted
# slope can be worse than none, and a 100-ppm drift moves the offset by only 0.2 ms anyway.
MIN_DRIFT_SPAN_S = 2.0
MIN_DRIFT_POINTS = 3
# The paper kept all its computers' clocks within 2 ms of each other with PTP (DomainTime II).
WARNING_THRESHOLD_S = 2e-3


@dataclass(frozen=True)
class SyncSample:
    """One exchange: t1 client send, t2 server receive, t3 server reply (server clock), t4
    client receive (client clock), all in seconds."""

    t1_client_s: float
    t2_server_s: float
    t3_server_s: float
    t4_client_s: float

    def __post_init__(self):
        stamps = (self.t1_client_s, self.t2_server_s, self.t3_server_s, self.t4_client_s)
        if not all(math.isfinite(t) for t in stamps):
            raise ValueError(f"sync sample with a non-finite stamp: {stamps}")
        # Time running backwards within one exchange is a clock step or a mixed-up reply.
        if self.t4_client_s < self.t1_client_s or self.t3_server_s < self.t2_server_s:
            raise ValueError(f"sync sample with stamps out of order: {stamps}")

    @property
    def offset_s(self) -> float:
        """Client minus server, off by (d_back - d_out) / 2 (at most half the round trip)."""
        return ((self.t1_client_s - self.t2_server_s) + (self.t4_client_s - self.t3_server_s)) / 2

    @property
    def round_trip_s(self) -> float:
        """Time on the network, both ways: the client's wait less the server's hold."""
        return (self.t4_client_s - self.t1_client_s) - (self.t3_server_s - self.t2_server_s)

    @property
    def midpoint_client_s(self) -> float:
        """The client time the offset belongs to: halfway between send and receive."""
        return (self.t1_client_s + self.t4_client_s) / 2


@dataclass(frozen=True)
class ClockEstimate:
    """offset(client_time) = offset_s + drift * (client_time - reference_client_s), offset being
    client minus server. drift is dimensionless (50e-6 = 50 ppm); 0 when not fitted."""

    reference_client_s: float  # client time of the newest exchange used
    offset_s: float  # client minus server at reference_client_s
    drift: float  # d(offset) / d(client time)
    drift_fitted: bool  # False: the kept exchanges spanned too little time, drift set to 0
    n_samples: int  # exchanges in the fit, after filtering
    span_s: float  # client time from the oldest to the newest exchange in the fit
    residual_spread_s: float  # RMS of the fit's residuals (0 with too few points to tell)
    min_round_trip_s: float  # fastest exchange of the window

    @property
    def drift_ppm(self) -> float:
        return self.drift * 1e6

    @property
    def uncertainty_s(self) -> float:
        """How far the estimate may be from the truth: half the fastest round trip (the hard
        bound on that exchange's asymmetry) plus the scatter of the kept exchanges about the
        line. Extrapolating far past reference_client_s adds drift error on top."""
        return self.min_round_trip_s / 2 + self.residual_spread_s

    def offset_at(self, client_time_s: float) -> float:
        return self.offset_s + self.drift * (client_time_s - self.reference_client_s)

    def to_server_s(self, client_time_s: float) -> float:
        return client_time_s - self.offset_at(client_time_s)

    def from_server_s(self, server_time_s: float) -> float:
        """Inverse of to_server_s: the client time c with c - offset_at(c) == server_time_s."""
        # Solved relative to the reference, so epoch-sized times keep their precision.
        server_at_reference_s = self.reference_client_s - self.offset_s
        return self.reference_client_s + (server_time_s - server_at_reference_s) / (
            1.0 - self.drift)


class ClockEstimator:
    """Offset and drift of one client's clock from its recent exchanges (the last window_s of
    client time), minimum-delay filtered. `add` each exchange, `estimate` when needed."""

    def __init__(self, *, window_s: float = WINDOW_S, bin_s: float = BIN_S,
                 kept_per_bin: int = KEPT_PER_BIN,
                 round_trip_margin_s: float = ROUND_TRIP_MARGIN_S,
                 min_samples: int = MIN_SAMPLES, min_drift_span_s: float = MIN_DRIFT_SPAN_S):
        if not 0 < bin_s <= window_s:
            raise ValueError(f"need 0 < bin_s <= window_s, got {bin_s} and {window_s}")
        if kept_per_bin < 1 or min_samples < 1:
            raise ValueError("kept_per_bin and min_samples must be >= 1")
        if round_trip_margin_s < 0 or min_drift_span_s < 0:
            raise ValueError("round_trip_margin_s and min_drift_span_s must be >= 0")
        self.window_s = window_s
        self.bin_s = bin_s
        self.kept_per_bin = kept_per_bin
        self.round_trip_margin_s = round_trip_margin_s
        self.min_samples = min_samples
        self.min_drift_span_s = min_drift_span_s
        self._samples: list[SyncSample] = []
        self._newest_s = -math.inf  # midpoint of the newest exchange added

    def __len__(self) -> int:
        """Exchanges in the window."""
        return len(self._samples)

    def add(self, sample: SyncSample) -> None:
        self._newest_s = max(self._newest_s, sample.midpoint_client_s)
        # A late arrival older than the window is dropped with the rest.
        self._samples = [s for s in [*self._samples, sample]
                         if s.midpoint_client_s >= self._newest_s - self.window_s]

    def estimate(self) -> ClockEstimate | None:
        """None until the window holds min_samples exchanges."""
        if len(self._samples) < self.min_samples:
            return None
        times_s = np.array([s.midpoint_client_s for s in self._samples])
        offsets_s = np.array([s.offset_s for s in self._samples])
        round_trips_s = np.array([s.round_trip_s for s in self._samples])
        min_round_trip_s = float(round_trips_s.min())
        kept = self._minimum_delay_filter(times_s, round_trips_s)
        times_s, offsets_s = times_s[kept], offsets_s[kept]
        weights = 1.0 / (round_trips_s[kept] - min_round_trip_s + ROUND_TRIP_EXCESS_FLOOR_S)
        reference_s = float(times_s.max())
        span_s = reference_s - float(times_s.min())
        fit_drift = span_s >= self.min_drift_span_s and len(kept) >= MIN_DRIFT_POINTS
        offset_s, drift = _weighted_line(times_s - reference_s, offsets_s, weights, fit_drift)
        residuals_s = offsets_s - (offset_s + drift * (times_s - reference_s))
        return ClockEstimate(
            reference_client_s=reference_s, offset_s=offset_s, drift=drift,
            drift_fitted=fit_drift, n_samples=len(kept), span_s=span_s,
            residual_spread_s=_rms(residuals_s, n_parameters=2 if fit_drift else 1),
            min_round_trip_s=min_round_trip_s)

    def _minimum_delay_filter(self, times_s: np.ndarray, round_trips_s: np.ndarray) -> np.ndarray:
        """Indices of the exchanges to fit: the fastest of each bin, if not much slower than the
        fastest of the window."""
        kept = _fastest_per_bin(times_s, round_trips_s, self.bin_s, self.kept_per_bin)
        return kept[round_trips_s[kept] <= round_trips_s.min() + self.round_trip_margin_s]


def exceeds_warning(estimate: ClockEstimate | None,
                    threshold_s: float = WARNING_THRESHOLD_S) -> bool:
    """Whether the client's timestamps, mapped to the server's clock with this estimate, may be
    off by more than threshold_s (default: the paper's 2 ms). No estimate yet: True, the client
    is not synchronised. The raw offset does not matter: the estimate corrects it."""
    return estimate is None or estimate.uncertainty_s > threshold_s


def _fastest_per_bin(times_s: np.ndarray, round_trips_s: np.ndarray, bin_s: float,
                     kept_per_bin: int) -> np.ndarray:
    """Indices, in increasing order, of the kept_per_bin exchanges with the lowest round trips
    in each bin_s of client time."""
    # Bins fixed on the clock (not counted back from the newest exchange): a new exchange then
    # changes only its own bin's choice, and the estimate does not reshuffle with every add.
    bins = np.floor(times_s / bin_s).astype(np.int64)
    # lexsort's last key is the primary one: by bin, then by round trip within a bin.
    order = np.lexsort((round_trips_s, bins))
    _, bin_starts, bin_counts = np.unique(bins[order], return_index=True, return_counts=True)
    rank_in_bin = np.arange(len(order)) - np.repeat(bin_starts, bin_counts)
    return np.sort(order[rank_in_bin < kept_per_bin])


def _weighted_line(x: np.ndarray, y: np.ndarray, weights: np.ndarray,
                   fit_slope: bool) -> tuple[float, float]:
    """(value at x = 0, slope) of the weighted least-squares line, weights per unit of residual;
    the weighted mean and slope 0 when not fit_slope."""
    if not fit_slope:
        return float(np.average(y, weights=weights**2)), 0.0
    design = np.column_stack([np.ones_like(x), x]) * weights[:, None]
    (intercept, slope), *_ = np.linalg.lstsq(design, y * weights, rcond=None)
    return float(intercept), float(slope)


def _rms(residuals: np.ndarray, n_parameters: int) -> float:
    """Root mean square with the fitted parameters' degrees of freedom taken off; 0 when no
    degrees of freedom are left."""
    degrees_of_freedom = len(residuals) - n_parameters
    if degrees_of_freedom <= 0:
        return 0.0
    return float(np.sqrt(np.sum(residuals**2) / degrees_of_freedom))
