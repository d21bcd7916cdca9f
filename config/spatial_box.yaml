# Two spatial 6-joint arms (an anthropomorphic shoulder-elbow-wrist chain) carrying a box in 3-D.
# Task space is 6-D (forces and moments); gravity acts along -z and the arms must hold the box.
name: spatial_two_six_joint_arms
workspace: spatial
gravity: [0.0, 0.0, -9.81]
density: 2700.0                 # aluminium links
payload: object
grasps: midpoint                # box centre midway between the two end effectors at t = 0
arms:
  - name: left
    base: {xyz: [0.0, 0.35, 0.0]}
    links:
      # joint origin (in the previous link frame), axis (in the joint frame), box shape along the link
      - {origin: {xyz: [0.0, 0.0, 0.30]}, axis: [0, 0, 1], box: [0.08, 0.08, 0.10], com: [0.0, 0.0, 0.0]}
      - {origin: {xyz: [0.0, 0.0, 0.05]}, axis: [0, 1, 0], box: [0.06, 0.06, 0.40], com: [0.0, 0.0, 0.20]}
      - {origin: {xyz: [0.0, 0.0, 0.40]}, axis: [0, 1, 0], box: [0.05, 0.05, 0.35], com: [0.0, 0.0, 0.175]}
      - {origin: {xyz: [0.0, 0.0, 0.35]}, axis: [0, 0, 1], box: [0.04, 0.04, 0.06], com: [0.0, 0.0, 0.03]}
      - {origin: {xyz: [0.0, 0.0, 0.06]}, axis: [0, 1, 0], box: [0.04, 0.04, 0.06], com: [0.0, 0.0, 0.03]}
      - {origin: {xyz: [0.0, 0.0, 0.06]}, axis: [0, 0, 1], box: [0.04, 0.04, 0.04], com: [0.0, 0.0, 0.02]}
    tool: {xyz: [0.0, 0.0, 0.05]}
    motors:
      - {stall_torque: 120.0, no_load_speed: 3.0}
      - {stall_torque: 120.0, no_load_speed: 3.0}
      - {stall_torque: 60.0, no_load_speed: 3.0}
      - {stall_torque: 20.0, no_load_speed: 4.0}
      - {stall_torque: 20.0, no_load_speed: 4.0}
      - {stall_torque: 10.0, no_load_speed: 4.0}
    initial_positions_deg: [-20.0, 40.0, 70.0, 10.0, -30.0, 15.0]
  - name: right
    base: {xyz: [0.0, -0.35, 0.0]}
    links:
      - {origin: {xyz: [0.0, 0.0, 0.30]}, axis: [0, 0, 1], box: [0.08, 0.08, 0.10], com: [0.0, 0.0, 0.0]}
      - {origin: {xyz: [0.0, 0.0, 0.05]}, axis: [0, 1, 0], box: [0.06, 0.06, 0.40], com: [0.0, 0.0, 0.20]}
      - {origin: {xyz: [0.0, 0.0, 0.40]}, axis: [0, 1, 0], box: [0.05, 0.05, 0.35], com: [0.0, 0.0, 0.175]}
      - {origin: {xyz: [0.0, 0.0, 0.35]}, axis: [0, 0, 1], box: [0.04, 0.04, 0.06], com: [0.0, 0.0, 0.03]}
      - {origin: {xyz: [0.0, 0.0, 0.06]}, axis: [0, 1, 0], box: [0.04, 0.04, 0.06], com: [0.0, 0.0, 0.03]}
      - {origin: {xyz: [0.0, 0.0, 0.06]}, axis: [0, 0, 1], box: [0.04, 0.04, 0.04], com: [0.0, 0.0, 0.02]}
    tool: {xyz: [0.0, 0.0, 0.05]}
    motors:
      - {stall_torque: 120.0, no_load_speed: 3.0}
      - {stall_torque: 120.0, no_load_speed: 3.0}
      - {stall_torque: 60.0, no_load_speed: 3.0}
      - {stall_torque: 20.0, no_load_speed: 4.0}
      - {stall_torque: 20.0, no_load_speed: 4.0}
      - {stall_torque: 10.0, no_load_speed: 4.0}
    initial_positions_deg: [20.0, 40.0, 70.0, -10.0, -30.0, -15.0]
object:
  box: [0.2, 0.168, 0.15]       # m, spanning the two tool flanges (0.168 m apart at t = 0)
  density: 500.0                # a wooden box: 2.5 kg
notes:
  arms: "shoulder yaw, shoulder pitch, elbow pitch, wrist yaw-pitch-yaw; the box is held between the tool flanges"
