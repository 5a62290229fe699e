# A tiny campaign for the tests: 2 laws x 1 observer x 1 scenario, 5 s each, in the thesis's
# conditions as config/campaigns/thesis.yaml (ideal fin, noise-free sensors, set explicitly:
# the nodes' defaults are the vehicle's real fin and noisy sensors).
#   auv_bag campaign config/campaigns/smoke.yaml -j 2
name: smoke
intro: >-
  The thesis's conditions: the ideal stern plane and noise-free sensors (sim and controller
  `actuator: ideal`, the three sensor noise standard deviations 0), x0 = [1 m, 0, 0, 0].
duration: 5.0
profile: remus_thesis
sim: {actuator: ideal, depth_noise_std: 0.0, pitch_noise_std: 0.0, pitch_rate_noise_std: 0.0}
controller: {actuator: ideal}
# The thesis's Luenberger observer measures depth alone (3.21); the node's default also
# measures pitch and pitch rate (docs/observers.md, "luenberger").
observer: {luenberger.use_imu: false}
groups:
  - name: Linear designs with the Luenberger observer
    controllers: [pole_placement, lqr]
    observers: [luenberger]
    scenarios:
      - name: x0 1 m
        initial_state: [1.0, 0.0, 0.0, 0.0]
    claims:
      - {controller: lqr, text: "settles in 9-10 s (3.7.1)"}
    findings: Five seconds are too short for LQR to settle.
