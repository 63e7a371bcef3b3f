# Layout v01 of task two-gaps-far (two-gaps-far.yaml), made by:
#   rlfd layouts two-gaps-far.yaml --seed 1313 --shift 0.04 --rotate 20 --resize 0.4  (variant 1, drawn from default_rng([1313, 1]))
# Only the gaps' centres, wall angles and widths differ from the base task.
# Lengths in m, angles in deg, times in s.
task_id: "two-gaps-far-v01"
description: "Layout v01 of two-gaps-far: C moved -8.7 mm along the path and +13.7 mm across, wall turned +3.6 deg, opening -2.2%; D moved -37.4 mm along the path and -24.6 mm across, wall turned +12.0 deg, opening -38.8%."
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
    centre: [0.1213, 0.1337]  # m, centre of the opening
    width: 0.0391          # m, opening width
    wall_angle_deg: 93.6  # deg from +x1
    wall_length: 0.24     # m, whole wall incl. the opening
  - name: "D"
    centre: [0.2754, 0.1426]  # m, centre of the opening
    width: 0.0153          # m, opening width
    wall_angle_deg: 12.0  # deg from +x1
    wall_length: 0.26     # m, whole wall incl. the opening
