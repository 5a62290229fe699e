# A tiny campaign for the tests: 2 laws x 1 observer x 1 scenario, 5 s each.
#   auv_bag campaign config/campaigns/smoke.yaml -j 2
name: smoke
duration: 5.0
profile: remus_thesis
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
