# A stream of mixed traffic on the paper's intersection (brtcli traffic, docs/traffic.md).
# Units: veh/h, m, m/s, m/s^2, s.
name: traffic
description: Poisson arrivals on both approaches of the paper's geometry, half of them CAVs.
demand:
  approach1: 600     # veh/h
  approach2: 600
vehicles:
  cav_share: 0.5     # probability that a vehicle is a CAV
  length: 4.5        # m, bumper to bumper
  min_gap: 2.0       # m, smallest bumper-to-bumper gap in a lane
  max_decel: 8.0     # m/s^2, emergency braking behind a leader (<= the CAV's |u_min|)
  cav_headway: 0.6   # s, CAV constant-time-headway constraint
  cav_comfort_decel: 4.0  # m/s^2, a waiting CAV stays able to stop at its line with this
  entry_speed: 15.0  # m/s at the spawn point
human:
  model: idm         # idm, worst, random, constant
  idm_headway: 1.5   # s
  idm_gap: 2.0       # m
  idm_decel: 2.0     # m/s^2
  idm_delta: 4.0
signals:
  max_green: 30.0    # s: platoon extension stops once the other approach has waited this long (and a platoon that has keeps its green)
  fixed_green: 20.0  # s, fixed-time baseline
  fixed_yellow: 3.0  # s
  fixed_all_red: 4.0 # s: a human creeping in at the end of the yellow needs sqrt(2 x 5 m / 1 m/s^2) = 3.2 s to clear
  actuated_min_green: 5.0   # s, actuated baseline (gap-out; yellow and all-red as fixed-time)
  actuated_max_green: 40.0  # s
  actuated_passage: 3.0     # s: the green gaps out once its detector has been free this long
  actuated_detector: 40.0   # m before the stop line
run:
  duration: 3600.0   # s of arrivals
  drain: 300.0       # s after the arrivals end
  seed: 0
  dt: 0.01           # s
  upstream: 150.0    # m before the control zone where vehicles appear
