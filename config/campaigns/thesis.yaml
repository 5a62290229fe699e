# The thesis's comparisons as a campaign: every run through the nodes' entry points in
# lockstep, recorded and analysed. It writes docs/results.md and docs/results_figures/:
#   make results        # = auv_bag campaign config/campaigns/thesis.yaml --report docs/results.md
# Conditions: x0 = [1 m, 0, 0, 0], 100 Hz, 1 ms RK4 step, and the thesis's ideal fin and
# noise-free sensors, set below for every run (`sim`, `controller`: the nodes' defaults are the
# vehicle's real fin and noisy sensors; config/thesis_conditions.yaml holds the same values).
# Per group: `claims` put the thesis's words beside the runs they match (by controller label,
# observer label and scenario; a missing key matches any), `findings` is the text under the
# table, `tracking_after` adds the max tracking error after that time.
name: thesis
title: "Results: the thesis's comparisons, re-run"
intro: >-
  Conditions, unless a section says otherwise: x0 = [1 m, 0, 0, 0], sensors and control at
  100 Hz, a 1 ms RK4 step, no noise and no fin limit (the thesis states none of these, so its
  figures cannot be reproduced exactly; differences are explained under each table). The
  thesis's ideal stern plane and noise-free sensors are set explicitly for every run (sim and
  controller `actuator: ideal`, the three sensor noise standard deviations 0): the nodes'
  defaults are the vehicle's real fin and noisy sensors. The
  thesis's claims are quoted beside the runs they refer to. `true state` means the controller
  reads ground_truth (no observer). The vehicle profiles are described in docs/model.md, the
  laws and their errata in docs/control_laws.md, the observers in docs/observers.md.
duration: 30.0
# The thesis's conditions (auv_sim_node.parameters.THESIS_SIM, auv_controller_node.parameters
# .THESIS_CONTROLLER; tests/test_default_conditions.py checks them against these). The
# lockstep timeout is raised from 1 s so that a loaded machine cannot make the sim hold a fin
# for a late command (a lockstep miss changes the run); it changes nothing when none is late.
sim: {actuator: ideal, depth_noise_std: 0.0, pitch_noise_std: 0.0, pitch_rate_noise_std: 0.0,
      lockstep_timeout: 60.0}
