"""RateLoop on a scripted clock: fixed deadlines, overrun and skip accounting, jitter statistics."""
import pytest

from slave.loop import RateLoop


class FakeClock:
    """Monotonic clock that only moves when slept on or when work is simulated."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        self.now += 1e-7  # reading the clock costs a little time, so spin loops end
        return self.now

    def sleep(self, s: float) -> None:
        self.now += s


def test_ticks_on_absolute_deadlines_without_drift():
    clk = FakeClock()
    starts = []

    def tick(now):
        starts.append(now)
        clk.now += 0.0005  # 0.5 ms of work
    loop = RateLoop(500.0, tick, clock=clk, sleep=clk.sleep)
    st = loop.run(max_ticks=1000)
    assert st.ticks == 1000 and st.overruns == 0 and st.skipped == 0
    # the k-th tick starts at t0 + k/500 (to within the clock-read granularity)
    for k, s in enumerate(starts):
        assert s - starts[0] == pytest.approx(k * 0.002, abs=5e-6)
    assert st.period_mean == pytest.approx(0.002, rel=1e-3)
    assert st.jitter_p99_us < 5.0


def test_overruns_are_counted_and_missed_deadlines_skipped():
    clk = FakeClock()
    n = {"k": 0}

    def tick(now):
        n["k"] += 1
        clk.now += 0.0071 if n["k"] % 10 == 0 else 0.0002  # every 10th tick takes 7.1 ms
    loop = RateLoop(500.0, tick, clock=clk, sleep=clk.sleep)
    st = loop.run(max_ticks=200)
    assert st.overruns == 20
    # 7.1 ms runs past three deadlines: the two oldest are dropped, the latest runs late at once
    assert st.skipped == 20 * 2
    assert st.overrun_share == pytest.approx(0.1)
    assert st.jitter_max_us > 1000.0
    d = st.to_dict()
    assert set(d) >= {"jitter_p99_us", "overrun_share", "ticks"}


def test_duration_and_stop():
    clk = FakeClock()
    loop = RateLoop(100.0, lambda now: None, clock=clk, sleep=clk.sleep)
    st = loop.run(duration=1.0)
    assert st.ticks == 100
    calls = []

    def tick(now):
        calls.append(now)
        if len(calls) == 5:
            loop2.stop()
    loop2 = RateLoop(100.0, tick, clock=clk, sleep=clk.sleep)
    assert loop2.run().ticks == 5


def test_rejects_bad_rate():
    with pytest.raises(ValueError, match="rate_hz"):
        RateLoop(0.0, lambda now: None)
