"""The observer node's parameters: validation through the parameter service, run-time
switching, and re-initialisation of the new observer from the latest measurement."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from auv_tools.monitor import LoopMonitor
from auv_tools.inprocess import controller_node, lockstep_sim, loop, observer_node

pytestmark = pytest.mark.ros


def test_observer_parameters_are_validated_and_switching_reinitialises():
    with loop() as harness:
        monitor = harness.add(LoopMonitor)
        lockstep_sim(harness, 6.0)
        observer = observer_node(harness, initialize_from_measurement=False,
                                 **{'luenberger.poles': [-0.5, -0.6, -0.7, -0.8]})
        controller_node(harness)
        client = AsyncParameterClient(monitor, 'auv_observer')
        assert client.wait_for_services(timeout_sec=10.0)

        def set_many(**values):
            future = client.set_parameters_atomically(
                [Parameter(k.replace('__', '.'), value=v) for k, v in values.items()])
            harness.spin_until(future.done)
            return future.result().result

        gain = observer.runner.observer.gain.copy()
        result = set_many(luenberger__poles=[0.5, -2.5, -3.5, -4.5])
        assert not result.successful and 'left half plane' in result.reason
        result = set_many(observer='kalman')
        assert not result.successful and 'luenberger' in result.reason and 'none' in result.reason
        # The thesis's full-order HGO coefficients (4.97) are not Hurwitz: refused with roots.
        result = set_many(hgo_full__coefficients=[1, 2, 3, 4])
        assert not result.successful and '0.5085' in result.reason, result.reason
        result = set_many(observer='hgo_full', hgo_full__eps=0.0)
        assert not result.successful and 'hgo_full.eps' in result.reason, result.reason
        np.testing.assert_array_equal(observer.runner.observer.gain, gain)
        assert observer.observer_name == 'luenberger'

        harness.spin_until(lambda: monitor.latest_truth_time() >= 0.2)
        assert set_many(luenberger__poles=[-3, -4, -5, -6]).successful   # integers accepted
        last_old = observer.runner.last_stamp_ns       # newest sample of the old observer
        assert not np.allclose(observer.runner.observer.gain, gain)
        harness.spin_until(lambda: monitor.latest_truth_time() >= 6.0)
    stamps, estimates = monitor.estimate.arrays()
    truth = np.array([monitor.truth.values[s] for s in stamps])
    error = np.abs(estimates[:, 0] - truth[:, 0])
    before, after = stamps <= last_old, stamps > last_old
    # Started at x_hat = 0 with a 1 m depth error and slow poles, the old observer was still far
    # off (measured: 0.80 m at the switch, 2.6e-5 m one sample after); the
    # rebuilt one restarted from the newest depth measurement.
    assert error[before][-1] > 0.2
    assert error[after][0] < 1e-3
