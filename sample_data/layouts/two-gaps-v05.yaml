# Layout v05 of task two-gaps (task_two_gaps.yaml), made by:
#   rlfd layouts task_two_gaps.yaml --seed 13 --shift 0.02 --rotate 10 --resize 0.2  (variant 5, drawn from default_rng([13, 5]))
# Only the gaps' centres, wall angles and widths differ from the base task.
# Lengths in m, angles in deg, times in s.
task_id: "two-gaps-v05"
description: "Layout v05 of two-gaps: C moved +19.9 mm along the path and +5.3 mm across, wall turned +8.7 deg, opening +11.0%; D moved -13.5 mm along the path and +5.0 mm across, wall turned +7.5 deg, opening -14.4%."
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
    centre: [0.1499, 0.1253]  # m, centre of the opening
    width: 0.0444          # m, opening width
    wall_angle_deg: 98.7  # deg from +x1
    wall_length: 0.24     # m, whole wall incl. the opening
  - name: "D"
    centre: [0.305, 0.1665]  # m, centre of the opening
    width: 0.0214          # m, opening width
    wall_angle_deg: 7.5  # deg from +x1
    wall_length: 0.26     # m, whole wall incl. the opening
