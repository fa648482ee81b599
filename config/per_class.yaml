# Task A2: five upright blocks of distinct classes, each to its class's place.
seed: 0
ik: {solver: qp}
scene:
  postures: [upright]
  n_blocks: 5
task:
  kind: per_class
