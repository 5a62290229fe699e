"""auv_sim: the nonlinear diving-plane plant as a ROS 2 node (core in `plant`, ROS in `node`)."""
