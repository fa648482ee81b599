# An upright X1-Y1-Z2 whose near face is 15 mm from the electronics box (its far side is at
# y = 0.155): no vertical grasp keeps the housing off the box.  Hand-made.
kind: single
blocks:
  - {class: X1-Y1-Z2, posture: upright, xy: [0.20, 0.186], yaw: 0.0}
