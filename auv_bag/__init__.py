"""Recording and inspecting rosbag2-compatible MCAP bags of the suite's topics."""

__version__ = '0.1.0'
