# Layout v02 of task two-gaps (task_two_gaps.yaml), made by:
#   rlfd layouts task_two_gaps.yaml --seed 13 --shift 0.02 --rotate 10 --resize 0.2  (variant 2, drawn from default_rng([13, 2]))
# Only the gaps' centres, wall angles and widths differ from the base task.
# Lengths in m, angles in deg, times in s.
task_id: "two-gaps-v02"
description: "Layout v02 of two-gaps: C moved +14.7 mm along the path and +10.9 mm across, wall turned -7.5 deg, opening -4.5%; D moved +2.6 mm along the path and -11.6 mm across, wall turned -1.9 deg, opening -0.4%."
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
    centre: [0.1447, 0.1309]  # m, centre of the opening
    width: 0.0382          # m, opening width
    wall_angle_deg: 82.5  # deg from +x1
    wall_length: 0.24     # m, whole wall incl. the opening
  - name: "D"
    centre: [0.2884, 0.1826]  # m, centre of the opening
    width: 0.0249          # m, opening width
    wall_angle_deg: -1.9  # deg from +x1
    wall_length: 0.26     # m, whole wall incl. the opening
