# The robot-link tests' task (tests/test_robot_link.py): the bundled two-gap layout
# (sample_data/task_two_gaps.yaml) with a 2 s movement and wider gaps, so that one run at
# 1 kHz in real time takes about 4 s instead of 12 s; the link's mechanisms (loss, reorder,
# stalls, faults, kills, replay) are the same on it. The crash-safety suite's sessions are
# of it too (hardening_helpers.SHORT_TASK). Lengths in m, times in s.
task_id: two-gaps-short
description: The two-gap game with a 2 s movement and wider gaps (robot-link tests).
workspace:              # m, [min, max] of each coordinate
  x1: [0.0, 0.40]
  x2: [0.0, 0.30]
start: [0.05, 0.05]     # m, point A
goal:
  position: [0.30, 0.26]  # m, point B
  tolerance: 0.01         # m
decoy: [0.36, 0.24]     # m, point B'
movement_time: 2.0      # s, nominal duration of one A -> B trial
handle_radius: 0.005    # m
wall_thickness: 0.001   # m
gaps:                   # passed in this order
  - name: C
    centre: [0.13, 0.12]  # m
    width: 0.060          # m (the bundled task: 0.040)
    wall_angle_deg: 90.0  # deg from +x1
    wall_length: 0.24     # m
  - name: D
    centre: [0.30, 0.18]  # m
    width: 0.050          # m (the bundled task: 0.025)
    wall_angle_deg: 0.0   # deg from +x1
    wall_length: 0.26     # m
