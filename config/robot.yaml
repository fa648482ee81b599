# The UR5 as qpcastle drives it.  Kinematics, position and speed limits come from the URDF.
urdf: assets/urdf/ur5.urdf
tcp_frame: tcp
# Chosen limits (facts.md gives none): every joint, rad/s^2 and rad/s^3.  High enough that a
# build is not paced by them (at 8 and 80 a towers and a castle run took 36-41 % longer), low
# enough that the servos of the simulated UR5 (config/sim.yaml) stay within their torques (at
# most 75 % of the limits over a whole towers and a whole castle run) and held blocks do not
# slip (benchmarks/grasp_suite.py measures the slip at these limits).
acceleration_limit: [18.0, 18.0, 18.0, 18.0, 18.0, 18.0]
jerk_limit: [400.0, 400.0, 400.0, 400.0, 400.0, 400.0]
control_rate_hz: 500.0
