"""Orchestration: start the nodes and run loops (`launching`, `run`, `inprocess`, `monitor`,
`demo`) and generate the parameter reference (`reference_tables`).

Layer 4 of the suite. May import: `auv_model`, `auv_ros`, the three node packages, rclpy.
Never `auv_bag` (it starts `auv_bag record` as a process by its entry point) or benchmarks."""
