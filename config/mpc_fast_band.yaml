# mpc's fast band: its recoverable band at 0.25 of the region instead of 0.4, tightened by 2
# standard deviations of the estimate's error along the unstable mode (the covariance the
# observer publishes with each estimate). For a vehicle whose model is known well: it settles
# the 10 m steps within 0.91-1.13 x T* (`mpc fast band` + luenberger in
# docs/vehicle_results.md) but loses more vehicles under coefficient error than the default
# band, and with kalman it is not faster (its covariance tightens the band): docs/mpc.md, "The
# band and the estimate's error" and "The band and the model's error". After the defaults, and
# before any -p (a params file read after the first -p wins over every -p: README, "Running the
# nodes by hand"):
#   auv_controller_node --ros-args --params-file config/mpc_fast_band.yaml -p controller:=mpc
#   auv_loop --controller mpc --observer luenberger --params-file config/mpc_fast_band.yaml
# config/campaigns/vehicle.yaml's `mpc fast band` runs these values
# (tests/test_config_files.py checks they are the same).
/**/auv_controller:
  ros__parameters:
    mpc:
      recoverable_margin: 0.25
      recoverable_sigmas: 2.0
