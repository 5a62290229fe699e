"""Recording, replaying, re-estimating and analysing rosbag2-compatible MCAP bags of the suite's
topics, and the campaigns that run a matrix of loops and report on them (the `auv_bag` CLI).

Layer 5 of the suite. May import: `auv_model`, `auv_ros`, the ROS-free cores of the node
packages (the observer runner for `reestimate`), `auv_tools` (launching and running loops for
`campaign`), rclpy, mcap. Never benchmarks."""

__version__ = '0.1.0'
