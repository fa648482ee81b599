# A two-block castle column (an X2-Y2-Z2 keep, an X1-Y1-Z2 on it) on a table that also holds
# two blocks the design does not use (an X1-Y3-Z2 and an X1-Y2-Z1): the supervisor is told
# the design only, not what else lies on the table.  Hand-made; upright blocks.
kind: castle
blocks:
  - {class: X2-Y2-Z2, posture: upright, xy: [0.30, 0.62], yaw: 0.3}
  - {class: X1-Y1-Z2, posture: upright, xy: [0.45, 0.70], yaw: -0.4}
  - {class: X1-Y3-Z2, posture: upright, xy: [0.22, 0.45], yaw: 1.2}
  - {class: X1-Y2-Z1, posture: upright, xy: [0.60, 0.58], yaw: 0.8}
