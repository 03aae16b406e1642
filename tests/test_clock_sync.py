"""capture.clock_sync against simulated exchanges with a known truth.

The server's clock is true time t. The client's clock reads c(t) = t + offset + drift * (t - t0),
so the true offset at client time c is c - t(c). Each exchange leaves the client at a true instant,
takes a base one-way delay of 50-300 us each way (independent), the server holds it 20-100 us,
and some exchanges are queued in one direction only, by up to 20 ms: the asymmetric error that
minimum-delay filtering must remove.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from capture.clock_sync import (
    MIN_SAMPLES,
    WARNING_THRESHOLD_S,
    ClockEstimate,
    ClockEstimator,
    SyncSample,
    exceeds_warning,
)

OFFSET_TOLERANCE_S = 0.05e-3
DRIFT_TOLERANCE_PPM = 5.0
BASE_DELAY_RANGE_S = (50e-6, 300e-6)
SERVER_HOLD_RANGE_S = (20e-6, 100e-6)
EXCHANGE_PERIOD_RANGE_S = (0.05, 0.2)
MAX_SPIKE_S = 20e-3


@dataclass(frozen=True)
class SimulatedClient:
    """The client's clock against true (server) time:
    c(t) = t + offset_s + drift * (t - drift_origin_true_s)."""

    offset_s: float
    drift_ppm: float
    drift_origin_true_s: float = 0.0

    @property
    def drift(self) -> float:
        return self.drift_ppm * 1e-6

    def client_time_s(self, true_s: float) -> float:
        return true_s + self.offset_s + self.drift * (true_s - self.drift_origin_true_s)

    def true_offset_s(self, client_time_s: float) -> float:
        """Client minus server at a client time: c - t(c), written so that epoch-sized times
        cancel before rounding."""
        since_origin_s = client_time_s - self.drift_origin_true_s
        return (self.offset_s + self.drift * since_origin_s) / (1.0 + self.drift)

    def true_offset_slope(self) -> float:
        """d(offset) / d(client time): drift / (1 + drift)."""
        return self.drift / (1.0 + self.drift)


def exchange(client: SimulatedClient, send_true_s: float, delay_out_s: float,
             delay_back_s: float, hold_s: float) -> SyncSample:
    received_true_s = send_true_s + delay_out_s
    replied_true_s = received_true_s + hold_s
    return SyncSample(client.client_time_s(send_true_s), received_true_s, replied_true_s,
                      client.client_time_s(replied_true_s + delay_back_s))


def simulate(client: SimulatedClient, rng: np.random.Generator, duration_s: float,
             spike_share: float = 0.3, spike_direction: str = "either",
             start_true_s: float = 0.0) -> list[SyncSample]:
    """Exchanges every 50-200 ms for duration_s; a share spike_share of them queued by up to
    20 ms, outbound, back, or either (chosen per exchange)."""
    samples = []
    t_s = start_true_s
    while t_s < start_true_s + duration_s:
        delay_out_s, delay_back_s = rng.uniform(*BASE_DELAY_RANGE_S, size=2)
        if rng.random() < spike_share:
            spike_s = rng.uniform(0.0, MAX_SPIKE_S)
            outbound = rng.random() < 0.5 if spike_direction == "either" else (
                spike_direction == "out")
            if outbound:
                delay_out_s += spike_s
            else:
                delay_back_s += spike_s
        samples.append(exchange(client, t_s, delay_out_s, delay_back_s,
                                rng.uniform(*SERVER_HOLD_RANGE_S)))
        t_s += rng.uniform(*EXCHANGE_PERIOD_RANGE_S)
    return samples


def random_client(rng: np.random.Generator) -> SimulatedClient:
    return SimulatedClient(offset_s=rng.uniform(-1.0, 1.0), drift_ppm=rng.uniform(-100, 100))


def estimate_of(samples: list[SyncSample], **options) -> ClockEstimate | None:
    estimator = ClockEstimator(**options)
    for sample in samples:
        estimator.add(sample)
    return estimator.estimate()


def last_client_time_s(samples: list[SyncSample]) -> float:
    return samples[-1].t4_client_s


# --- one exchange ---------------------------------------------------------------------------


def test_offset_sign_is_client_minus_server():
    ahead = SimulatedClient(offset_s=1.0, drift_ppm=0.0)
    sample = exchange(ahead, 10.0, delay_out_s=1e-4, delay_back_s=1e-4, hold_s=5e-5)
    assert sample.offset_s == pytest.approx(1.0, abs=1e-12)
    assert sample.round_trip_s == pytest.approx(2e-4, abs=1e-12)
    assert sample.midpoint_client_s == pytest.approx(11.0 + 1.25e-4, abs=1e-12)


def test_one_way_queueing_shifts_the_offset_by_half_the_spike():
    client = SimulatedClient(offset_s=-0.3, drift_ppm=0.0)
    queued_out = exchange(client, 0.0, delay_out_s=20e-3 + 1e-4, delay_back_s=1e-4, hold_s=0)
    queued_back = exchange(client, 0.0, delay_out_s=1e-4, delay_back_s=20e-3 + 1e-4, hold_s=0)
    assert queued_out.offset_s == pytest.approx(-0.3 - 10e-3, abs=1e-12)
    assert queued_back.offset_s == pytest.approx(-0.3 + 10e-3, abs=1e-12)


@pytest.mark.parametrize("stamps", [(0.0, 5.0, 5.1, -1e-3), (0.0, 5.1, 5.0, 1e-3),
                                    (0.0, float("nan"), 5.0, 1e-3)])
def test_impossible_stamps_are_refused(stamps):
    with pytest.raises(ValueError):
        SyncSample(*stamps)


# --- offset and drift through the queueing ----------------------------------------------------


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("spike_direction", ["either", "out", "back"])
def test_offset_and_drift_are_recovered(seed, spike_direction):
    rng = np.random.default_rng(seed)
    client = random_client(rng)
    samples = simulate(client, rng, duration_s=rng.uniform(30.0, 60.0),
                       spike_direction=spike_direction)
    estimate = estimate_of(samples)
    now_s = last_client_time_s(samples)
    assert estimate.offset_at(now_s) == pytest.approx(client.true_offset_s(now_s),
                                                      abs=OFFSET_TOLERANCE_S)
    assert estimate.drift_fitted
    assert estimate.drift_ppm == pytest.approx(client.true_offset_slope() * 1e6,
                                               abs=DRIFT_TOLERANCE_PPM)
    assert not exceeds_warning(estimate)


@pytest.mark.parametrize("seed", range(8))
def test_offset_is_tracked_from_ten_seconds_on(seed):
    """Estimated after every exchange, checked at the newest one at a few instants: 10 s in,
    the window filling, and once it slides."""
    rng = np.random.default_rng(100 + seed)
    client = SimulatedClient(offset_s=rng.choice([-1.0, 1.0]), drift_ppm=rng.choice([-100, 100]))
    estimator = ClockEstimator(window_s=20.0)
    checks_s = iter([10.0, 15.0, 20.0, 30.0, 45.0])
    next_check_s = next(checks_s)
    samples = simulate(client, rng, duration_s=46.0)
    for sample in samples:
        estimator.add(sample)
        if sample.t4_client_s - samples[0].t1_client_s >= next_check_s:
            now_s = sample.t4_client_s
            assert estimator.estimate().offset_at(now_s) == pytest.approx(
                client.true_offset_s(now_s), abs=OFFSET_TOLERANCE_S), next_check_s
            next_check_s = next(checks_s, np.inf)
    assert next_check_s == np.inf


def test_offset_holds_across_the_window_not_only_at_its_end():
    rng = np.random.default_rng(7)
    client = SimulatedClient(offset_s=0.8, drift_ppm=-90.0)
    samples = simulate(client, rng, duration_s=40.0)
    estimate = estimate_of(samples)
    start_s = estimate.reference_client_s - estimate.span_s
    for client_time_s in np.linspace(start_s, estimate.reference_client_s, 5):
        assert estimate.offset_at(client_time_s) == pytest.approx(
            client.true_offset_s(client_time_s), abs=OFFSET_TOLERANCE_S)


def test_epoch_sized_clock_readings_keep_their_precision():
    """Unix-epoch stamps (1.7e9 s) leave float64 a resolution of 0.2 us: still enough."""
    rng = np.random.default_rng(11)
    start_true_s = 1.7e9
    client = SimulatedClient(offset_s=-0.6, drift_ppm=75.0, drift_origin_true_s=start_true_s)
    samples = simulate(client, rng, duration_s=30.0, start_true_s=start_true_s)
    estimate = estimate_of(samples)
    now_s = last_client_time_s(samples)
    assert estimate.offset_at(now_s) == pytest.approx(client.true_offset_s(now_s),
                                                      abs=OFFSET_TOLERANCE_S)
    assert estimate.drift_ppm == pytest.approx(client.true_offset_slope() * 1e6,
                                               abs=DRIFT_TOLERANCE_PPM)


# --- what the filter removes ----------------------------------------------------------------


@pytest.mark.parametrize("gap_s", [0.05, 1.5])
def test_a_queued_exchange_alone_is_off_by_milliseconds_and_the_filter_drops_it(gap_s):
    """18 ms of queueing on the way back, just after the last exchange or 1.5 s later (a bin of
    its own). The window covers everything, so that nothing else changes between the two
    estimates."""
    rng = np.random.default_rng(3)
    client = SimulatedClient(offset_s=0.25, drift_ppm=40.0)
    clean = simulate(client, rng, duration_s=30.0, spike_share=0.0)
    last_send_true_s = clean[-1].t2_server_s - 300e-6
    queued = exchange(client, last_send_true_s + gap_s, delay_out_s=1e-4, delay_back_s=18e-3,
                      hold_s=5e-5)
    assert abs(queued.offset_s - client.true_offset_s(queued.midpoint_client_s)) > 5e-3
    without = estimate_of(clean, window_s=60.0)
    with_queued = estimate_of([*clean, queued], window_s=60.0)
    assert with_queued == without
    now_s = queued.t4_client_s
    assert with_queued.offset_at(now_s) == pytest.approx(client.true_offset_s(now_s),
                                                         abs=OFFSET_TOLERANCE_S)


def test_a_congested_stretch_is_dropped_whole():
    """Every exchange of 3 s queued outbound by 2-20 ms: no exchange of those bins is good, and
    the round-trip margin rejects them all."""
    rng = np.random.default_rng(5)
    client = SimulatedClient(offset_s=-0.9, drift_ppm=-60.0)
    samples = simulate(client, rng, duration_s=30.0, spike_share=0.1)
    congested = [exchange(client, 30.0 + 0.1 * k, delay_out_s=rng.uniform(2e-3, 20e-3),
                          delay_back_s=1e-4, hold_s=5e-5) for k in range(30)]
    estimate = estimate_of([*samples, *congested])
    now_s = last_client_time_s(congested)
    assert estimate.offset_at(now_s) == pytest.approx(client.true_offset_s(now_s),
                                                      abs=OFFSET_TOLERANCE_S)


def test_without_the_filter_one_sided_queueing_biases_the_fit():
    """The same exchanges fitted plainly (every one, equal weights) are off by far more than
    the tolerance: the filtering is what makes the 0.05 ms."""
    rng = np.random.default_rng(2)
    client = SimulatedClient(offset_s=0.4, drift_ppm=30.0)
    samples = simulate(client, rng, duration_s=30.0, spike_direction="out")
    times_s = np.array([s.midpoint_client_s for s in samples])
    offsets_s = np.array([s.offset_s for s in samples])
    _, intercept = np.polyfit(times_s - times_s[-1], offsets_s, 1)
    now_s = times_s[-1]
    assert abs(intercept - client.true_offset_s(now_s)) > 0.5e-3
    assert estimate_of(samples).offset_at(now_s) == pytest.approx(
        client.true_offset_s(now_s), abs=OFFSET_TOLERANCE_S)


# --- start-up, window, fallback --------------------------------------------------------------


def test_too_few_exchanges_give_no_estimate():
    rng = np.random.default_rng(0)
    samples = simulate(SimulatedClient(0.1, 20.0), rng, duration_s=5.0)
    estimator = ClockEstimator()
    assert estimator.estimate() is None
    for sample in samples[:MIN_SAMPLES - 1]:
        estimator.add(sample)
    assert estimator.estimate() is None
    assert exceeds_warning(estimator.estimate())
    estimator.add(samples[MIN_SAMPLES - 1])
    assert estimator.estimate() is not None


def test_a_short_span_falls_back_to_the_offset_alone():
    rng = np.random.default_rng(4)
    client = SimulatedClient(offset_s=0.5, drift_ppm=100.0)
    samples = simulate(client, rng, duration_s=1.5)
    estimate = estimate_of(samples)
    assert not estimate.drift_fitted and estimate.drift == 0.0
    # 100 ppm over the 1.5 s is 0.15 ms of movement: the mean offset is within about half.
    now_s = last_client_time_s(samples)
    assert estimate.offset_at(now_s) == pytest.approx(client.true_offset_s(now_s), abs=0.1e-3)


def test_the_window_forgets_old_exchanges():
    """40 s of exchanges through a 10-s window: the same estimate as the last 10 s alone."""
    rng = np.random.default_rng(6)
    client = SimulatedClient(offset_s=0.0, drift_ppm=50.0)
    samples = simulate(client, rng, duration_s=40.0)
    newest_s = samples[-1].midpoint_client_s
    recent = [s for s in samples if s.midpoint_client_s >= newest_s - 10.0]
    estimator = ClockEstimator(window_s=10.0)
    for sample in samples:
        estimator.add(sample)
    assert len(estimator) == len(recent) < len(samples)
    assert estimator.estimate() == estimate_of(recent, window_s=10.0)
    assert estimator.estimate().span_s <= 10.0


def test_estimator_options_are_checked():
    with pytest.raises(ValueError):
        ClockEstimator(window_s=1.0, bin_s=2.0)
    with pytest.raises(ValueError):
        ClockEstimator(min_samples=0)
    with pytest.raises(ValueError):
        ClockEstimator(kept_per_bin=0)


# --- conversions and the warning ------------------------------------------------------------


@pytest.mark.parametrize("drift", [-100e-6, 0.0, 100e-6])
def test_conversions_invert_each_other(drift):
    estimate = ClockEstimate(reference_client_s=1.7e9 + 12.0, offset_s=-0.73, drift=drift,
                             drift_fitted=True, n_samples=30, span_s=29.0,
                             residual_spread_s=1e-5, min_round_trip_s=2e-4)
    for server_s in [1.7e9, 1.7e9 + 12.0, 1.7e9 + 3600.0]:
        assert estimate.to_server_s(estimate.from_server_s(server_s)) == pytest.approx(
            server_s, abs=1e-6)
    client_s = 1.7e9 + 20.0
    assert estimate.from_server_s(estimate.to_server_s(client_s)) == pytest.approx(
        client_s, abs=1e-6)
    # server = client - offset
    assert estimate.to_server_s(estimate.reference_client_s) == pytest.approx(
        estimate.reference_client_s + 0.73, abs=1e-6)


def test_the_warning_is_about_the_uncertainty_not_the_offset():
    rng = np.random.default_rng(9)
    far_off = SimulatedClient(offset_s=1.0, drift_ppm=-100.0)
    assert not exceeds_warning(estimate_of(simulate(far_off, rng, duration_s=20.0)))
    # A link whose fastest round trip is 5 ms cannot bound the asymmetry below 2.5 ms.
    slow_link = [exchange(far_off, 0.1 * k, delay_out_s=2.5e-3, delay_back_s=2.5e-3,
                          hold_s=5e-5) for k in range(50)]
    slow_estimate = estimate_of(slow_link)
    assert slow_estimate.uncertainty_s > WARNING_THRESHOLD_S
    assert exceeds_warning(slow_estimate)
    assert not exceeds_warning(slow_estimate, threshold_s=5e-3)
