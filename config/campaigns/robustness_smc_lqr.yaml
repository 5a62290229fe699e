# The robustness question of docs/robustness.md ("does SMC beat LQR under +-20 %?"):
# config/campaigns/robustness.yaml with its laws cut to lqr and full_state_smc and its observers
# to kalman (the default), 20 draws; the same seed, so the same drawn vehicles (draw i of seed
# 12) as the full campaign.
#   .venv/bin/auv_bag montecarlo config/campaigns/robustness_smc_lqr.yaml -j 2 --check-nodes 2 \
#       --output-dir runs/robustness_smc_lqr
# Runs: 2 conditions x 2 laws x 1 observer x 20 draws = 80 runs of 40 s.
name: robustness_smc_lqr
title: "Robustness: success and settling under +-10 % and +-20 % coefficient uncertainty"
monte_carlo:
  seed: 12
  runs: 20
  laws: [lqr, full_state_smc]
  observers: [kalman]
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
