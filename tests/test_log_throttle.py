"""KeyedThrottle (auv_ros/log_throttle.py), the one per-key log throttle of the nodes and the
callback guard: ROS-free, the clock injected (no sleeps)."""

from __future__ import annotations

from auv_ros.log_throttle import KeyedThrottle


class FakeClock:
    """A monotonic clock the test moves by hand."""

    def __init__(self, start: float = 100.0) -> None:
        self.now = start

    def __call__(self) -> float:
        return self.now


def test_a_key_logs_once_per_interval_and_again_after_it() -> None:
    clock = FakeClock()
    throttle = KeyedThrottle(2.0, clock)
    assert throttle.due('depth_not_finite')          # the first time: at once
    granted = []
    for _ in range(19):                              # 0.1 .. 1.9 s later
        clock.now += 0.1
        granted.append(throttle.due('depth_not_finite'))
    assert not any(granted)
    assert throttle.suppressed('depth_not_finite') == 19
    clock.now = 100.0 + 2.0 - 1e-9                   # just inside the interval
    assert not throttle.due('depth_not_finite')
    assert throttle.suppressed('depth_not_finite') == 20
    clock.now = 102.0                                # exactly the interval: due again
    assert throttle.due('depth_not_finite')
    assert throttle.suppressed('depth_not_finite') == 0
    clock.now = 103.9                                # the interval runs from the last grant
    assert not throttle.due('depth_not_finite')
    clock.now = 104.0
    assert throttle.due('depth_not_finite')


def test_two_keys_never_hide_each_other() -> None:
    clock = FakeClock()
    throttle = KeyedThrottle(2.0, clock)
    assert throttle.due('stamp_in_future')
    clock.now += 0.5
    assert throttle.due('imu_not_finite')            # another kind within the interval
    assert throttle.due(('rejected', 'stamp_in_future'))   # any hashable key is its own
    assert not throttle.due('stamp_in_future')
    assert not throttle.due('imu_not_finite')
    assert (throttle.suppressed('stamp_in_future'), throttle.suppressed('imu_not_finite'),
            throttle.suppressed('never_seen')) == (1, 1, 0)
    clock.now = 102.0                                # 2 s after the first key, 1.5 after
    assert throttle.due('stamp_in_future')           # the second
    assert not throttle.due('imu_not_finite')
    clock.now = 102.5
    assert throttle.due('imu_not_finite')


def test_an_interval_of_its_own_per_call() -> None:
    clock = FakeClock()
    throttle = KeyedThrottle(2.0, clock)
    assert throttle.due('waiting', 5.0)
    clock.now += 3.0
    assert not throttle.due('waiting', 5.0)          # beyond the default, within its own
    assert throttle.due('other')
    clock.now += 2.0
    assert throttle.due('waiting', 5.0)


def test_the_default_clock_throttles_and_a_zero_interval_never_does() -> None:
    throttle = KeyedThrottle(0.0)
    assert all(throttle.due('k') for _ in range(5))
    assert throttle.suppressed('k') == 0
    hourly = KeyedThrottle(3600.0)
    assert hourly.due('k') and not hourly.due('k')
