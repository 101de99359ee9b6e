name: wide
description: robust labels over 8 scenarios with ranges as wide as the held-out certification
  suite
evals: 4500
init: 500
batch: 100
mutation:
  sigma: 0.2
  probability: 1.0
grid:
  dims:
  - 20
  - 20
  ranges:
    turn_rate:
    - -1.0
    - 1.0
    speed:
    - -0.3
    - 0.3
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
  spread_penalty: 2.0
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
