"""The bridges' grid stamps (twip_drivers.cores.stamps): never ahead of the clock, whatever the
MCU's crystal or the transport jitter does."""
import pytest

from twip_drivers.cores.stamps import WRAP_US, ClockStamper, grid_ns, mcu_time_stamp

T = 25_000_000


def _run(arrivals, ticks_every=2_000_000):
    """Feed arrival times (ns) and the bridge's period ticks (its 2 ms grid poll); returns the
    [(publish time, stamp)] and the stamper."""
    st = ClockStamper(T)
    out, events = [], sorted([(t, "frame") for t in arrivals]
                             + [(t, "tick") for t in range(0, arrivals[-1] + T, ticks_every)])
    for t, what in events:
        got = st.arrive(t, t) if what == "frame" else st.tick(t)
        out += [(t, stamp, r) for stamp, r in got]
    return out, st


def test_grid_stamp_is_the_period_containing_now():
    assert grid_ns(0, T) == 0 and grid_ns(T - 1, T) == 0 and grid_ns(T, T) == T
    assert grid_ns(3 * T + 5, T) == 3 * T


def test_a_fast_mcu_crystal_never_stamps_ahead_of_the_clock():
    """1 % fast (an exaggerated crystal error): 1010 frames in 1000 periods. The old rule
    (max(grid, last + T)) led the clock by 10 periods at the end; now every stamp is the period
    it is published in, a reading at most one period old, and the surplus is merged."""
    arrivals = [int(3_000_000 + n * T / 1.01) for n in range(1010)]
    out, st = _run(arrivals)
    assert all(grid_ns(t, T) == stamp for t, stamp, _ in out)  # never ahead
    assert all(0 <= t - r < T for t, _, r in out)  # the reading is less than a period old
    stamps = [s for _, s, _ in out]
    assert stamps == sorted(set(stamps))  # one reading per stamp, increasing
    assert len(stamps) >= 995  # every period has its reading (a few at the start and the end)
    assert st.counts["stamp_merged"] == pytest.approx(10, abs=2)
    assert len(stamps) + st.counts["stamp_merged"] == 1010  # each frame published or merged


def test_jitter_at_a_period_boundary_holds_the_early_frame_for_its_period():
    """Frames due at the boundaries k * T arrive +-0.3 ms around them: each period still gets
    exactly one reading, the early one published when its period begins."""
    jit = [300_000, -300_000, 200_000, -100_000, 250_000, -300_000]
    arrivals = [(k + 1) * T + j for k, j in enumerate(jit)]
    out, st = _run(arrivals, ticks_every=T // 25)
    stamps = [s for _, s, _ in out]
    assert stamps == [T, 2 * T, 3 * T, 4 * T, 5 * T, 6 * T]
    assert all(grid_ns(t, T) == s for t, s, _ in out)
    held = [r for t, s, r in out if t != r]
    assert held == [a for a, j in zip(arrivals, jit) if j < 0]  # the early ones waited
    assert all(t - r <= T // 25 + 300_000 for t, _, r in out)  # ... one poll tick at most
    assert st.counts == {"stamp_held": 3, "stamp_merged": 0}


def test_a_second_extra_frame_replaces_the_held_one():
    st = ClockStamper(T)
    assert st.arrive(T + 1, "a") == [(T, "a")]
    assert st.arrive(T + 2, "b") == [] and st.arrive(T + 3, "c") == []
    assert st.counts == {"stamp_held": 1, "stamp_merged": 1}
    assert st.tick(2 * T - 1) == []
    assert st.arrive(2 * T + 5, "d") == [(2 * T, "c")]  # c for its period, d waits for the next
    assert st.tick(3 * T) == [(3 * T, "d")] and st.tick(4 * T) == []
    with pytest.raises(ValueError):
        ClockStamper(0)


def test_mcu_time_is_unwrapped_near_the_clock_and_rounded_to_the_grid():
    assert mcu_time_stamp(75_000, 75_000_000, T) == 3 * T
    assert mcu_time_stamp(87_499, 90_000_000, T) == 3 * T
    # the uint32 microseconds wrapped (after 71.6 min): the value nearest the node's clock
    now = 171_800 * T  # 4_295_000_000 us, 32_704 us past the wrap
    assert mcu_time_stamp(32_704, now, T) == now
    assert mcu_time_stamp(7_704, now, T) == now - T
    assert mcu_time_stamp(WRAP_US - 17_296, now, T) == now - 2 * T  # sent just before the wrap
