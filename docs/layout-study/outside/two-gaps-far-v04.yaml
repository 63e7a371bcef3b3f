# Layout v04 of task two-gaps-far (two-gaps-far.yaml), made by:
#   rlfd layouts two-gaps-far.yaml --seed 1313 --shift 0.04 --rotate 20 --resize 0.4  (variant 4, drawn from default_rng([1313, 4]))
# Only the gaps' centres, wall angles and widths differ from the base task.
# Lengths in m, angles in deg, times in s.
task_id: "two-gaps-far-v04"
description: "Layout v04 of two-gaps-far: C moved -10.6 mm along the path and -8.5 mm across, wall turned -18.8 deg, opening -39.5%; D moved +11.2 mm along the path and +6.9 mm across, wall turned -11.0 deg, opening -19.2%."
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
    centre: [0.1194, 0.1115]  # m, centre of the opening
    width: 0.0242          # m, opening width
    wall_angle_deg: 71.2  # deg from +x1
    wall_length: 0.24     # m, whole wall incl. the opening
  - name: "D"
    centre: [0.3069, 0.1912]  # m, centre of the opening
    width: 0.0202          # m, opening width
    wall_angle_deg: -11.0  # deg from +x1
    wall_length: 0.26     # m, whole wall incl. the opening
