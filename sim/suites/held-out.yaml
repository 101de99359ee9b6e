# The certification suite (`dyret export RUN ... --certify held-out`, docs/robustness.md "Certification").
# Held out from the benchmark suite (default.yaml) on purpose: every difference there, somewhat larger,
# at other seeds, positions and headings, plus combinations of moderate ones. A gait leaves the lab only
# if it stays upright and within one grid cell of its label in every run below, so the benchmark suite
# and any suite of similar differences measure it with margin, not on the conditions it was picked on.
name: held-out
description: larger and combined versions of the benchmark suite's differences, other seeds and headings
conditions:
  - name: start-noise-3e-4
    seeds: [101, 102]
    variation: {start_noise_rad: 3.0e-4}
  - name: friction-0.5
    variation: {friction: 0.5}
  - name: friction-1.3
    variation: {friction: 1.3}
  - name: servo-torque-0.75
    variation: {servo_torque: 0.75}
  - name: servo-kp-0.65
    variation: {servo_kp: 0.65}
  - name: payload-0.6kg-off-centre
    variation: {payload_kg: 0.6, payload_x_m: 0.06, payload_y_m: -0.04}
  - name: mass-1.12x
    variation: {mass_scale: 1.12}
  - name: slope-3.5deg-diagonal
    variation: {slope_rad: 0.0611, slope_dir_rad: 0.7854}
  - name: slope-3.5deg-across
    variation: {slope_rad: 0.0611, slope_dir_rad: -1.5708}
  - name: latency-25ms
    variation: {latency_s: 0.025}
  - name: floor-load-servos
    variation: {friction: 0.8, payload_kg: 0.3, servo_torque: 0.9, servo_kp: 0.9}
