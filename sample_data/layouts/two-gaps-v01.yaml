# Layout v01 of task two-gaps (task_two_gaps.yaml), made by:
#   rlfd layouts task_two_gaps.yaml --seed 13 --shift 0.02 --rotate 10 --resize 0.2  (variant 1, drawn from default_rng([13, 1]))
# Only the gaps' centres, wall angles and widths differ from the base task.
# Lengths in m, angles in deg, times in s.
task_id: "two-gaps-v01"
description: "Layout v01 of two-gaps: C moved -8.7 mm along the path and +0.6 mm across, wall turned -2.6 deg, opening -11.3%; D moved +15.3 mm along the path and +2.2 mm across, wall turned +4.4 deg, opening -10.8%."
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
    centre: [0.1213, 0.1206]  # m, centre of the opening
    width: 0.0355          # m, opening width
    wall_angle_deg: 87.4  # deg from +x1
    wall_length: 0.24     # m, whole wall incl. the opening
  - name: "D"
    centre: [0.3022, 0.1953]  # m, centre of the opening
    width: 0.0223          # m, opening width
    wall_angle_deg: 4.4  # deg from +x1
    wall_length: 0.26     # m, whole wall incl. the opening
