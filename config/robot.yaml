# The UR5 as qpcastle drives it.  Kinematics, position and speed limits come from the URDF.
urdf: assets/urdf/ur5.urdf
tcp_frame: tcp
# Chosen limits (facts.md gives none): every joint, rad/s^2 and rad/s^3.  At these the servos
# of the simulated UR5 (config/sim.yaml) used at most 75 % of their torque limits over whole
# towers and castle runs (seed 100; at 8 and 80 those runs took 36-41 % longer); the grasp suite
# (benchmarks/grasp_suite.py) measures the slip of held blocks at these limits.
acceleration_limit: [18.0, 18.0, 18.0, 18.0, 18.0, 18.0]
jerk_limit: [400.0, 400.0, 400.0, 400.0, 400.0, 400.0]
control_rate_hz: 500.0
