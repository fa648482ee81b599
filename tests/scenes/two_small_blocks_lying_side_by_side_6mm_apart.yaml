# Two X1-Y1-Z2 lying on their sides 6 mm apart, the second's y face toward the first's: the
# pads of every grasp of either, opened 24 mm wider than the block, would come down on the
# other (the geometry of an incident on a development castle scene, moved elsewhere on the
# table, farther from the box and the table's edge).
kind: towers
seed: 0
settled: false
blocks:
- class: X1-Y1-Z2
  posture: side_x+
  position: [0.3361748, 0.5264469, 0.88149854]
  quat: [0.59680168, 0.37895806, 0.59741411, -0.37856958]
  rgba: [0.8, 0.08, 0.08, 1.0]
- class: X1-Y1-Z2
  posture: side_x-
  position: [0.2986367, 0.53270355, 0.88149854]
  quat: [0.37859526, 0.5973978, -0.37898377, 0.59678538]
  rgba: [0.5, 0.18, 0.62, 1.0]