controller: {actuator: ideal}
# The thesis's Luenberger observer measures depth alone (3.21); the node's default also
# measures pitch and pitch rate (docs/observers.md, "luenberger").
observer: {luenberger.use_imu: false}
groups:
  - name: Figures 3.10 / 3.11 - linear designs, state feedback and with the Luenberger observer
    profile: remus_thesis
    note: The observer starts from the first depth measurement (the node default), or at
      x_hat = 0 (a 1 m depth error) where labelled; the thesis gives no initial estimate.
    controllers: [pole_placement, lqr]
    observers:
      - none
      - luenberger
      - {name: luenberger, label: luenberger from x_hat = 0,
         params: {initialize_from_measurement: false}}
    scenarios:
      - {name: x0 1 m, initial_state: [1.0, 0.0, 0.0, 0.0]}
    claims:
      - {controller: pole_placement, observer: none,
         text: "settles in 7 s (3.5.1, 3.9); effort 3.5"}
      - {controller: lqr, observer: none,
         text: "settles in 9-10 s, overshoot 17-18 % (3.7.1, 3.9); effort 0.5"}
      - {controller: pole_placement, observer: luenberger,
         text: "estimates \"perfectly\" (3.6.1)"}
      - {controller: lqr, observer: luenberger, text: "\"a little estimation error\" (3.8)"}
    findings: >-
      Pole placement settles faster than the thesis says (4.8 s against 7 s) and LQR
      overshoots far less than its 17-18 % (4.5 %); the thesis's initial state and sample rate
      are unknown. The ranking of effort holds: LQR uses about 1/26 of pole placement's
      integral effort. Started from the measurement, the observer changes nothing visible.
      Started 1 m off, the transient is violent (pitch near 90 deg, the envelope's fallback
      engages under pole placement): the linear observer is accurate only near the origin.

  - name: Figures 4.3 / 4.4 - normal-form laws, state feedback
    profile: remus_min_phase
    controllers: [feedback_linearization, smc, feedback_linearization_smc, optimal, optimal_smc]
    observers: [none]
    scenarios:
      - {name: x0 1 m}
    claims:
      - {controller: feedback_linearization,
         text: "40 s, overshoot about 1 % (4.4; 4.3.1 says 35 s, 0.63 %)"}
      - {controller: smc, text: "overshoot 2.8 % at 1.25 s, within 15 s; effort 0.3"}
      - {controller: feedback_linearization_smc, text: "overshoot 1.9 %, within 15 s"}
      - {controller: optimal, text: "40 s, about 1 %; least effort"}
      - {controller: optimal_smc, text: "overshoot 2.1 %, within 15 s; \"the best\""}
    findings: >-
      The normal-form laws settle much faster than the thesis's 35-40 s (f1 = 8, f2 = 6 place
      the xi poles at -2 and -4: 2.3 s), with no overshoot, at the price of tens of radians of
      stern plane (no fin limit). SMC alone does not overshoot either. The printed 4.24-4.51
      put v outside 1/(C15 cos eta1), which would diverge (docs/control_laws.md); these runs
      use the corrected law.

  - name: Figures 4.5 - 4.7 - Lyapunov redesign, without and with input uncertainty
    profile: remus_min_phase
    controllers: [lyapunov_redesign]
    observers: [none]
    scenarios:
      - {name: nominal}
      - {name: input uncertainty 0.1, sim: {input_uncertainty: 0.1, seed: 1}}
      - name: input 0.1 and +-20 % coefficients
        sim: {input_uncertainty: 0.1, parameter_uncertainty_percent: 20.0, seed: 1}
    claims:
      - {scenario: nominal, text: "9 s, overshoot 1.2 %, effort 0.7"}
      - {scenario: input uncertainty 0.1, text: "effect suppressed within 4 %"}
      - {text: "(not in the thesis)"}
    findings: >-
      Faster (6.6 s) and without overshoot. The input uncertainty of 0.1 rad leaves a
      steady-state error of about 0.06 mm, far inside the 4 % claimed. Its effort is the
      largest of all laws here (no fin limit).

  - name: Figures 4.8 / 4.9 - inverse optimal vs Lyapunov redesign
    profile: remus_min_phase
    controllers: [inverse_optimal, lyapunov_redesign]
    observers: [none]
    scenarios:
      - {name: x0 1 m}
    claims:
      - {controller: inverse_optimal, text: "8 s, overshoot < 0.6 %, low effort"}
      - {controller: lyapunov_redesign, text: "8 s, overshoot 1.2 %"}
    findings: >-
      Inverse optimal with the thesis's q is v = -xi1 - xi2, whose closed loop s^2 + s + 1
      must overshoot 16.3 %: the claimed < 0.6 % is impossible. It does use far less effort
      than the Lyapunov redesign, as claimed.

  - name: Figure 4.10 - tracking a sine with the robust optimal law (4.91)
    profile: remus_min_phase
    duration: 40.0
    tracking_after: 15.0
    note: Reference r = 1 m sin(2 pi t / 20 s) from the controller's generator, published on
      depth_setpoint (the analysis's reference); the vehicle starts at 0 m. Settling and
      overshoot mean little for a moving reference; the tracking error after 15 s is the
      thesis's measure.
    controllers: [robust_optimal_tracking, lqr]
    observers: [none]
    scenarios:
      - name: sine 1 m 20 s
        initial_state: [0.0, 0.0, 0.0, 0.0]
        controller: {reference.type: sine, reference.amplitude: 1.0, reference.period: 20.0}
    claims:
      - {controller: robust_optimal_tracking, text: "error within +-1 % of the amplitude"}
      - {controller: lqr, text: "(not in the thesis)"}
    findings: >-
      The claim holds with a wide margin once the law uses the tracking error and r'' (4.91
      as printed uses xi2 and no r'', and lags by 55 % of the amplitude). LQR, a regulator
      with no feed-forward, follows with a large phase lag.

  - name: Figures 4.11 - 4.13 - reduced-order HGO (4.94) with depth, pitch and pitch rate
    profile: remus_min_phase
    note: The observers start 0.5 m off in depth (x_hat(0) = [0.5, 0, 0, 0]); started from
      the measurement they are exact at once in this noise-free setting, which makes the
      comparison empty.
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
    claims:
      - {controller: inverse_optimal, observer: hgo_reduced eps 0.005,
         text: "most accurate at eps = 0.005 (4.12)"}
      - {controller: smc, observer: hgo_reduced eps 0.001,
         text: "most accurate at eps = 0.001 (4.13)"}
      - {controller: robust_optimal_tracking, observer: hgo_reduced eps 0.05,
         text: "most accurate at eps = 0.05 (4.14)"}
    findings: >-
      With pitch and pitch rate measured, the reduced HGO recovers the state-feedback
      response for every eps tried; smaller eps gives a smaller estimation error (no noise
      here), so the thesis's preference for eps = 0.05 with the robust law (4.14) is not
      reproduced. The peaking shows in the peak stern plane of the SMC runs.

  - name: Figures 4.14 / 4.15 - full-order HGO (4.97) from depth alone
    profile: remus_min_phase
    note: The thesis's coefficients a = 1, 2, 3, 4 are not Hurwitz and are refused; the runs
      use the default coefficients (s + 1)^4 with eps = 0.05 (docs/observers.md). The
      observer starts 0.5 m off in depth, or 1 m off (x_hat = 0) where labelled.
    # The thesis's eps, stated: the observer's default (0) designs eps for sensor noise
    # (docs/observers.md, "The HGOs under sensor noise").
    observer: {hgo_full.eps: 0.05}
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
    claims:
      - {controller: v = -0.3 xi1 - 0.8 xi2, observer: hgo_full 0.5 m off,
         text: "stabilises in 15 s (4.14)"}
      - {controller: SMC + inverse optimal, observer: hgo_full 0.5 m off,
         text: "stabilises in 10 s (4.15)"}
    findings: >-
      hgo_full is only locally convergent in closed loop, and which initial errors it
      survives is not monotone in their size: with the slow law of 4.15 it loses the vehicle
      from 0.5 m off but recovers from 1 m off (after pitching through 126 deg), and with the
      robust law the other way round
      (docs/observers.md has the analysis). Started from the measurement, every law converges
      with it (tests/test_law_observer_matrix.py).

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
    claims:
      - {text: "(not in the thesis)"}
    findings: >-
      With the fin limited on the sim only (`stern_plane_limit`; the controller designs for
      the ideal fin), both laws lose the vehicle. Pole placement (gains of 11 and 38 per metre
      and radian) saturates and is not saved by the envelope's fallback to LQR, which engages
      too late; LQR alone is lost too. Earlier reports showed LQR settling here in about
      9.5 s: that held only while the observer was fed the commanded, unclipped angle (with
      the true state, or with the applied angle the observers now use, `fin_input: applied`,
      the same run is lost: issue 10). With the controller told the fin (`actuator: profile`)
      every law is in docs/vehicle_results.md.
