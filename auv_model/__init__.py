"""ROS-free core of the diving-plane suite: vehicle profiles, the nonlinear model of thesis
eq. 3.1/3.2, its linearisation and analysis, gain design, integration, references, metrics,
parameter specifications and the stern-plane command check.

Layer 1 of the suite. May import: the standard library, numpy, scipy, PyYAML. Never rclpy,
`auv_ros`, the node packages, `auv_tools`, `auv_bag` or benchmarks. The ROS-free parts of the
node packages (laws/, observers/, runner, supervisor, plant, lockstep, parameters) belong to
this layer too and follow the same rule."""

from auv_model.model import DivingPlaneModel, Measurement, STATE_NAMES
from auv_model.profiles import ProfileError, VehicleProfile, load_profile

__all__ = ['DivingPlaneModel', 'Measurement', 'STATE_NAMES', 'ProfileError', 'VehicleProfile',
           'load_profile']
