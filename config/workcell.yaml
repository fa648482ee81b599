# The workcell of facts.md section 2. World frame: origin at a table corner, z up, metres.
mount:
  # Ceiling mount of the UR5's base_link: upside down (a rotation of pi about world x).
  position: [0.50, 0.35, 1.80]
  rpy: [3.141592653589793, 0.0, 0.0]
table:
  # Table top: x in [0, 1], y in [0, 0.8], top surface at z = 0.866.
  min_xy: [0.0, 0.0]
  max_xy: [1.0, 0.8]
  top_z: 0.866
  thickness: 0.04
box:
  # Electronics box on the table.
  center: [0.50, 0.08, 0.94]
  size: [1.0, 0.15, 0.15]
zones:
  # Radii about the shoulder axis (the vertical line through the mount), metres.
  r_unreachable: 0.15     # blocks are never spawned or placed inside this radius
  r_vertical_only: 0.30   # inside: approach only with the gripper vertical
  r_relocate_min: 0.40    # a block relocated out of the inner zone lands at least this far out
