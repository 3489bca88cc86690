"""Tests of the plant's statistics (headneck_plant.stats: tick rate and jitter, the
fixed-memory histogram, command latency); no rclpy."""

import math

import numpy as np
import pytest

from headneck_plant.stats import Histogram, LatencyStats, TickStats

pytestmark = pytest.mark.unit


def test_tick_stats():
    stats = TickStats(dt=0.005)
    t = 1_000_000_000
    periods_ms = [5.0] * 98 + [7.0, 3.5]
    stats.record(t)
    for p in periods_ms:
        t += int(p * 1e6)
        stats.record(t)
    out = stats.summary(t)
    assert out['tick_rate'] == pytest.approx(100 / 0.5005, rel=1e-12)  # 100 periods, 0.5005 s
    assert out['period_p50'] == pytest.approx(0.005, abs=1e-12)
    assert out['jitter_max'] == pytest.approx(0.002, abs=1e-12)
    assert out['jitter_p50'] == pytest.approx(0.0, abs=1e-12)
    assert out['jitter_p99'] > 0.0015
    assert out['max_jitter'] == pytest.approx(0.002, abs=1e-12)
    t += 5_000_000
    stats.record(t)
    out2 = stats.summary(t)                               # new window: only the last period
    assert out2['jitter_max'] == pytest.approx(0.0, abs=1e-12)
    assert out2['max_jitter'] == pytest.approx(0.002, abs=1e-12)


def test_tick_stats_count_caught_up_ticks_in_the_rate():
    # a 20 ms stall caught up in one callback (4 ticks): 200 Hz of ticks, one 15 ms jitter
    stats = TickStats(dt=0.005)
    t = 0
    stats.record(t)
    for ticks in [1] * 10 + [4] + [1] * 9:
        t += ticks * 5_000_000
        stats.record(t, ticks)
    run = stats.run_summary()
    assert run['ticks'] == 24.0                            # 1 + 10 + 4 + 9
    assert run['tick_rate'] == pytest.approx(200.0, rel=1e-12)
    assert run['jitter_max'] == pytest.approx(0.015, abs=1e-12)
    assert run['jitter_p50'] == pytest.approx(5e-6, abs=1e-12)    # the first bin's centre


def test_histogram_quantiles_match_numpy_to_the_bin():
    rng = np.random.default_rng(3)
    values = rng.exponential(1e-3, 20_000)
    h = Histogram(resolution=1e-5, limit=0.1)
    for v in values:
        h.add(float(v))
    p50, p99 = h.quantiles((0.5, 0.99))
    assert abs(p50 - np.median(values)) <= 1e-5
    assert abs(p99 - np.percentile(values, 99)) <= 1e-5
    assert h.max == values.max() and h.count == values.size
    # beyond the last bin: counted there, the percentile reads as the exact maximum
    h.add(0.5)
    assert h.quantiles((1.0,)) == [0.5] and h.max == 0.5
    assert all(math.isnan(q) for q in Histogram().quantiles((0.5, 0.99)))


def test_latency_stats_pair_states_and_commands():
    lat = LatencyStats(kept=3)
    assert math.isnan(lat.summary()['p50']) and lat.summary()['count'] == 0.0
    for k in range(5):
        lat.sent(k * 5_000_000, k * 5_000_000)
    # states 0 and 1 were forgotten (kept=3): their answers are ignored, as is an unknown one
    lat.answered(0, 1_000_000)
    lat.answered(7 * 5_000_000, 0)
    lat.answered(2 * 5_000_000, 2 * 5_000_000 + 1_500_000)
    lat.answered(4 * 5_000_000, 4 * 5_000_000 + 3_000_000)
    lat.answered(4 * 5_000_000, 4 * 5_000_000 + 9_000_000)   # second answer: not counted
    out = lat.summary()
    assert out['count'] == 2.0
    assert out['max'] == pytest.approx(0.003, abs=1e-12)
    assert out['p50'] == pytest.approx(0.001505, abs=1e-9)
