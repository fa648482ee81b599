# A2 (one block per class): an upright X1-Y2-Z2-CHAMFER lying along the camera's view, its
# slope turned away from the camera (its shaped -y end toward +x) and hidden behind its own
# full-height end and stud, so that the camera sees what an X1-Y1-Z2 shows; a real X1-Y1-Z2
# stands elsewhere.  Hand-made.
kind: per_class
blocks:
  - {class: X1-Y2-Z2-CHAMFER, posture: upright, xy: [0.62, 0.47], yaw: 1.5708}
  - {class: X1-Y1-Z2, posture: upright, xy: [0.30, 0.62], yaw: 0.3}
  - {class: X2-Y2-Z2, posture: upright, xy: [0.36, 0.42], yaw: 0.2}
