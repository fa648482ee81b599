# A block leaning on another of another colour (the first pair of
# leaning_two_pairs_of_touching_blocks.yaml, settled there): a white X1-Y1-Z2 leaning on a
# light-blue X2-Y2-Z2 lying on its side.
kind: towers
seed: 101
settled: true
blocks:
- class: X2-Y2-Z2
  posture: side_x+
  position: [0.35558904583604034, 0.7666387799333464, 0.8975249204852396]
  quat: [0.6475886689773354, 0.2826673473048465, 0.6489750273906608, -0.2820629369539624]
  rgba: [0.3, 0.7, 0.95, 1.0]
- class: X1-Y1-Z2
  posture: leaning
  position: [0.39601569076913845, 0.7218635428343274, 0.9083909764419571]
  quat: [0.17870819813544048, 0.8223700414666643, -0.35386230296320537, 0.408108276513572]
  rgba: [0.92, 0.92, 0.9, 1.0]
  leans_on: 0
