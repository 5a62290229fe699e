"""ROS-free core of the diving-plane suite: vehicle profiles, the nonlinear model of thesis
eq. 3.1/3.2, its linearisation and analysis, gain design, integration and metrics."""

from auv_model.model import DivingPlaneModel, Measurement, STATE_NAMES
from auv_model.profiles import ProfileError, VehicleProfile, load_profile

__all__ = ['DivingPlaneModel', 'Measurement', 'STATE_NAMES', 'ProfileError', 'VehicleProfile',
           'load_profile']
