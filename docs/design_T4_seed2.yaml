tier: T4
seed: 2
design:
  - {class: X1-Y2-Z1, x: 0.8800, y: 0.6720, z: 0.0000, yaw_deg: 90}
  - {class: X1-Y4-Z1, x: 0.6240, y: 0.7360, z: 0.0000, yaw_deg: 90}
  - {class: X2-Y2-Z2-FILLET, x: 0.7520, y: 0.6240, z: 0.0000, yaw_deg: 0}
  - {class: X1-Y1-Z2, x: 0.8000, y: 0.6720, z: 0.0000, yaw_deg: 90}
  - {class: X1-Y3-Z2-FILLET, x: 0.6400, y: 0.5760, z: 0.0000, yaw_deg: 90}
  - {class: X1-Y4-Z1, x: 0.6560, y: 0.6720, z: 0.0000, yaw_deg: 90}
  - {class: X1-Y4-Z2, x: 0.8800, y: 0.6720, z: 0.0185, yaw_deg: 90}
  - {class: X1-Y2-Z1, x: 0.6240, y: 0.7360, z: 0.0185, yaw_deg: 90}
  - {class: X1-Y2-Z2-CHAMFER, x: 0.6880, y: 0.7360, z: 0.0185, yaw_deg: 90}
  - {class: X1-Y4-Z1, x: 0.6240, y: 0.6720, z: 0.0185, yaw_deg: 90}
  - {class: X1-Y2-Z1, x: 0.6240, y: 0.7360, z: 0.0370, yaw_deg: 90}
  - {class: X1-Y2-Z2-CHAMFER, x: 0.9280, y: 0.6560, z: 0.0560, yaw_deg: 0}
  - {class: X1-Y2-Z2, x: 0.8800, y: 0.6720, z: 0.0560, yaw_deg: 90}
  - {class: X1-Y1-Z2, x: 0.8320, y: 0.6720, z: 0.0560, yaw_deg: 90}
  - {class: X1-Y4-Z1, x: 0.8480, y: 0.6720, z: 0.0935, yaw_deg: 90}
  - {class: X1-Y3-Z2-FILLET, x: 0.8320, y: 0.6720, z: 0.1120, yaw_deg: 0}
  - {class: X1-Y2-Z1, x: 0.8800, y: 0.6720, z: 0.1120, yaw_deg: 90}
  - {class: X1-Y2-Z2, x: 0.8800, y: 0.6720, z: 0.1305, yaw_deg: 90}
  - {class: X1-Y2-Z2-TWINFILLET, x: 0.8800, y: 0.6720, z: 0.1680, yaw_deg: 90}
