# The two-gap reaching game of the paper (section IV, Fig. 7). Lengths in m, times in s.
task_id: two-gaps
description: From A to B through gap C and the narrower gap D, which faces another way; the patient aims at B'.
workspace:              # m, [min, max] of each coordinate
  x1: [0.0, 0.40]
  x2: [0.0, 0.30]
start: [0.05, 0.05]     # m, point A
goal:
  position: [0.30, 0.26]  # m, point B
  tolerance: 0.01         # m, the final position must be this close to B
decoy: [0.36, 0.24]     # m, point B': where the poorly coordinated patient aims
movement_time: 10.0     # s, nominal duration of one A -> B trial
handle_radius: 0.005    # m, a 10 mm cap over the LCD (docs/method.md, section 11)
wall_thickness: 0.001   # m, walls drawn 1 mm wide
gaps:                   # passed in this order
  - name: C
    centre: [0.13, 0.12]  # m, centre of the opening
    width: 0.040          # m, opening width
    wall_angle_deg: 90.0  # deg from +x1: vertical wall, passage along x1
    wall_length: 0.24     # m, whole wall including the opening (x2 from 0.00 to 0.24)
  - name: D
    centre: [0.30, 0.18]  # m, centre of the opening
    width: 0.025          # m, opening width (narrower than C)
    wall_angle_deg: 0.0   # deg from +x1: horizontal wall, passage along x2
    wall_length: 0.26     # m, whole wall including the opening (x1 from 0.17 to 0.43)
