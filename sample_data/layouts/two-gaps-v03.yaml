# Layout v03 of task two-gaps (task_two_gaps.yaml), made by:
#   rlfd layouts task_two_gaps.yaml --seed 13 --shift 0.02 --rotate 10 --resize 0.2  (variant 3, drawn from default_rng([13, 3]))
# Only the gaps' centres, wall angles and widths differ from the base task.
# Lengths in m, angles in deg, times in s.
task_id: "two-gaps-v03"
description: "Layout v03 of two-gaps: C moved +8.2 mm along the path and -11.9 mm across, wall turned +5.4 deg, opening -5.5%; D moved -6.2 mm along the path and -9.1 mm across, wall turned +1.6 deg, opening -2.0%."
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
    centre: [0.1382, 0.1081]  # m, centre of the opening
    width: 0.0378          # m, opening width
    wall_angle_deg: 95.4  # deg from +x1
    wall_length: 0.24     # m, whole wall incl. the opening
  - name: "D"
    centre: [0.2909, 0.1738]  # m, centre of the opening
    width: 0.0245          # m, opening width
    wall_angle_deg: 1.6  # deg from +x1
    wall_length: 0.26     # m, whole wall incl. the opening
