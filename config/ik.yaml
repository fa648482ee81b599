# IK solver settings (qpcastle.ik.settings).  Lengths in metres, angles in radians.
dls:
  # The seed report's differential IK (facts.md section 5).
  gain: 1.0
  sigma_min: 0.001          # J^-1 when the smallest singular value is at least this
  damping: 0.04             # else damped least squares with k = 0.04
  max_step: 0.032           # the step is scaled so that max |dq| <= 0.032 rad
  tol_intermediate: 0.005   # stop when the Frobenius norm of the change of FK pose is below
  tol_final: 0.001
  max_iterations: 2000
qp:
  solver: daqp
  position_cost: 1.0
  orientation_cost: 1.0
  posture_cost: 0.001
  damping: 1.0e-6
  gain: 1.0
  velocity_scale: 1.0       # fraction of the URDF speed limits allowed per step
  collision_min_distance: 0.01
  collision_detection_distance: 0.10
  collision_gain: 0.5       # the gap above collision_min_distance may shrink by half per step
  tcp_probe_radius: 0.005   # sphere at the tcp kept off the table and the box; 0 disables it
  tol_position: 1.0e-5      # success of solve (and of a step): position error below (m)
  tol_orientation: 1.0e-5   # ... and orientation error below (rad)
  max_iterations: 100       # QP steps per solve
  solve_dt: 0.1             # virtual duration of a solve step (s): speed limit x 0.1 rad per step
keepout:
  r_shoulder: 0.15          # wrist centre at least this far from the axis of joint 1
  eps_wrist: 0.10           # |sin q5| >= eps_wrist
  eps_elbow: 0.10           # |sin q3| >= eps_elbow
  gain: 0.5                 # barrier gain gamma: h(q + dq) >= (1 - gamma) h(q)
