# Export-time certification (`dyret export RUN ... --certify default`, docs/robustness.md "Certification").
# Every candidate gait is re-evaluated under `scenarios` held-out scenarios (another scenario_seed than any
# run uses by default), every one of them varied: the label becomes the median over them, and the spread
# and fall rate stored in the library are theirs. The ranges are at least as wide as the differences a
# real DyRET meets on an ordinary day (docs/robustness.md gives the source of each), wider than the
# evolution's own (sim/quick.yaml), so a gait is certified on differences it was not selected on.
name: default
description: 8 held-out scenarios per gait over floor, load, servo, latency, slope and uneven-floor ranges wider than evolution's
eval:
  scenarios: 8
  label_scenarios: 0       # every scenario varied, every one gives the label (median)
  scenario_seed: 7919      # held out: evolution runs draw with their own seed
  start_noise_rad: 0.001   # below one encoder count of start-pose error is certain; 1e-3 rad is ~0.7 counts
  friction_min: 0.5        # dusty or polished floor ... grippy mat
  friction_max: 1.3
  mass_scale_min: 0.9
  mass_scale_max: 1.15     # unmodelled cabling and electronics
  payload_max_kg: 0.7      # a sensor or a bigger battery, anywhere on the plate
  servo_torque_min: 0.7    # supply sag and heat (MX-64: 6.0 N m at 12 V vs 7.3 N m at 14.8 V)
  servo_torque_max: 1.0
  joint_wear_min: 0.9
  servo_kp_min: 0.6        # softer position loop or compliant horns ...
  servo_kp_max: 1.2        # ... or a stiffer firmware setting
  latency_max_s: 0.03      # three control periods at 100 Hz
  slope_max_rad: 0.07      # 4 degrees, any heading
  leg_offset_max_mm: 5.0   # uneven floor under the feet
