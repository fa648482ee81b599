# A row of castle11's design (hand-made): a flat X1-Y4-Z1 plate upright on the table and,
# standing on its studs, an X1-Y2-Z2 and an X1-Y2-Z2-CHAMFER side by side (their bottoms on
# the plate's body top, 18.5 mm above the table), covering most of the plate.
# Table top at z = 0.866 m.
kind: castle
blocks:
  - {class: X1-Y4-Z1, posture: upright, xy: [0.780, 0.540], yaw: 1.5707963, rgba: [0.08, 0.30, 0.80, 1.0]}
  - {class: X1-Y2-Z2, position: [0.748, 0.540, 0.8845], rpy: [0.0, 0.0, 1.5707963], rests_on: 0, rgba: [0.80, 0.08, 0.08, 1.0]}
  - {class: X1-Y2-Z2-CHAMFER, position: [0.812, 0.540, 0.8845], rpy: [0.0, 0.0, 1.5707963], rests_on: 0, rgba: [0.95, 0.78, 0.08, 1.0]}
