"""Every test process runs on a ROS domain of its own, localhost only, so concurrent test runs
on one machine never talk to each other (set before rclpy is initialised anywhere)."""

from __future__ import annotations

from auv_tools.launching import isolate_this_process

DOMAIN_ID = isolate_this_process()
