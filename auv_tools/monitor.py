"""An in-process subscriber that collects what the loop publishes, by stamp (for the demo, the
tests and the benchmarks)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import JointState

from auv_ros.messages import SUITE_QOS, input_events, odometry_to_state, stamp_to_ns


@dataclass
class Series:
    """Samples of one topic keyed by header stamp (ns); repeats of a stamp keep the first."""

    values: dict[int, tuple] = field(default_factory=dict)
    received: int = 0
    newest_ns: int = -1

    def add(self, stamp_ns: int, value: tuple) -> None:
        self.received += 1
        self.values.setdefault(stamp_ns, value)
        self.newest_ns = max(self.newest_ns, stamp_ns)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        stamps = sorted(self.values)
        return (np.array(stamps, dtype=np.int64),
                np.array([self.values[s] for s in stamps], dtype=float))


class LoopMonitor(Node):
    """Subscribes ground_truth, state_estimate, stern_plane (applied) and stern_plane_cmd."""

    def __init__(self, name: str = 'auv_loop_monitor', **kwargs) -> None:
        super().__init__(name, **kwargs)
        self.truth = Series()
        self.estimate = Series()
        self.fin = Series()
        self.command = Series()
        self._series: dict[str, Series] = {}          # resolved topic -> its series
        for message_type, topic, series, callback in (
                (Odometry, 'ground_truth', self.truth, self._odometry),
                (Odometry, 'state_estimate', self.estimate, self._odometry),
                (JointState, 'stern_plane', self.fin, self._joint),
                (JointState, 'stern_plane_cmd', self.command, self._joint)):
            subscription = self.create_subscription(message_type, topic, callback(series),
                                                    SUITE_QOS,
                                                    event_callbacks=input_events(self, topic))
            self._series[subscription.topic_name] = series

    @staticmethod
    def _odometry(series: Series):
        return lambda msg: series.add(stamp_to_ns(msg.header.stamp), odometry_to_state(msg))

    @staticmethod
    def _joint(series: Series):
        def callback(msg: JointState) -> None:
            value = tuple(msg.position) if len(msg.position) else (float('nan'),)
            series.add(stamp_to_ns(msg.header.stamp), value)
        return callback

    def newest_stamps(self) -> dict[str, int]:
        """The newest stamp received per topic (resolved name; -1: none), for the end of a
        run (auv_tools.run.LoopRun.wait_for_end)."""
        return {topic: series.newest_ns for topic, series in self._series.items()}

    def latest_truth_time(self) -> float:
        return max(self.truth.values) * 1e-9 if self.truth.values else -1.0

    def estimate_error(self) -> tuple[np.ndarray, np.ndarray]:
        """(stamps, x - x_hat) at the stamps both topics have."""
        common = sorted(set(self.truth.values) & set(self.estimate.values))
        error = np.array([np.subtract(self.truth.values[s], self.estimate.values[s])
                          for s in common]).reshape(-1, 4)
        return np.array(common, dtype=np.int64), error
