# qpcastle run configuration: the castle task (A4) among blocks leaning on others and lying on
# others (heaps), as the course assignment has them.  The gatehouse of config/castle.yaml.
# python -m qpcastle run --config config/castle_leaning.yaml
# Units: m; angles in degrees where the name ends in _deg.  Unknown keys are errors.
seed: 0
workcell: config/workcell.yaml     # table, box, mount, zones
robot: config/robot.yaml           # URDF, acceleration and jerk limits
sim: config/sim.yaml               # physics, servos, gripper, camera
traj: config/traj.yaml             # path sampling, timing
ik:
  solver: qp                       # qp (mink, keep-outs) or dls (the report's)
  config: config/ik.yaml
perception:
  detector: true                   # the shipped weights; false: geometric-only mode
  depth_noise: true
scene:
  # Generated from the seed: exactly the design's blocks, scattered in any posture, some
  # leaning on others, some lying on others.
  postures: [upright, side, upside_down, end, leaning, heap]
  distractors: 0
task:
  kind: castle
  # A gatehouse: two columns of two X1-Y1-Z2, an X1-Y4-Z2 lintel across them, a rounded
  # X1-Y2-Z2-TWINFILLET on top, and a square X2-Y2-Z2 keep on each side (not the
  # X2-Y2-Z2-FILLET: lying on its rounded side it is neither seen nor turned reliably yet).
  # x, y: the block's centre; z: its bottom above the table top (body heights 37.5 mm);
  # every block on the 32 mm grid of the studs below it.
  design:
    - {class: X2-Y2-Z2,            x: 0.640, y: 0.620, z: 0.0,    yaw_deg: 0}
    - {class: X2-Y2-Z2,            x: 0.920, y: 0.620, z: 0.0,    yaw_deg: 0}
    - {class: X1-Y1-Z2,            x: 0.732, y: 0.620, z: 0.0,    yaw_deg: 0}
    - {class: X1-Y1-Z2,            x: 0.828, y: 0.620, z: 0.0,    yaw_deg: 0}
    - {class: X1-Y1-Z2,            x: 0.732, y: 0.620, z: 0.0375, yaw_deg: 0}
    - {class: X1-Y1-Z2,            x: 0.828, y: 0.620, z: 0.0375, yaw_deg: 0}
    - {class: X1-Y4-Z2,            x: 0.780, y: 0.620, z: 0.075,  yaw_deg: 90}
    - {class: X1-Y2-Z2-TWINFILLET, x: 0.780, y: 0.620, z: 0.1125, yaw_deg: 90}
supervisor:
  max_attempts: 5                  # grasp / place tries per block
  max_turns: 6                     # re-orientation turns per block
  verify_pos_mm: 4.0               # the camera must see each placed block this close ...
  verify_yaw_deg: 4.0              # ... and this well aligned (scoring: 5 mm, 5 deg)
  recovery:                        # the recovery policies' budgets, per block
    searches: 2                    # moves of a block searched for among unread segments
    slides: 1                      # pushes of a block by the box away from it
    box_carries: 1                 # tilted carries of an upright block by the box, no grasp
    tip_pushes: 2                  # tip-over pushes, then turns
    reach_moves: 2                 # relocations to where its turn is in reach
