# The run the shipped library comes from (docs/robustness.md, "Labels that hold"): robust labels over 8
# scenarios whose ranges are as wide as the held-out certification suite's differences, and a fitness that
# the spread divides (spread_rule: divide, penalty 4: a quarter cell of spread outweighs all stability), so
# a cell's elite is the gait that holds its label best. Three times quick's budget; ~30 min on 2 cores.
name: robust
description: labels that hold - 8 scenarios as wide as the held-out suite, the spread divides the fitness
seed: 0
evals: 13500
init: 500
batch: 100
mutation:
  sigma: 0.2
  probability: 1.0
grid:
  dims: [20, 20]
  ranges:
    turn_rate: [-1.0, 1.0]
    speed: [-0.3, 0.3]
stages:
  - layout: simple
    until: 1/3
  - layout: medium
    until: 2/3
  - layout: complex
checkpoint_every: 5
eval:
  duration_s: 10.0
  scenarios: 8
  label_scenarios: 2
  fall_rate_max: 0.0
  spread_penalty: 4.0
  spread_rule: divide
  start_noise_rad: 0.001
  friction_min: 0.5
  friction_max: 1.3
  mass_scale_min: 0.9
  mass_scale_max: 1.15
  payload_max_kg: 0.7
  servo_torque_min: 0.7
  servo_torque_max: 1.0
  joint_wear_min: 0.9
  servo_kp_min: 0.6
  servo_kp_max: 1.2
  latency_max_s: 0.03
  slope_max_rad: 0.07
  leg_offset_max_mm: 5.0
