# auv_controller: the control law
# Every parameter of auv_controller at its default; start with
#   --ros-args --params-file config/auv_controller.yaml
# Ranges and read-only flags are in the README and in `ros2 param describe`.
auv_controller:
  ros__parameters:
    # control law: one of ['lqr', 'neutral', 'pole_placement']
    controller: lqr
    # nominal vehicle model the gains are designed on (name or YAML path) [read-only]
    vehicle_profile: remus_thesis
    # input: answer each new state estimate at once (lowest latency; always so with
    #   use_sim_time); timer: compute from the latest estimate at control_rate [read-only]
    trigger: input
    # command rate (Hz) with trigger timer; the period staleness is counted in [read-only]
    control_rate: 100.0
    # go neutral when the state estimate is older than this many control periods
    stale_periods: 5
    # commanded depth (m, positive down) until a depth_setpoint message arrives
    depth_setpoint: 0.0
    pole_placement:
      # closed-loop poles of A - B F (1/s): 4 real numbers < 0 (thesis 3.14)
      poles: [-1.0, -2.0, -3.0, -4.0]
    lqr:
      # diagonal of the state weight Q (thesis 3.28): 4 numbers >= 0
      q_diagonal: [1.0, 1.0, 1.0, 1.0]
      # input weight R > 0 (thesis 3.28)
      r: 1.0
