# auv_observer: the state estimator
# Every parameter of auv_observer at its default; start with
#   --ros-args --params-file config/auv_observer.yaml
# Ranges and read-only flags are in the README and in `ros2 param describe`.
auv_observer:
  ros__parameters:
    # state observer: one of ['luenberger', 'none'] (none publishes nothing; remap the
    #   controller to ground_truth)
    observer: luenberger
    # nominal vehicle model the observer uses (name or YAML path) [read-only]
    vehicle_profile: remus_thesis
    # input: estimate each sample as it arrives (the sensor rate; lowest latency; always so
    #   with use_sim_time); timer: publish the latest estimate at publish_rate [read-only]
    trigger: input
    # estimate rate (Hz) with trigger timer; also the rate the discretisation is checked at
    #   [read-only]
    publish_rate: 100.0
    # start from the first depth measurement (other states 0); false: initial_estimate
    initialize_from_measurement: true
    # initial [depth, pitch, heave velocity, pitch rate] when not initialised from the
    #   measurement
    initial_estimate: [0.0, 0.0, 0.0, 0.0]
    luenberger:
      # observer poles, eig(A - L C) (1/s): 4 real numbers < 0 (thesis 3.6.1)
      poles: [-1.5, -2.5, -3.5, -4.5]
