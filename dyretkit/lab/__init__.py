"""The lab harness: what runs the runtime in simulation to measure it (scenarios, comparisons, benchmarks,
sampled libraries). Nothing here ships to the robot; the robot side (`runtime`, `bus`, `remote`) never
imports it (tests/test_design.py, docs/architecture.md "Robot side and lab side")."""
