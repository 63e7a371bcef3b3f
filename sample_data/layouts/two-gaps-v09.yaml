# Layout v09 of task two-gaps (task_two_gaps.yaml), made by:
#   rlfd layouts task_two_gaps.yaml --seed 13 --shift 0.02 --rotate 10 --resize 0.2  (variant 9, drawn from default_rng([13, 9]))
# Only the gaps' centres, wall angles and widths differ from the base task.
# Lengths in m, angles in deg, times in s.
task_id: "two-gaps-v09"
description: "Layout v09 of two-gaps: C moved -8.1 mm along the path and -14.2 mm across, wall turned -3.7 deg, opening -9.8%; D moved +13.7 mm along the path and -4.2 mm across, wall turned +9.6 deg, opening -13.6%."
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
    centre: [0.1219, 0.1058]  # m, centre of the opening
    width: 0.0361          # m, opening width
    wall_angle_deg: 86.3  # deg from +x1
    wall_length: 0.24     # m, whole wall incl. the opening
  - name: "D"
    centre: [0.2958, 0.1937]  # m, centre of the opening
    width: 0.0216          # m, opening width
    wall_angle_deg: 9.6  # deg from +x1
    wall_length: 0.26     # m, whole wall incl. the opening
