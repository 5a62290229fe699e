# auv_sim: the plant
# Every parameter of auv_sim at its default; start with
#   --ros-args --params-file config/auv_sim.yaml
# Ranges and read-only flags are in the README and in `ros2 param describe`.
auv_sim:
  ros__parameters:
    # vehicle profile name in config/vehicles (remus_thesis, remus_min_phase) or a YAML path
    #   [read-only]
    vehicle_profile: remus_thesis
    # initial [depth m, pitch rad, heave velocity m/s, pitch rate rad/s] [read-only]
    initial_state: [1.0, 0.0, 0.0, 0.0]
    # sample rate of every published topic (Hz) [read-only]
    sensor_rate: 100.0
    # largest RK4 step (s); each sensor period is split into equal steps [read-only]
    integration_step: 0.001
    # stern-plane saturation |d| <= limit (rad); 0 = none as in the thesis; Prestero: 0.2374
    #   (13.6 deg)
    stern_plane_limit: 0.0
    # first-order fin lag (s); 0 = none
    fin_time_constant: 0.0
    # amplitude (rad) of a uniform random input added to the command, redrawn each sensor
    #   period (thesis 4.5.2 uses 0.1)
    input_uncertainty: 0.0
    # depth sensor noise standard deviation (m)
    depth_noise_std: 0.0
    # pitch noise standard deviation (rad)
    pitch_noise_std: 0.0
    # pitch-rate noise standard deviation (rad/s)
    pitch_rate_noise_std: 0.0
    # seed of the noise and input-uncertainty generators [read-only]
    seed: 0
    # publish /clock and advance only when the command for the current sample arrived (run the
    #   other nodes with use_sim_time:=true) [read-only]
    lockstep: false
    # wall time (s) to wait for a command in lockstep before holding the last one and counting
    #   a miss
    lockstep_timeout: 1.0
    # lockstep: stay at t = 0 until ground_truth has at least this many subscribers (so a
    #   recorder or monitor sees the whole run) [read-only]
    lockstep_min_subscribers: 0
    # vehicle time (s) at which the simulation stops advancing; 0 = never [read-only]
    end_time: 0.0
