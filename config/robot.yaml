# The UR5 as qpcastle drives it.  Kinematics, position and speed limits come from the URDF.
urdf: assets/urdf/ur5.urdf
tcp_frame: tcp
# Chosen limits (facts.md gives none): every joint, rad/s^2 and rad/s^3.
acceleration_limit: [8.0, 8.0, 8.0, 8.0, 8.0, 8.0]
jerk_limit: [80.0, 80.0, 80.0, 80.0, 80.0, 80.0]
control_rate_hz: 500.0
