# Layout v07 of task two-gaps (task_two_gaps.yaml), made by:
#   rlfd layouts task_two_gaps.yaml --seed 13 --shift 0.02 --rotate 10 --resize 0.2  (variant 7, drawn from default_rng([13, 7]))
# Only the gaps' centres, wall angles and widths differ from the base task.
# Lengths in m, angles in deg, times in s.
task_id: "two-gaps-v07"
description: "Layout v07 of two-gaps: C moved -1.3 mm along the path and +17.6 mm across, wall turned +6.2 deg, opening -11.0%; D moved +9.0 mm along the path and +13.3 mm across, wall turned +4.2 deg, opening +2.4%."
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
    centre: [0.1287, 0.1376]  # m, centre of the opening
    width: 0.0356          # m, opening width
    wall_angle_deg: 96.2  # deg from +x1
    wall_length: 0.24     # m, whole wall incl. the opening
  - name: "D"
    centre: [0.3133, 0.189]  # m, centre of the opening
    width: 0.0256          # m, opening width
    wall_angle_deg: 4.2  # deg from +x1
    wall_length: 0.26     # m, whole wall incl. the opening
