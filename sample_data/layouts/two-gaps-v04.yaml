# Layout v04 of task two-gaps (task_two_gaps.yaml), made by:
#   rlfd layouts task_two_gaps.yaml --seed 13 --shift 0.02 --rotate 10 --resize 0.2  (variant 4, drawn from default_rng([13, 4]))
# Only the gaps' centres, wall angles and widths differ from the base task.
# Lengths in m, angles in deg, times in s.
task_id: "two-gaps-v04"
description: "Layout v04 of two-gaps: C moved +13.2 mm along the path and -4.2 mm across, wall turned -1.2 deg, opening +0.5%; D moved +16.8 mm along the path and -8.9 mm across, wall turned -6.3 deg, opening -2.4%."
workspace:              # m, [min, max] of each coordinate
  x1: [0.0, 0.4]
  x2: [0.0, 0.3]
start: [0.05, 0.05]     # m, point A
goal:
  position: [0.3, 0.26]  # m, point B
  tolerance: 0.01         # m
decoy: [0.36, 0.24]     # m, point B'
movement_time: 10.0     # s
handle_radius: 0.005    # m
wall_thickness: 0.001   # m
gaps:                   # passed in this order
  - name: "C"
    centre: [0.1432, 0.1158]  # m, centre of the opening
    width: 0.0402          # m, opening width
    wall_angle_deg: 88.8  # deg from +x1
    wall_length: 0.24     # m, whole wall incl. the opening
  - name: "D"
    centre: [0.2911, 0.1968]  # m, centre of the opening
    width: 0.0244          # m, opening width
    wall_angle_deg: -6.3  # deg from +x1
    wall_length: 0.26     # m, whole wall incl. the opening
