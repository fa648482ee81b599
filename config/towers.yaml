# Task A3: five blocks, classes may repeat, lying in any posture; the blocks of a class are
# stacked into a tower at its place.
seed: 0
ik: {solver: qp}
scene:
  postures: [upright, side, upside_down, end]
  n_blocks: 5
task:
  kind: towers
