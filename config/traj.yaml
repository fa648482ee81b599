# Trajectory settings (qpcastle.traj.settings).  Metres, radians, seconds.
path:
  step_pos: 0.005       # arc-length sampling step of Cartesian paths (m)
  step_ang: 0.05        # and of their orientation (rad)
  angle_weight: 0.1     # metres per radian in the path parameter s
  bezier_lift: 0.25     # Bezier control points lifted above start and end (m)
constant_speed:
  # The seed report's law: t_i = t_{i-1} + max|dq_i| / v
  v_transfer: 2.0
  v_approach: 0.5
  v_landing: 0.3
ruckig:
  control_rate_hz: 500.0
