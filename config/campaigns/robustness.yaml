# The thesis's robustness question (issue 12) as a Monte Carlo campaign: the laws valid on any
# vehicle x luenberger and kalman, on vehicles whose hydrodynamic coefficients are each off by
# up to +-10 % and +-20 % (uniform, every coefficient of HYDRODYNAMIC_COEFFICIENTS), with the
# sensor noise on (the sim's default levels) and the REMUS 100 fin (`actuator: profile` on the
# sim and the controller), from near rest at 0 m to a constant reference of 1 to 10 m.
# Every law, observer and condition meets the same drawn vehicles (draw i of seed 12).
#   make robustness   # = auv_bag montecarlo config/campaigns/robustness.yaml -j 2
#                     #     --output-dir runs/robustness --report docs/robustness_results.md
# Runs: 2 conditions x 5 laws x 2 observers x 20 draws = 400 runs of 40 s (docs/robustness.md
# has the wall time and why 20).
name: robustness
title: "Robustness: success and settling under +-10 % and +-20 % coefficient uncertainty"
monte_carlo:
  seed: 12
  runs: 20
  laws: [lqr, pole_placement, full_state_smc, cascade, mpc]
  observers: [luenberger, kalman]
  profile: remus_thesis
  duration: 40.0
  steps: {min: 1.0, max: 10.0, every: 1.0}
  initial_state: {spread: [0.0, 0.035, 0.05, 0.02]}
  noise: on
  input_uncertainty: 0.0
  success_hold: 5.0
  min_time: true
  chunk_size: 5
  sim: {actuator: profile}
  controller: {actuator: profile}
  conditions:
    - {name: "+-10 %", factors: {all: {dist: uniform, percent: 10}}}
    - {name: "+-20 %", factors: {all: {dist: uniform, percent: 20}}}
