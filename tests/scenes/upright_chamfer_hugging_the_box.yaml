# An upright X1-Y2-Z2-CHAMFER, its long side along the box and 15 mm from it (the box's far
# side is at y = 0.155): every vertical grasp brings the gripper's housing nearer the box
# than the arm keeps.  Hand-made.
kind: single
blocks:
  - {class: X1-Y2-Z2-CHAMFER, posture: upright, xy: [0.336, 0.186], yaw: 1.5708}
