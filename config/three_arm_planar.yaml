# Three planar arms (3 revolute links each) carrying a triangular steel plate, 120 deg apart.
# Shows r = 3: the grasp matrix W is 3 x 9, V spans the 6-D space of internal wrenches.
name: three_arm_planar
workspace: planar
gravity: [0.0, 0.0, -9.81]      # horizontal plane, as in the paper's example
density: 7850.0
payload: object
grasps: midpoint                # object centre at the mean of the three end effectors at t = 0
arms:
  - name: arm1
    base: {xyz: [0.0, 1.2, 0.0]}
    links:
      - {length: 0.5, box: [0.5, 0.04, 0.04]}
      - {length: 0.5, box: [0.5, 0.04, 0.04]}
      - {length: 0.1, box: [0.1, 0.04, 0.04]}
    motors:
      - {stall_torque: 6.0, no_load_speed: 5.0}
      - {stall_torque: 4.0, no_load_speed: 5.0}
      - {stall_torque: 2.0, no_load_speed: 5.0}
    initial_positions_deg: [-64.158067237, -51.683865526, 385.841932763]
    constant_torques: [0.3, 0.0, 0.0]
  - name: arm2
    base: {xyz: [-1.039230484541, -0.6, 0.0]}
    links:
      - {length: 0.5, box: [0.5, 0.04, 0.04]}
      - {length: 0.5, box: [0.5, 0.04, 0.04]}
      - {length: 0.1, box: [0.1, 0.04, 0.04]}
    motors:
      - {stall_torque: 6.0, no_load_speed: 5.0}
      - {stall_torque: 4.0, no_load_speed: 5.0}
      - {stall_torque: 2.0, no_load_speed: 5.0}
    initial_positions_deg: [55.841932763, -51.683865526, 385.841932763]
    constant_torques: [0.0, 0.0, 0.0]
  - name: arm3
    base: {xyz: [1.039230484541, -0.6, 0.0]}
    links:
      - {length: 0.5, box: [0.5, 0.04, 0.04]}
      - {length: 0.5, box: [0.5, 0.04, 0.04]}
      - {length: 0.1, box: [0.1, 0.04, 0.04]}
    motors:
      - {stall_torque: 6.0, no_load_speed: 5.0}
      - {stall_torque: 4.0, no_load_speed: 5.0}
      - {stall_torque: 2.0, no_load_speed: 5.0}
    initial_positions_deg: [175.841932763, -51.683865526, 385.841932763]
    constant_torques: [-0.2, 0.0, 0.0]
object:
  # a plate spanning the three grasp points (radius 0.2 m): modelled as a 0.35 x 0.35 x 0.01 m box
  box: [0.35, 0.35, 0.01]
notes:
  object: "triangular plate approximated by a square box of similar inertia"
