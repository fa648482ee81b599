# qpcastle run configuration: a castle of all 11 block classes (A4).
# python -m qpcastle run --config config/castle11.yaml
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
  # Generated from the seed: exactly the design's blocks, scattered in any posture.
  postures: [upright, side, upside_down, end]
  distractors: 0
task:
  kind: castle
  # Every class of the set, 14 blocks in two rows on the final stand.  Back row (y 0.620): the
  # gatehouse of castle.yaml with a rounded X2-Y2-Z2-FILLET keep on the right.  Front row
  # (y 0.540): a flat X1-Y4-Z1 plate carrying an X1-Y2-Z2 and a sloped X1-Y2-Z2-CHAMFER, a
  # flat X1-Y2-Z1 at its left, an X1-Y3-Z2 with a rounded X1-Y3-Z2-FILLET on it at its right.
  # x, y: the block's centre; z: its bottom above the table top (body heights 37.5 mm and
  # 18.5 mm); every block on the 32 mm grid of the studs below it.
  design:
    - {class: X2-Y2-Z2,            x: 0.640, y: 0.620, z: 0.0,    yaw_deg: 0}
    - {class: X2-Y2-Z2-FILLET,     x: 0.920, y: 0.620, z: 0.0,    yaw_deg: 0}
    - {class: X1-Y1-Z2,            x: 0.732, y: 0.620, z: 0.0,    yaw_deg: 0}
    - {class: X1-Y1-Z2,            x: 0.828, y: 0.620, z: 0.0,    yaw_deg: 0}
    - {class: X1-Y1-Z2,            x: 0.732, y: 0.620, z: 0.0375, yaw_deg: 0}
    - {class: X1-Y1-Z2,            x: 0.828, y: 0.620, z: 0.0375, yaw_deg: 0}
    - {class: X1-Y4-Z2,            x: 0.780, y: 0.620, z: 0.075,  yaw_deg: 90}
    - {class: X1-Y2-Z2-TWINFILLET, x: 0.780, y: 0.620, z: 0.1125, yaw_deg: 90}
    - {class: X1-Y4-Z1,            x: 0.780, y: 0.540, z: 0.0,    yaw_deg: 90}
    - {class: X1-Y2-Z2,            x: 0.748, y: 0.540, z: 0.0185, yaw_deg: 90}
    - {class: X1-Y2-Z2-CHAMFER,    x: 0.812, y: 0.540, z: 0.0185, yaw_deg: 90}
    - {class: X1-Y2-Z1,            x: 0.655, y: 0.540, z: 0.0,    yaw_deg: 90}
    - {class: X1-Y3-Z2,            x: 0.900, y: 0.540, z: 0.0,    yaw_deg: 90}
    - {class: X1-Y3-Z2-FILLET,     x: 0.900, y: 0.540, z: 0.0375, yaw_deg: 90}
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
