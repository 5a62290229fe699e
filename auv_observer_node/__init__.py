"""auv_observer: state estimation from depth (and imu) measurements and the commands."""
