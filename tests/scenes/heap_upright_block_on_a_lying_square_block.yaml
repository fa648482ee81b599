# A heap of two (hand-made): an X1-Y2-Z2 standing upright on an X2-Y2-Z2 that lies on its
# side (its top 63 mm above the table), and an X1-Y1-Z2 upright on the table beside them.
# Table top at z = 0.866 m; the upper block's origin (its bottom) on the lower one's top.
kind: towers
blocks:
  - {class: X2-Y2-Z2, posture: side_x+, xy: [0.36, 0.46], yaw: 0.4}
  - {class: X1-Y2-Z2, position: [0.36, 0.46, 0.930], rpy: [0.0, 0.0, 0.4], rests_on: 0}
  - {class: X1-Y1-Z2, posture: upright, xy: [0.22, 0.62], yaw: -0.3}
