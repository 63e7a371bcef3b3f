# Layout v08 of task two-gaps (task_two_gaps.yaml), made by:
#   rlfd layouts task_two_gaps.yaml --seed 13 --shift 0.02 --rotate 10 --resize 0.2  (variant 8, drawn from default_rng([13, 8]))
# Only the gaps' centres, wall angles and widths differ from the base task.
# Lengths in m, angles in deg, times in s.
task_id: "two-gaps-v08"
description: "Layout v08 of two-gaps: C moved -17.5 mm along the path and +8.6 mm across, wall turned +7.0 deg, opening +6.2%; D moved +0.6 mm along the path and -11.7 mm across, wall turned -4.2 deg, opening -8.4%."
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
    centre: [0.1125, 0.1286]  # m, centre of the opening
    width: 0.0425          # m, opening width
    wall_angle_deg: 97.0  # deg from +x1
    wall_length: 0.24     # m, whole wall incl. the opening
  - name: "D"
    centre: [0.2883, 0.1806]  # m, centre of the opening
    width: 0.0229          # m, opening width
    wall_angle_deg: -4.2  # deg from +x1
    wall_length: 0.26     # m, whole wall incl. the opening
