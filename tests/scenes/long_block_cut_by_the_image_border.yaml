# A lying X1-Y4-Z2 pointing at the camera near the table's near edge, seen by a camera tilted
# up until the image's bottom border cuts it in half (the test tilts the camera); an upright
# X1-Y1-Z2 stands in full view.  Hand-made.
kind: castle
blocks:
  - {class: X1-Y4-Z2, posture: side_x+, xy: [0.11, 0.45], yaw: 1.5708}
  - {class: X1-Y1-Z2, posture: upright, xy: [0.45, 0.62], yaw: 0.2}
