# Layout v03 of task two-gaps-far (two-gaps-far.yaml), made by:
#   rlfd layouts two-gaps-far.yaml --seed 1313 --shift 0.04 --rotate 20 --resize 0.4  (variant 3, drawn from default_rng([1313, 3]))
# Only the gaps' centres, wall angles and widths differ from the base task.
# Lengths in m, angles in deg, times in s.
task_id: "two-gaps-far-v03"
description: "Layout v03 of two-gaps-far: C moved +34.8 mm along the path and +29.7 mm across, wall turned +12.5 deg, opening +3.0%; D moved -11.0 mm along the path and +7.6 mm across, wall turned -11.1 deg, opening -8.0%."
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
    centre: [0.1648, 0.1497]  # m, centre of the opening
    width: 0.0412          # m, opening width
    wall_angle_deg: 102.5  # deg from +x1
    wall_length: 0.24     # m, whole wall incl. the opening
  - name: "D"
    centre: [0.3076, 0.169]  # m, centre of the opening
    width: 0.023          # m, opening width
    wall_angle_deg: -11.1  # deg from +x1
    wall_length: 0.26     # m, whole wall incl. the opening
