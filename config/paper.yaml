# The paper's example (Hajiabadi, Fathollahi Dehkordi, Habibnejad Korayem, section 3):
# two identical planar arms of three revolute links each, holding a 0.4 m steel bar.
# See ../docs or README "Reproducing the paper" for every choice written out below.
name: paper_two_planar_arms
workspace: planar            # task space x, y, theta_z (d = 3)

# Documented choice 1 - gravity. The paper does not say how the plane is oriented.
# With 0.55 N m motors and 7.5 kg links, in-plane gravity could not be held at all
# (about 40 N m at joint 1), so the reported capacities imply a horizontal plane:
# gravity along -z, borne by the joint bearings, doing no work in the plane.
gravity: [0.0, 0.0, -9.81]

density: 7850.0              # kg/m^3, steel: links and object

# Documented choice 2 - payload. "payload" for the capacity is the object's own mass,
# geometry fixed (its inertia scales with the mass); 'point' would add a point mass at C.
payload: object

arms:
  - name: arm1
    base: {xyz: [0.0, 0.0, 0.0]}
    joints: [arm1_joint1, arm1_joint2, arm1_joint3]
    links:                     # uniform bars 0.04 x 0.04 m, x along the link, COM at mid-length
      - {length: 0.6,  box: [0.6, 0.04, 0.04]}
      - {length: 0.6,  box: [0.6, 0.04, 0.04]}
      - {length: 0.05, box: [0.05, 0.04, 0.04]}
    motors:
      - {stall_torque: 0.55, no_load_speed: 5.85}
      - {stall_torque: 0.96, no_load_speed: 3.0}
      - {stall_torque: 0.96, no_load_speed: 3.0}
    initial_positions_deg: [90.0, 303.56, 326.44]   # absolute link angles 90, 33.56, 0
    constant_torques: [0.5, -0.02, 0.0]              # N m, Table 1
    # the object's centre is 0.2 m ahead of the tip, object frame aligned with the world
    grasp: {xyz: [0.2, 0.0, 0.0]}
  - name: arm2
    # Documented choice 3 - base distance. 33.56 deg is arccos(5/6) = 33.5573 deg rounded.
    # With the angles as printed the loop closes exactly only for the base distance
    #   b = 2 (0.6 cos(33.56 deg) + 0.05) + 0.4 = 1.4999688534612199 m
    # (with b = 1.5 m the printed angles leave a 3.1e-5 m gap). We keep the printed angles
    # and this b, so the loop closes to machine precision.
    base: {xyz: [1.4999688534612199, 0.0, 0.0]}
    joints: [arm2_joint1, arm2_joint2, arm2_joint3]
    links:
      - {length: 0.6,  box: [0.6, 0.04, 0.04]}
      - {length: 0.6,  box: [0.6, 0.04, 0.04]}
      - {length: 0.05, box: [0.05, 0.04, 0.04]}
    motors:
      - {stall_torque: 0.55, no_load_speed: 5.85}
      - {stall_torque: 0.96, no_load_speed: 3.0}
      - {stall_torque: 0.96, no_load_speed: 3.0}
    initial_positions_deg: [90.0, 56.44, 33.56]     # absolute link angles 90, 146.44, 180 (mirror)
    constant_torques: [-0.1, 0.0, 0.0]
    # arm 2's tip frame points along -x: the centre is 0.2 m ahead of it, object frame turned 180 deg
    grasp: {xyz: [0.2, 0.0, 0.0], rpy_deg: [0.0, 0.0, 180.0]}

object:
  box: [0.4, 0.06, 0.1]        # L_C x w_C x h_C, m; mass 18.84 kg at 7850 kg/m^3

notes:
  gravity: "horizontal plane, gravity -z borne by bearings (paper silent; in-plane gravity is beyond the motors)"
  base_distance: "1.4999688534612199 m closes the loop with the printed angles (33.56 deg = rounded arccos(5/6))"
  payload: "object's own mass with fixed geometry"
  duration: "the paper does not state the run's length; we use 2 s"
