# Simulation settings (qpcastle.sim.settings).  SI units: m, kg, s, N, N·m, rad.
timestep: 0.002             # physics step (s)
integrator: implicitfast
# Friction grasps that hold (facts.md 6): elliptic cones, impratio 10, a few noslip iterations.
cone: elliptic
impratio: 10.0
noslip_iterations: 3
solver_iterations: 50
control_rate_hz: 500.0      # the executor streams the trajectory at this rate
sleep: false                # MuJoCo island sleeping of bodies at rest (faster with many blocks)
arm:
  # PD servo per joint + torque feed-forward, total torque within the UR5's limits.
  kp: [20000.0, 20000.0, 12000.0, 4000.0, 4000.0, 2000.0]   # N·m/rad
  kv: [400.0, 400.0, 240.0, 80.0, 80.0, 40.0]               # N·m·s/rad
  torque_limit: [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]     # N·m
  armature: [0.1, 0.1, 0.1, 0.05, 0.05, 0.05]               # reflected rotor inertia, kg·m²
  damping: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]                   # viscous joint friction, N·m·s/rad
  gravcomp: true              # the controller compensates the weight of the arm and gripper
  feedforward: inverse_dynamics   # or velocity, none
gripper:
  open_width: 0.090           # m, between the pad faces
  max_force: 15.0             # N, squeeze force of each pad
  kp: 2000.0                  # N/m
  kv: 40.0                    # N·s/m
  speed: 0.15                 # m/s, rate of the width setpoint
  finger_mass: 0.05           # kg each
  armature: 0.05              # kg, reflected drive inertia per finger
  pad_size: [0.004, 0.022, 0.024]       # thickness, width, height (m)
  pad_friction: [1.2, 0.005, 0.0001]    # sliding, torsional (m), rolling (m)
  pad_condim: 6
  # Direct contact stiffness and damping (negative): see qpcastle/sim/gripper.py for why.
  pad_solref: [-122500.0, -700.0]
  finger_thickness: 0.008
  width_tol: 0.0001           # move_gripper: done when the width changes less than this (m)
  settle_window_s: 0.05       # ... over this window (s)
  holding_min_width: 0.003    # is_holding: closed wider than this (m)
camera:
  name: rgbd
  position: [-0.40, 0.475, 1.45]   # the ZED2 left lens (m, world)
  yaw: 0.0                    # looking along +x ...
  pitch: 0.5235987755982988   # ... pitched 30 degrees down (rad)
  width: 1280                 # 1920 x 1080 also available
  height: 720
  hfov: 1.7633                # horizontal field of view (rad)
  near: 0.02
  far: 10.0
  rate_hz: 15.0
protective_stop:
  # The controller halts a motion where the arm is when the arm or the fingers are pushed off it.
  tcp_err_mm: 1.5             # tcp tracking error (mm); free moves lag by 0.3 mm at most
  contact_tcp_err_mm: 10.0    # ... in a contact move: tip-over pushes lag by up to 4.5 mm
  finger_push_mm: 6.0         # pads pushed open or in past their setpoint (mm)
  back_s: 0.05                # stopped, the arm backs to where it was this long before ...
  release_s: 0.15             # ... in this long (s)
