# Task A1: one upright block to its class's place on the final stand.
seed: 0
ik: {solver: qp}
scene:
  postures: [upright]
task:
  kind: single
