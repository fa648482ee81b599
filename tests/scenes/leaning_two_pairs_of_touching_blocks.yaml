# Two blocks leaning on others, of other colours (generated: the leaning kind of
# benchmarks/perception_eval.py, seed 101, settled; four of its eight blocks kept): a white
# X1-Y1-Z2 leaning on a light-blue X2-Y2-Z2 lying on its side (blocks 1, 0), and a white
# X1-Y2-Z2-TWINFILLET leaning on a green X1-Y1-Z2 lying on its end (blocks 3, 2).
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
- class: X1-Y1-Z2
  posture: end_y-
  position: [0.8184652288765825, 0.3880863286740379, 0.8814821605357593]
  quat: [0.7040764850633219, 0.7038053263390216, -0.06680272497277355, -0.06687123248388088]
  rgba: [0.08, 0.58, 0.2, 1.0]
- class: X1-Y2-Z2-TWINFILLET
  posture: leaning
  position: [0.794329997953679, 0.2848278058476841, 0.8794623408182191]
  quat: [0.5492138449250155, -0.3906808924685468, -0.3230392182015411, -0.6643630455604812]
  rgba: [0.92, 0.92, 0.9, 1.0]
  leans_on: 2
