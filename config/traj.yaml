# Trajectory settings (qpcastle.traj.settings).  Metres, radians, seconds.
path:
  step_pos: 0.005       # arc-length sampling step of Cartesian paths (m)
  step_ang: 0.05        # and of their orientation (rad)
  angle_weight: 0.1     # metres per radian in the path parameter s
  bezier_lift: 0.25     # Bezier control points lifted above start and end (m)
  # A transfer tries these lower lifts first (m) and keeps the first whose curve holds the
  # gripper and what it carries obstacle_clearance (m) above every block the supervisor knows of
  # (qpcastle/supervisor/clearance.py)
  low_lifts: [0.08, 0.12, 0.16, 0.20]
  obstacle_clearance: 0.025
  # A block put onto blocks lands on a vertical line this long (m), at its final orientation,
  # and one picked off blocks rises on one: its cells take the 19.5 mm studs below straight
  landing: 0.025
  # An iterative IK (QP, DLS) steps on each path sample until it is this close (m, rad)
  track_tol: [1.0e-4, 1.0e-4]
constant_speed:
  # The seed report's law: t_i = t_{i-1} + max|dq_i| / v
  v_transfer: 2.0
  v_approach: 0.5
  v_landing: 0.3
ruckig:
  control_rate_hz: 500.0
  # ruckig_path keeps the shortest verified of: TOPP (accelerations x each scale) smoothed by a
  # moving average of the path speed over each width, and constant-limit ruckig profiles (the
  # path's limits at each quantile); widths in units of the acceleration ramp time
  # tau = max_j a_j / J_j (0.045 s at config/robot.yaml's 18 rad/s^2 and 400 rad/s^3)
  method: best            # best | topp_smoothed | uniform
  smoothing_widths: [1.0, 1.33, 2.0]
  topp_acceleration_scales: [1.0]
  uniform_quantiles: [0.0, 0.5]
  # a candidate over a limit is slowed where it is (local time warps, each reaching warp_width
  # around the excess) before it is stretched as a whole
  warps: 8
  warp_width: 1.0
  # grid in s: points per path sample interval, clipped
  grid_per_sample: 2
  grid_min: 200
  grid_max: 1000
