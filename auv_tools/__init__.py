"""ROS-side helpers shared by the three nodes (parameters, messages, the main wrapper) and the
tools that start them (demo, process launching, ROS domain isolation)."""
