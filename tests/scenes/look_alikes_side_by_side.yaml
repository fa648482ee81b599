# The same-size look-alikes side by side, upright, each beside the classes it is confused with:
# X1-Y2-Z2, its chamfer and twin fillet variants 50 mm apart (19 mm gaps), the chamfer's slope
# toward the camera; X1-Y3-Z2 and its fillet variant 55 mm apart across their long sides, the
# fillet turned away; X2-Y2-Z2 and its fillet variant.  Hand-made.
kind: per_class
blocks:
  - {class: X1-Y2-Z2, posture: upright, xy: [0.14, 0.30], yaw: 0.0}
  - {class: X1-Y2-Z2-CHAMFER, posture: upright, xy: [0.19, 0.30], yaw: 1.5708}
  - {class: X1-Y2-Z2-TWINFILLET, posture: upright, xy: [0.24, 0.30], yaw: 0.0}
  - {class: X1-Y3-Z2, posture: upright, xy: [0.25, 0.55], yaw: 1.5708}
  - {class: X1-Y3-Z2-FILLET, posture: upright, xy: [0.25, 0.605], yaw: -1.5708}
  - {class: X2-Y2-Z2, posture: upright, xy: [0.74, 0.30], yaw: 0.3}
  - {class: X2-Y2-Z2-FILLET, posture: upright, xy: [0.84, 0.30], yaw: -0.5}
