# Layout v02 of task two-gaps-far (two-gaps-far.yaml), made by:
#   rlfd layouts two-gaps-far.yaml --seed 1313 --shift 0.04 --rotate 20 --resize 0.4  (variant 2, drawn from default_rng([1313, 2]))
# Only the gaps' centres, wall angles and widths differ from the base task.
# Lengths in m, angles in deg, times in s.
task_id: "two-gaps-far-v02"
description: "Layout v02 of two-gaps-far: C moved +16.6 mm along the path and -28.7 mm across, wall turned +8.4 deg, opening -35.0%; D moved +3.2 mm along the path and -20.0 mm across, wall turned -12.9 deg, opening -4.8%."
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
    centre: [0.1466, 0.0913]  # m, centre of the opening
    width: 0.026          # m, opening width
    wall_angle_deg: 98.4  # deg from +x1
    wall_length: 0.24     # m, whole wall incl. the opening
  - name: "D"
    centre: [0.28, 0.1832]  # m, centre of the opening
    width: 0.0238          # m, opening width
    wall_angle_deg: -12.9  # deg from +x1
    wall_length: 0.26     # m, whole wall incl. the opening
