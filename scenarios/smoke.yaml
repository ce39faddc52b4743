# The paper's physics on a small grid: for tests and quick tries (seconds, not minutes).
name: smoke
description: Paper physics (Section V) on a 17-point grid with a 4 s horizon.
zone:
  s1_enter: 20.0
  s1_exit: 25.0
  s2_enter: 20.0
  s2_exit: 25.0
  s_large: 30.0
limits:
  v_max: 20.0
  u_min: -8.0
  u_max: 3.0
  d_min: -1.0
  d_max: 1.0
control:
  threshold: -0.2
  red_decel_max: 3.4
grid:
  points: 17
solver:
  t_max: 4.0
  snapshots: [3.0]
  accuracy: high
  cfl: 0.8
