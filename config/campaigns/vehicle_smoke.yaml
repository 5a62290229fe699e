# A few runs of the vehicle campaign (config/campaigns/vehicle.yaml), to prove its machinery
# end to end through the nodes: 5 runs of 20 s, the REMUS 100 fin on sim and controller.
#   auv_bag campaign config/campaigns/vehicle_smoke.yaml -j 1 --output-dir /tmp/vsmoke
name: vehicle_smoke
title: "Vehicle campaign, smoke test"
duration: 20.0
sim: {actuator: profile, lockstep_timeout: 60.0}  # --check-nodes runs: no miss under load
controller: {actuator: profile}
x-noise: &noise
  depth_noise_std: 0.02
  pitch_noise_std: 0.0035
  pitch_rate_noise_std: 0.0012
  seed: 1
# The noise-free scenario's sensors, stated (the sim's default is the noise above).
x-no-noise: &no_noise {depth_noise_std: 0.0, pitch_noise_std: 0.0, pitch_rate_noise_std: 0.0}
groups:
  - name: remus_thesis, 1 m step
    columns: vehicle
    profile: remus_thesis
    controllers: [cascade, lqr]
    observers: [none, luenberger]
    scenarios: [{name: 1 m, step: 1.0, sim: *no_noise}]
  - name: remus_min_phase, 1 m step, noisy sensors
    columns: vehicle
    figure_fastest: 1
    profile: remus_min_phase
    controllers: [optimal_smc]
    observers: [kalman]
    scenarios: [{name: 1 m noisy, step: 1.0, sim: *noise}]
