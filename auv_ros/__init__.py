"""Low-level ROS 2 helpers shared by the nodes: message conversions and QoS (`messages`),
parameters declared from ParamSpecs (`ros_params`), the main wrapper (`ros_main`).

Layer 2 of the suite. May import: rclpy, the common_interfaces messages, `auv_model`.
Never the nodes, `auv_tools`, `auv_bag` or benchmarks."""
