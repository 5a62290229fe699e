# The thesis's comparisons (as auv_tools/results.py runs them in-process), as a campaign:
# every run through the nodes' entry points in lockstep, recorded and analysed.
#   auv_bag campaign config/campaigns/thesis.yaml -j 2      # about 40 runs of 30-40 s
# Defaults: x0 = [1 m, 0, 0, 0], 100 Hz, 1 ms RK4 step, no noise, no fin limit.
name: thesis
duration: 30.0
groups:
  - name: Figures 3.10 / 3.11 - linear designs, state feedback and with the Luenberger observer
    profile: remus_thesis
    note: The observer starts from the first depth measurement (the node default), or at
      x_hat = 0 (a 1 m depth error) where labelled.
    controllers: [pole_placement, lqr]
    observers:
      - none
      - luenberger
      - {name: luenberger, label: luenberger from x_hat = 0,
         params: {initialize_from_measurement: false}}
    scenarios:
      - {name: x0 1 m, initial_state: [1.0, 0.0, 0.0, 0.0]}

  - name: Figures 4.3 / 4.4 - normal-form laws, state feedback
    profile: remus_min_phase
    controllers: [feedback_linearization, smc, feedback_linearization_smc, optimal, optimal_smc]
    observers: [none]
    scenarios:
      - {name: x0 1 m}

  - name: Figures 4.5 - 4.7 - Lyapunov redesign, without and with input uncertainty
    profile: remus_min_phase
    controllers: [lyapunov_redesign]
    observers: [none]
    scenarios:
      - {name: nominal}
      - {name: input uncertainty 0.1, sim: {input_uncertainty: 0.1, seed: 1}}
      - name: input 0.1 and +-20 % coefficients
        sim: {input_uncertainty: 0.1, parameter_uncertainty_percent: 20.0, seed: 1}

  - name: Figures 4.8 / 4.9 - inverse optimal vs Lyapunov redesign
    profile: remus_min_phase
    controllers: [inverse_optimal, lyapunov_redesign]
    observers: [none]
    scenarios:
      - {name: x0 1 m}

  - name: Figure 4.10 - tracking a sine with the robust optimal law (4.91)
    profile: remus_min_phase
    duration: 40.0
    note: Reference r = 1 m sin(2 pi t / 20 s) from the controller's generator, published on
      depth_setpoint (the analysis's reference).
    controllers: [robust_optimal_tracking, lqr]
    observers: [none]
    scenarios:
      - name: sine 1 m 20 s
        initial_state: [0.0, 0.0, 0.0, 0.0]
        controller: {reference.type: sine, reference.amplitude: 1.0, reference.period: 20.0}

  - name: Figures 4.11 - 4.13 - reduced-order HGO (4.94) with depth, pitch and pitch rate
    profile: remus_min_phase
    note: The observers start 0.5 m off in depth (x_hat(0) = [0.5, 0, 0, 0]).
    controllers: [inverse_optimal, smc, robust_optimal_tracking]
    observers:
      - none
      - {name: hgo_reduced, label: hgo_reduced eps 0.05,
         params: {hgo_reduced.eps: 0.05, initialize_from_measurement: false,
                  initial_estimate: [0.5, 0.0, 0.0, 0.0]}}
      - {name: hgo_reduced, label: hgo_reduced eps 0.005,
         params: {hgo_reduced.eps: 0.005, initialize_from_measurement: false,
                  initial_estimate: [0.5, 0.0, 0.0, 0.0]}}
      - {name: hgo_reduced, label: hgo_reduced eps 0.001,
         params: {hgo_reduced.eps: 0.001, initialize_from_measurement: false,
                  initial_estimate: [0.5, 0.0, 0.0, 0.0]}}
    scenarios:
      - {name: x0 1 m}

  - name: Figures 4.14 / 4.15 - full-order HGO (4.97) from depth alone
    profile: remus_min_phase
    note: Default coefficients (s + 1)^4 with eps = 0.05 (the thesis's are not Hurwitz); the
      observer starts 0.5 m off in depth, or 1 m off where labelled.
    controllers:
      - {law: feedback_linearization, label: v = -0.3 xi1 - 0.8 xi2,
         params: {feedback_linearization.f1: 0.3, feedback_linearization.f2: 0.8}}
      - {law: robust_optimal_tracking, label: SMC + inverse optimal}
    observers:
      - none
      - {name: hgo_full, label: hgo_full 0.5 m off,
         params: {initialize_from_measurement: false, initial_estimate: [0.5, 0.0, 0.0, 0.0]}}
      - {name: hgo_full, label: hgo_full 1 m off,
         params: {initialize_from_measurement: false, initial_estimate: [0.0, 0.0, 0.0, 0.0]}}
    scenarios:
      - {name: x0 1 m}

  - name: Beyond the thesis - linear designs with a real fin, noisy sensors and 50 Hz
    profile: remus_thesis
    note: Prestero's fin limit 0.2374 rad (13.6 deg); depth noise 1 cm, pitch 1 mrad, pitch
      rate 1 mrad/s; sensors and control at 50 Hz.
    controllers: [pole_placement, lqr]
    observers: [luenberger]
    scenarios:
      - name: fin limit, noise, 50 Hz
        sim: {stern_plane_limit: 0.2374, depth_noise_std: 0.01, pitch_noise_std: 0.001,
              pitch_rate_noise_std: 0.001, sensor_rate: 50.0, seed: 2}
        controller: {control_rate: 50.0}
        observer: {publish_rate: 50.0}
